"""Shutdown of a node (agvpm_agv.nodes.common.run_node).

A node whose destruction hangs at shutdown does not outlive it: the process ends
CLEANUP_TIMEOUT after the shutdown began, instead of spinning a core for ever (drivers were
found so, at 60-75 % of a core an hour after their launcher had gone). Ctrl-C during a
callback ends the node quietly, and Ctrl-C while it is built ends it too."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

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

    env = dict(os.environ, ROS_DOMAIN_ID=str(1 + (os.getpid() + 50) % 101),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.Popen([sys.executable, '-c', SCRIPT], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == 'ready'
        # 'ready' is printed while the node is built: a signal then ends it before it has a
        # node to destroy (status 0, seen once on a loaded machine); let it reach its spin
        time.sleep(1.0)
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


BUSY = '''
import sys, time
from rclpy.node import Node
from agvpm_agv.nodes import common

from std_msgs.msg import Float64

class Busy(Node):
    def __init__(self):
        super().__init__('busy_node')
        self.pub = self.create_publisher(Float64, 'busy', 10)
        self.create_timer(0.01, self.on_timer)
        print('ready', flush=True)

    def on_timer(self):
        end = time.perf_counter() + 0.008   # inside the callback most of the time
        while time.perf_counter() < end:
            pass
        self.pub.publish(Float64(data=end))  # fails once the context is shut down

sys.exit(common.run_node(Busy, 'busy_node', sys.argv))
'''

SLOW_START = '''
import sys, time
from rclpy.node import Node
from agvpm_agv.nodes import common

class SlowStart(Node):
    def __init__(self):
        super().__init__('slow_start_node')
        print('ready', flush=True)
        time.sleep(30.0)

sys.exit(common.run_node(SlowStart, 'slow_start_node', sys.argv))
'''


def _interrupt(script: str, after: float, signum: int = signal.SIGINT
               ) -> tuple[int, float, str]:
    """Run script as the launcher does (own session, so SIGINT is not ignored), signal it
    ``after`` s after it printed 'ready'; (exit status, seconds to end, output)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(1 + (os.getpid() + 50) % 101),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.Popen([sys.executable, '-c', script], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env,
                            start_new_session=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == 'ready'
        time.sleep(after)
        start = time.monotonic()
        proc.send_signal(signum)
        out, _ = proc.communicate(timeout=30.0)
        return proc.returncode, time.monotonic() - start, out
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_in_a_busy_callback_ends_the_node_quietly(signum) -> None:
    """SIGINT or SIGTERM while a callback runs: no KeyboardInterrupt inside it, no callback
    that publishes into a context already shut down (the EventsExecutor logged both as FATAL
    with a traceback, at the end of normal runs), exit 0, promptly."""
    for _ in range(3):
        status, took, out = _interrupt(BUSY, 1.0, signum)
        assert status == 0, out
        assert 'FATAL' not in out and 'Exception in' not in out and 'Traceback' not in out, out
        assert took < 3.0, took


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_while_the_node_is_built_still_ends_it(signum) -> None:
    status, took, out = _interrupt(SLOW_START, 0.5, signum)
    assert status == 0, out
    assert took < 3.0, took
