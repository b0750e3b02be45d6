"""``agvpm pub``: publish a message given as JSON, like ``ros2 topic pub``.

Usage: ``agvpm pub /platform/command agvpm_msgs/msg/PlatformCommand
'{"pose": {"position": {"z": 0.16}, "orientation": {"w": 1.0}}}' [--rate HZ] [--count N]``.
Fields left out keep their defaults; ``header.stamp`` is set to the current time when
``--stamp`` is given (default on for messages with a header).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from agvpm_bringup.tools.rosutil import (add_wait_arguments, dict_to_message, message_class,
                                          wait_before_publishing)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='agvpm pub', description=__doc__.splitlines()[0])
    parser.add_argument('topic')
    parser.add_argument('type', help='message type, e.g. agvpm_msgs/msg/PlatformCommand')
    parser.add_argument('values', nargs='?', default='{}', help='field values as JSON')
    parser.add_argument('--rate', type=float, default=1.0, help='publish rate [Hz]')
    parser.add_argument('--count', type=int, default=0, help='stop after N messages (0: never)')
    add_wait_arguments(parser, 5.0, 'the first message')
    parser.add_argument('--no-stamp', action='store_true', help='do not stamp header.stamp')
    parser.add_argument('--quiet', action='store_true',
                        help='do not print "publishing #N" for each message')
    args = parser.parse_args(argv)
    try:
        cls = message_class(args.type)
        values = json.loads(args.values)
        if not isinstance(values, dict):
            raise ValueError('values must be a JSON object')
        template = dict_to_message(cls, values)
    except (ValueError, TypeError, AssertionError) as exc:
        print(f'agvpm pub: {exc}', file=sys.stderr)
        return 2
    if not args.rate > 0.0 or args.count < 0 or not args.wait_subscribers >= 0 or \
            not args.settle >= 0:
        print('agvpm pub: --rate must be positive; --count, --wait-subscribers and --settle '
              '>= 0', file=sys.stderr)
        return 2

    rclpy.init()
    node = Node('agvpm_pub')
    pub = node.create_publisher(cls, args.topic,
                                QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    sent = 0
    try:
        wait_before_publishing(node, [(pub, args.topic)], args, 'agvpm pub', 'publishing')
        period = 1.0 / args.rate
        next_t = time.monotonic()
        while rclpy.ok() and (args.count == 0 or sent < args.count):
            if hasattr(template, 'header') and not args.no_stamp:
                template.header.stamp = node.get_clock().now().to_msg()
            pub.publish(template)
            sent += 1
            if not args.quiet:
                print(f'publishing #{sent}', flush=True)  # as ros2 topic pub does
            next_t += period
            while (remaining := next_t - time.monotonic()) > 0:
                rclpy.spin_once(node, timeout_sec=min(remaining, 0.05))
        # give reliable delivery a moment before the process goes away
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
