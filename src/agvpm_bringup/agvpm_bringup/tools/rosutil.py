"""Small ROS helpers shared by the agvpm tools: message types by name, messages as dicts."""

from __future__ import annotations

import array
import importlib
import math
import re
import sys
import time
from collections.abc import Sequence
from typing import Any

#: s the matched subscriptions must stay unchanged before a tool publishes into a running
#: graph: longer than the DDS announcement period of the suite's Fast DDS profile (1 s)
SETTLE = 1.5
#: the controller, waited for by tools that publish its input topics
CONTROLLER_NODE = '/motion_base_controller'
#: the controller's input topics
CONTROLLER_INPUTS = ('/platform/command', '/platform/pose')
#: the node name of ``agvpm record`` (in any namespace), waited for by tools that publish
#: into the graph
RECORDER_NAME = 'agvpm_recorder'


def add_wait_arguments(parser: Any, wait: float, before: str) -> None:
    """``--wait-subscribers``, ``--settle`` and ``--wait-nodes`` of a tool that publishes
    into a running graph (see :func:`wait_before_publishing`); ``before``: what waits, e.g.
    ``'the replay'``."""
    parser.add_argument('--wait-subscribers', type=float, default=wait, metavar='S',
                        help=f'wait up to S s (default {wait:g}; 0: not at all) for a '
                        f'subscriber on every topic, every subscriber the ROS graph lists and '
                        f'the --wait-nodes, unchanged for --settle s, before {before}; then '
                        f'it goes ahead, with a warning')
    parser.add_argument('--settle', type=float, default=SETTLE, metavar='S',
                        help=f'how long the matched subscribers must stay unchanged (default '
                        f'{SETTLE:g} s, longer than the 1 s DDS announcement period of the '
                        f"suite's profile; give 3.5 with Fast DDS's defaults)")
    parser.add_argument('--wait-nodes', nargs='*', metavar='NODE',
                        help=f'nodes that must subscribe one of the topics before {before} '
                        f'(default: {CONTROLLER_NODE} for {" and ".join(CONTROLLER_INPUTS)}, '
                        f'and every {RECORDER_NAME} on the graph; no names: none)')


def wait_before_publishing(node: Any, pubs: Sequence[tuple[Any, str]], args: Any,
                           prog: str, going: str) -> None:
    """The wait of :func:`add_wait_arguments`' options; a warning on stderr naming what did
    not come (``'<prog>: warning: after S s, no ...: <going> anyway'``), and a subscriber
    of another type on the topic."""
    if args.wait_subscribers <= 0:
        return
    if args.wait_nodes is not None:
        nodes: tuple[str, ...] = tuple('/' + n.lstrip('/') for n in args.wait_nodes)
    else:
        topics = {topic for _, topic in pubs}
        nodes = (CONTROLLER_NODE,) if topics & set(CONTROLLER_INPUTS) else ()
    absent = wait_for_subscriptions(node, pubs, args.wait_subscribers, args.settle, nodes,
                                    recorders=args.wait_nodes is None)
    if absent:
        # a subscriber of another type is not matched: say so, it is the likely mistake
        listed = dict(node.get_topic_names_and_types())
        for pub, topic in pubs:
            mine = _type_name(getattr(pub, 'msg_type', None))
            theirs = [str(t) for t in listed.get(topic, []) if str(t) != mine]
            if mine and theirs:
                absent.append(f'{topic} has type {", ".join(theirs)} on the graph, not {mine}')
        print(f'{prog}: warning: after {args.wait_subscribers:g} s, {"; ".join(absent)}: '
              f'{going} anyway', file=sys.stderr, flush=True)


def _type_name(cls: Any) -> str | None:
    """``pkg/msg/Name`` of a generated message class (None for anything else)."""
    module = getattr(cls, '__module__', '')
    parts = module.split('.')
    if cls is None or len(parts) < 2 or parts[1] not in ('msg', 'srv', 'action'):
        return None
    return f'{parts[0]}/{parts[1]}/{cls.__name__}'


