"""``agvpm echo``: print the messages of one topic, like ``ros2 topic echo``.

Usage: ``agvpm echo /agv1/torque [--type agvpm_msgs/msg/AgvTorque] [--count N] [--json]
[--timeout S]``. Without ``--type`` it waits for the topic to appear in the graph.
"""

from __future__ import annotations

import argparse
import difflib
import json
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy

from agvpm_bringup.tools.cli import closed_stdout_is_fine
from agvpm_bringup.tools.rosutil import message_class, message_to_dict


def _yaml_lines(data: object, indent: int = 0) -> list[str]:
    pad = '  ' * indent
    lines: list[str] = []
    if isinstance(data, dict):
        for key, value in data.items():
            if isinstance(value, (dict, list)) and value:
                lines.append(f'{pad}{key}:')
                lines.extend(_yaml_lines(value, indent + 1))
            else:
                lines.append(f'{pad}{key}: {value!r}' if isinstance(value, str)
                             else f'{pad}{key}: {value}')
    elif isinstance(data, list):
        for value in data:
            sub = _yaml_lines(value, indent + 1)
            lines.append(f'{pad}- {sub[0].strip()}' if sub else f'{pad}- ')
            lines.extend(sub[1:])
    else:
        lines.append(f'{pad}{data}')
    return lines


def resolve_type(node: Node, topic: str, timeout: float) -> str:
    """Wait up to ``timeout`` s for ``topic`` to be advertised; return its type name."""
    deadline = time.monotonic() + timeout
    names: list[str] = []
    while time.monotonic() < deadline:
        listed = node.get_topic_names_and_types()
        for name, types in listed:
            if name == topic and types:
                return str(types[0])
        names = [name for name, _ in listed]
        rclpy.spin_once(node, timeout_sec=0.1)
    close = difflib.get_close_matches(topic, names, n=3, cutoff=0.6)
    hint = f'; did you mean {" or ".join(close)}?' if close else \
        ' (give --type to wait for it longer)'
    raise TimeoutError(f'topic {topic} is not on the graph after {timeout:.1f} s{hint}')


def absolute(topic: str) -> str:
    """A topic name as ``ros2 topic`` resolves it for a node in the root namespace:
    ``agv1/torque`` is ``/agv1/torque``."""
    return topic if topic.startswith('/') else '/' + topic


@closed_stdout_is_fine
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='agvpm echo', description=__doc__.splitlines()[0])
    parser.add_argument('topic')
    parser.add_argument('--type', help='message type, e.g. agvpm_msgs/msg/AgvTorque')
    parser.add_argument('--count', type=int, default=0, help='exit after N messages (0: never)')
    parser.add_argument('--json', action='store_true', help='one JSON object per line')
    parser.add_argument('--timeout', type=float, default=0.0,
                        help='exit with status 1 if nothing arrives within S seconds (0: wait)')
    parser.add_argument('--best-effort', action='store_true', help='best-effort QoS')
    args = parser.parse_args(argv)
    if args.count < 0 or not args.timeout >= 0:
        parser.error('--count and --timeout must be >= 0')
    args.topic = absolute(args.topic)

    rclpy.init()
    node = Node('agvpm_echo')
    received = 0
    status = 0
    try:
        type_name = args.type or resolve_type(node, args.topic, args.timeout or 10.0)
        cls = message_class(type_name)
        qos = qos_profile_sensor_data if args.best_effort else QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE)

        def on_msg(msg: object) -> None:
            nonlocal received
            received += 1
            data = message_to_dict(msg)
            if args.json:
                print(json.dumps(data), flush=True)
            else:
                print('\n'.join(_yaml_lines(data)) + '\n---', flush=True)

        node.create_subscription(cls, args.topic, on_msg, qos)
        start = time.monotonic()
        while rclpy.ok() and (args.count == 0 or received < args.count):
            rclpy.spin_once(node, timeout_sec=0.1)
            if args.timeout and received == 0 and time.monotonic() - start > args.timeout:
                print(f'agvpm echo: nothing on {args.topic} within {args.timeout} s',
                      file=sys.stderr)
                status = 1
                break
    except (TimeoutError, ValueError) as exc:
        print(f'agvpm echo: {exc}', file=sys.stderr)
        status = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
