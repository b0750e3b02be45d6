"""Reading parameter mappings: plain mappings or ROS 2 parameter files.

A ROS 2 parameters file has the shape ``{node_name: {'ros__parameters': {...}}}`` where
``node_name`` is usually the wildcard ``'/**'``. Nested parameter names may be written
either as nested mappings (``platform: {mass: 0.8}``) or with dots (``platform.mass: 0.8``,
which is how ``rclpy`` reports them). :func:`parameters` turns all of these into one nested
plain mapping.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any


def parameters(data: Mapping[str, Any]) -> dict[str, Any]:
    """Return the parameters of a plain or ROS 2 parameter mapping as one nested dict.

    Parameters
    ----------
    data : Mapping
        Either plain parameters, or a ROS 2 parameter file mapping
        ``{node: {'ros__parameters': {...}}}``. With several nodes their parameters are merged
        in file order (later nodes win), so a ``'/**'`` block may be refined per node.

    Returns
    -------
    dict
        Nested parameters; dotted names such as ``'platform.mass'`` are split into nested
        mappings.
    """
    if not isinstance(data, Mapping):
        raise TypeError(f'parameters must be a mapping, got {type(data).__name__}')
    blocks = [v for v in data.values() if isinstance(v, Mapping) and 'ros__parameters' in v]
    if blocks and len(blocks) == len(data):
        merged: dict[str, Any] = {}
        for block in blocks:
            _merge(merged, _undot(block['ros__parameters']))
        return merged
    return _undot(data)


def section(data: Mapping[str, Any], name: str) -> dict[str, Any]:
    """Return the nested mapping ``name`` of a parameter mapping (empty if absent).

    Parameters
    ----------
    data : Mapping
        Plain or ROS 2 parameter mapping, see :func:`parameters`.
    name : str
        Section name, e.g. ``'platform'``.
    """
    params = parameters(data)
    value = params.get(name, {})
    if not isinstance(value, Mapping):
        raise TypeError(f'parameter section {name!r} must be a mapping, got {value!r}')
    return dict(value)


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML file into a mapping (PyYAML is imported here only).

    Raises ``ValueError`` with a one-line reason (and the line and column) when the file is
    not YAML or its top level is not a mapping; ``OSError`` when it cannot be read.
    """
    import yaml

    with open(path, encoding='utf-8') as stream:
        try:
            data = yaml.safe_load(stream)
        except yaml.YAMLError as exc:
            mark = getattr(exc, 'problem_mark', None)
            where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
            problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
            raise ValueError(f'{path}: not valid YAML ({problem}{where})') from None
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise ValueError(f'{path}: top level of a parameter file must be a mapping')
    return dict(data)


def check_keys(values: Mapping[str, Any], allowed: set[str], where: str) -> None:
    """Raise ``ValueError`` naming every key of ``values`` that is not in ``allowed``."""
    unknown = sorted(set(values) - allowed)
    if unknown:
        raise ValueError(f'unknown {where} parameter(s) {unknown}; known: {sorted(allowed)}')


def _undot(data: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, Mapping):
            value = _undot(value)
        parts = str(key).split('.')
        node = out
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ValueError(f'parameter {key!r} clashes with a scalar parameter {part!r}')
            node = child
        leaf = parts[-1]
        if isinstance(value, dict) and isinstance(node.get(leaf), dict):
            _merge(node[leaf], value)
        else:
            node[leaf] = value
    return out


def _merge(into: dict[str, Any], new: Mapping[str, Any]) -> None:
    for key, value in new.items():
        if isinstance(value, Mapping) and isinstance(into.get(key), dict):
            _merge(into[key], value)
        else:
            into[key] = dict(value) if isinstance(value, Mapping) else value