def wait_for_subscriptions(node: Any, pubs: Sequence[tuple[Any, str]], timeout: float,
                           settle: float = SETTLE, nodes: Sequence[str] = (),
                           recorders: bool = False) -> list[str]:
    """Wait up to ``timeout`` s until every publisher of ``pubs`` (``(publisher, topic)``)
    is matched with a subscriber and with every subscription the ROS graph lists for its
    topic, each of ``nodes`` (``/namespace/name``) subscribes one of the topics, and all of
    that stayed so for ``settle`` s; return what is still missing at the end (empty: ready).

    A process that joins a running graph finds the other processes one by one, each at its
    next DDS announcement (every 1 s with the suite's Fast DDS profile, 3 s with Fast DDS's
    defaults): the observer's subscription may be matched a second before the
    controller's, whose first commands would then be lost. A ``settle`` longer than that
    period lets the graph complete; ``nodes`` makes sure of the one that matters.
    ``recorders``: also every ``agvpm record`` on the graph (node ``agvpm_recorder``); it
    subscribes a topic only once it has seen a publisher of it, to match its QoS, so the
    graph cannot list its subscription beforehand.
    """
    deadline = time.monotonic() + timeout
    topics = sorted({topic for _, topic in pubs})

    def missing() -> tuple[list[str], tuple[int, ...]]:
        out, seen = [], []
        for pub, topic in pubs:
            matched = pub.get_subscription_count()
            seen.append(matched)
            if matched == 0:
                out.append(f'no subscriber of {topic}')
            elif node.count_subscribers(topic) > matched:
                out.append(f'not every subscriber of {topic} matched')
        wanted = list(nodes)
        if recorders:
            wanted += [f'{ns.rstrip("/")}/{name}'
                       for name, ns in node.get_node_names_and_namespaces()
                       if name == RECORDER_NAME]
        if wanted:
            subscribed = {f'{i.node_namespace.rstrip("/")}/{i.node_name}'
                          for topic in topics
                          for i in node.get_subscriptions_info_by_topic(topic)}
            out += [f'no {n} subscribed' for n in wanted if n not in subscribed]
        return out, tuple(seen)

    since: float | None = None
    last: tuple[int, ...] | None = None
    while True:
        absent, seen = missing()
        now = time.monotonic()
        if absent:
            since = None
        elif seen != last or since is None:
            since = now
        elif now - since >= settle:
            return []
        last = seen
        if now >= deadline:
            return absent
        time.sleep(0.02)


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
        out = {}
        for name, kind in msg.get_fields_and_field_types().items():
            value = getattr(msg, name)
            if kind in ('octet', 'byte') and isinstance(value, bytes) and len(value) == 1:
                out[name] = value[0]   # one byte (e.g. DiagnosticStatus.level): a number
            else:
                out[name] = message_to_dict(value)
        return out
    if isinstance(msg, (list, tuple, array.array)) or type(msg).__name__ == 'ndarray':
        # (rosidl gives numeric sequences as array.array, fixed arrays as numpy arrays)
        return [message_to_dict(v.item() if hasattr(v, 'item') else v) for v in msg]
    if isinstance(msg, (bytes, bytearray)):
        return list(msg)
    return msg


_INT_RANGES = {'octet': (0, 2**8 - 1), 'byte': (0, 2**8 - 1), 'char': (0, 2**8 - 1),
               'uint8': (0, 2**8 - 1), 'int8': (-2**7, 2**7 - 1),
               'uint16': (0, 2**16 - 1), 'int16': (-2**15, 2**15 - 1),
               'uint32': (0, 2**32 - 1), 'int32': (-2**31, 2**31 - 1),
               'uint64': (0, 2**64 - 1), 'int64': (-2**63, 2**63 - 1)}
_FLOATS = ('double', 'float', 'long double')
_ELEMENTS = re.compile(r'sequence<(?P<seq>[^,>]+)(?:, ?(?P<bound>\d+))?>'
                       r'|(?P<arr>[^\[]+)\[(?P<n>\d+)\]')


def _value(where: str, kind: str, value: Any) -> Any:
    """``value`` checked (and converted: an integer for a float) for a field of IDL type
    ``kind``; ValueError naming ``where`` when it does not fit. rosidl's own setter checks
    run only with ROS_PYTHON_CHECK_FIELDS=1: without them a string for a double would be
    written as garbage (``"0.16"`` became 2e-323)."""
    if kind in _FLOATS:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f'{where}: expected a number, got {value!r}')
        return float(value)
    if kind in _INT_RANGES:
        low, high = _INT_RANGES[kind]
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f'{where}: expected an integer ({kind}), got {value!r}')
        if not low <= value <= high:
            raise ValueError(f'{where}: {value} is out of range for {kind} ({low}..{high})')
        return value
    if kind == 'boolean':
        if not isinstance(value, bool):
            raise ValueError(f'{where}: expected true or false, got {value!r}')
        return value
    if kind == 'string' or kind.startswith('string<') or kind.startswith('wstring'):
        if not isinstance(value, str):
            raise ValueError(f'{where}: expected a string, got {value!r}')
        return value
    match = _ELEMENTS.fullmatch(kind)
    if match is not None:
        element = (match.group('seq') or match.group('arr')).strip()
        if not isinstance(value, list):
            raise ValueError(f'{where}: expected a list ({kind}), got {value!r}')
        size = match.group('n') or match.group('bound')
        if match.group('n') and len(value) != int(size):
            raise ValueError(f'{where}: expected {size} elements, got {len(value)}')
        if match.group('bound') and len(value) > int(size):
            raise ValueError(f'{where}: at most {size} elements, got {len(value)}')
        return [_value(f'{where}[{k}]', element, v) for k, v in enumerate(value)]
    if '/' in kind:
        if not isinstance(value, dict):
            raise ValueError(f'{where}: expected an object ({kind}), got {value!r}')
        return dict_to_message(message_class(kind), value, where)
    raise ValueError(f'{where}: fields of type {kind} are not supported')


def dict_to_message(cls: Any, data: dict[str, Any], where: str = '') -> Any:
    """Build a message of class ``cls`` from a (possibly partial) dict of field values.

    Every value is checked against its field's type (a number for a float field, an
    integer in range for an integer field, true/false, a string, a list of the right
    elements, an object for a message): ValueError naming the field otherwise.
    """
    msg = cls()
    fields = msg.get_fields_and_field_types()
    for name, value in data.items():
        path = f'{where}.{name}' if where else name
        if name not in fields:
            raise ValueError(f'{cls.__name__} has no field {name!r}'
                             + (f' (at {where})' if where else ''))
        setattr(msg, name, _value(path, fields[name], value))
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
