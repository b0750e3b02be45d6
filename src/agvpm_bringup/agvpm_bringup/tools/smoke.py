"""``agvpm smoke``: prove the environment works: one process publishes an
``agvpm_msgs/PlatformCommand``, a second process (``agvpm echo``) receives it over Fast DDS."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from agvpm_msgs.msg import PlatformCommand


def main(argv: list[str] | None = None) -> int:
    argparse.ArgumentParser(prog='agvpm smoke', description=__doc__).parse_args(argv)
    child = subprocess.Popen(
        [sys.executable, '-m', 'agvpm_bringup.tools.echo', '/agvpm_smoke',
         '--type', 'agvpm_msgs/msg/PlatformCommand', '--count', '1', '--json'],
        stdout=subprocess.PIPE, text=True, env=os.environ.copy())
    rclpy.init()
    node = Node('agvpm_smoke')
    pub = node.create_publisher(PlatformCommand, '/agvpm_smoke',
                                QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    msg = PlatformCommand()
    msg.header.frame_id = 'world'
    msg.pose.position.z = 0.15
    msg.pose.orientation.w = 1.0
    start = time.monotonic()
    ok = False
    try:
        while time.monotonic() - start < 20.0 and child.poll() is None:
            msg.header.stamp = node.get_clock().now().to_msg()
            pub.publish(msg)
            rclpy.spin_once(node, timeout_sec=0.1)
        out, _ = child.communicate(timeout=5.0)
        data = json.loads(out.splitlines()[0]) if out.strip() else None
        ok = bool(data) and abs(data['pose']['position']['z'] - 0.15) < 1e-12
    finally:
        if child.poll() is None:
            child.kill()
        node.destroy_node()
        rclpy.try_shutdown()
    elapsed = time.monotonic() - start
    if ok:
        print(f'agvpm smoke: PlatformCommand passed between two processes in {elapsed:.2f} s')
        return 0
    print('agvpm smoke: FAILED: the second process received nothing', file=sys.stderr)
    return 1


if __name__ == '__main__':
    sys.exit(main())
