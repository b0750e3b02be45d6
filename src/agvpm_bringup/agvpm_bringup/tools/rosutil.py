"""Small ROS helpers shared by the agvpm tools: message types by name, messages as dicts."""

from __future__ import annotations

import importlib
import math
from typing import Any


def message_class(type_name: str) -> Any:
    """Return the Python class of a ROS message type.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Name`` (as ROS graph introspection gives it) or ``pkg/Name``.
    """
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f'not a message type name: {type_name!r} (want pkg/msg/Name)')
    try:
        module = importlib.import_module(f'{parts[0]}.{parts[1]}')
        return getattr(module, parts[2])
    except (ImportError, AttributeError) as exc:
        raise ValueError(f'unknown message type {type_name!r}: {exc}') from None


def message_to_dict(msg: Any) -> Any:
    """Convert a ROS message (recursively) into plain Python dicts, lists and scalars."""
    if hasattr(msg, 'get_fields_and_field_types'):
        return {name: message_to_dict(getattr(msg, name))
                for name in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple)) or type(msg).__name__ == 'ndarray':
        return [message_to_dict(v) for v in msg]
    if isinstance(msg, (bytes, bytearray)):
        return list(msg)
    return msg


def dict_to_message(cls: Any, data: dict[str, Any]) -> Any:
    """Build a message of class ``cls`` from a (possibly partial) dict of field values."""
    msg = cls()
    fields = msg.get_fields_and_field_types()
    for name, value in data.items():
        if name not in fields:
            raise ValueError(f'{cls.__name__} has no field {name!r}')
        current = getattr(msg, name)
        if isinstance(value, dict) and hasattr(current, 'get_fields_and_field_types'):
            setattr(msg, name, dict_to_message(type(current), value))
        elif fields[name] in ('double', 'float') and isinstance(value, int) \
                and not isinstance(value, bool):
            setattr(msg, name, float(value))  # JSON 1 for a float field means 1.0
        else:
            setattr(msg, name, value)
    return msg


def all_finite(data: Any) -> bool:
    """True when every float in a message dict (see :func:`message_to_dict`) is finite."""
    if isinstance(data, dict):
        return all(all_finite(v) for v in data.values())
    if isinstance(data, list):
        return all(all_finite(v) for v in data)
    if isinstance(data, float):
        return math.isfinite(data)
    return True
