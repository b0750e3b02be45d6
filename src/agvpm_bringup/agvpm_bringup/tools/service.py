"""``agvpm stop`` and ``agvpm resume``: call the controller's ``/platform/stop`` and
``/platform/resume`` services (``std_srvs/srv/Trigger``), as ``ros2 service call`` would.

Usage: ``agvpm stop [--timeout S]``, ``agvpm resume [--timeout S]``. ``stop`` brings the AGVs
to a soft stop and makes the controller ignore commands until ``resume``, after which the
next commands are blended into. Prints the controller's answer; status 0 when it succeeded,
1 when it refused, 2 when no controller answered within ``--timeout`` s (default 5).
"""

from __future__ import annotations

import argparse
import sys
import time

SERVICES = {'stop': '/platform/stop', 'resume': '/platform/resume'}


def call(name: str, argv: list[str] | None = None) -> int:
    """Run ``agvpm <name>`` (stop or resume) with the command-line arguments ``argv``."""
    service = SERVICES[name]
    parser = argparse.ArgumentParser(prog=f'agvpm {name}',
                                     description=f'call {service} (std_srvs/srv/Trigger)')
    parser.add_argument('--timeout', type=float, default=5.0, metavar='S',
                        help='wait this long for the controller and its answer [s]')
    args = parser.parse_args(argv)
    if not args.timeout > 0:
        parser.error('--timeout must be > 0')

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from std_srvs.srv import Trigger

    rclpy.init()
    node = rclpy.create_node(f'agvpm_{name}')
    status = 2
    try:
        client = node.create_client(Trigger, service)
        deadline = time.monotonic() + args.timeout
        if not client.wait_for_service(timeout_sec=args.timeout):
            print(f'agvpm {name}: no {service} service within {args.timeout:g} s (is the '
                  'controller running, on this ROS_DOMAIN_ID?)', file=sys.stderr)
            return 2
        future = client.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(node, future,
                                         timeout_sec=max(0.1, deadline - time.monotonic()))
        if not future.done() or future.result() is None:
            print(f'agvpm {name}: {service} did not answer within {args.timeout:g} s',
                  file=sys.stderr)
            return 2
        resp = future.result()
        print(f'agvpm {name}: {"ok" if resp.success else "refused"}: {resp.message}')
        status = 0 if resp.success else 1
    except (KeyboardInterrupt, ExternalShutdownException):
        status = 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return status


def stop(argv: list[str] | None = None) -> int:
    return call('stop', argv)


def resume(argv: list[str] | None = None) -> int:
    return call('resume', argv)


if __name__ == '__main__':   # python -m agvpm_bringup.tools.service stop|resume [args]
    if len(sys.argv) < 2 or sys.argv[1] not in SERVICES:
        print(f'usage: {sys.argv[0]} {{stop,resume}} [--timeout S]', file=sys.stderr)
        sys.exit(2)
    sys.exit(call(sys.argv[1], sys.argv[2:]))
