"""A node whose destruction hangs at shutdown does not outlive it (agvpm_agv.nodes.common):
the process ends CLEANUP_TIMEOUT after the shutdown began, instead of spinning a core for
ever (drivers were found so, at 60-75 % of a core an hour after their launcher had gone)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

SCRIPT = '''
import sys, time
from rclpy.node import Node
from agvpm_agv.nodes import common

class Stuck(Node):
    def __init__(self):
        super().__init__('stuck_node')
        print('ready', flush=True)

    def destroy_node(self):
        while True:  # as the hang: a busy loop that never returns
            pass

sys.exit(common.run_node(Stuck, 'stuck_node', sys.argv))
'''


def test_a_hanging_destruction_ends_the_process_after_the_cleanup_timeout() -> None:
    from agvpm_agv.nodes.common import CLEANUP_TIMEOUT

    env = dict(os.environ, ROS_DOMAIN_ID=str(100 + os.getpid() % 100),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.Popen([sys.executable, '-c', SCRIPT], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == 'ready'
        start = time.monotonic()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=CLEANUP_TIMEOUT + 20.0)
        took = time.monotonic() - start
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err
    assert CLEANUP_TIMEOUT - 0.5 <= took <= CLEANUP_TIMEOUT + 10.0, took
    assert 'Timeout' in err  # faulthandler's stacks say where it hung
