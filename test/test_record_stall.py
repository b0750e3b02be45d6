"""A recorder stopped dead (SIGSTOP: every thread, DDS ones too, the worst CPU stall there is)
in the middle of a 1 kHz stream records every message in order: for 2.5 s, then stopped with
SIGINT as soon as the publisher is done; and when the SIGINT comes while it is still stopped,
so that the whole stall's backlog is still to be received and written when it wakes up to the
stop (a recorder that finished the bag at once would lose all of it, and one that stopped
waiting after a short quiet spell could too: what the transport did not keep during the stall
comes again only after the publisher's next heartbeat, up to 3 s later with Fast DDS).

The first case passes with a 1000-deep subscription history too (one topic: the recorder
takes the backlog about as fast as it arrives); what the depth and the backlog are for shows
in ``bench/bench_recorder.py --stall 2 --depth 5000``, 11 topics, where a recorder with a
1000-deep history loses about 7 % of the run after the stall.

The publisher keeps every message in its own history until acknowledged (depth above the
message count), so nothing can be lost upstream of the recorder; what the test checks is the
recorder. The recorded messages are read back with the ``mcap`` library's reader and decoded
with ``rosbags``.
"""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest
from mcap.reader import make_reader
from test_bag_support import stop, typestore

from agvpm_testing import Procs

pytestmark = pytest.mark.system

RATE = 1000.0  # Hz
COUNT = 4000  # messages, 4 s
STALL = 2.5  # s; 2500 messages queue up: more than a 1000-deep subscription would hold
PUBLISHER_DEPTH = 5000  # above COUNT: the publisher drops nothing whatever the stall

# Publishes PlatformCommand with pose.position.x = index at RATE; prints 'started' before the
# first message, then waits until the subscribers acknowledged everything and prints the number
# of messages published (JSON).
PUBLISHER = r'''
import json, sys, time
import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from agvpm_msgs.msg import PlatformCommand
topic, rate, count, depth = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
rclpy.init()
node = Node('agvpm_test_stall_publisher')
pub = node.create_publisher(PlatformCommand, topic,
                            QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE))
deadline = time.monotonic() + 30
while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
    time.sleep(0.02)
time.sleep(1.0)
print('started', flush=True)
msg = PlatformCommand()
t0 = time.monotonic()
for i in range(count):
    delay = t0 + i / rate - time.monotonic()
    if delay > 0:
        time.sleep(delay)
    msg.header.stamp = node.get_clock().now().to_msg()
    msg.pose.position.x = float(i)
    pub.publish(msg)
acked = pub.wait_for_all_acked(Duration(seconds=30))
print(json.dumps({'count': count, 'acked': acked}), flush=True)
node.destroy_node()
rclpy.try_shutdown()
'''


def _recorded_xs(path: pathlib.Path) -> list[float]:
    store = typestore()
    xs = []
    with open(path, 'rb') as f:
        for _schema, _channel, message in make_reader(f).iter_messages(log_time_order=False):
            xs.append(store.deserialize_cdr(bytes(message.data),
                                            'agvpm_msgs/msg/PlatformCommand').pose.position.x)
    return xs


@pytest.mark.parametrize('stop_while_stalled', [False, True], ids=['stop-after', 'stop-during'])
def test_a_stalled_recorder_catches_up_and_loses_nothing(
        procs: Procs, tmp_path: pathlib.Path, stop_while_stalled: bool) -> None:
    bag = tmp_path / 'stalled'
    log = open(tmp_path / 'recorder.log', 'w')  # noqa: SIM115  (kept open for the process)
    rec = procs.start([sys.executable, '-m', 'agvpm_bringup.tools.record', '-o', str(bag),
                       '/platform/command'], stdout=log, stderr=subprocess.STDOUT)
    pub = procs.start([sys.executable, '-c', PUBLISHER, '/platform/command', str(RATE),
                       str(COUNT), str(PUBLISHER_DEPTH)], stdout=subprocess.PIPE)
    assert pub.stdout is not None
    assert pub.stdout.readline().strip() == 'started'
    time.sleep(0.5)
    os.killpg(rec.pid, signal.SIGSTOP)
    try:
        if stop_while_stalled:
            time.sleep(COUNT / RATE)  # the rest of the stream
            os.killpg(rec.pid, signal.SIGINT)  # delivered on SIGCONT
        else:
            time.sleep(STALL)
    finally:
        os.killpg(rec.pid, signal.SIGCONT)
    out, _ = pub.communicate(timeout=90)
    report = json.loads(out.strip().splitlines()[-1])
    if stop_while_stalled:
        assert rec.wait(timeout=30) == 0, (tmp_path / 'recorder.log').read_text()
    else:
        assert stop(rec) == 0, (tmp_path / 'recorder.log').read_text()

    xs = _recorded_xs(bag / 'stalled_0.mcap')
    missing = sorted(set(range(COUNT)) - {int(x) for x in xs})
    stall = 'until the stop' if stop_while_stalled else f'{STALL} s'
    print(f'\nstall {stall} at {RATE:.0f} Hz: {len(xs)} of {COUNT} recorded, '
          f'{len(missing)} missing (first {missing[:5]}), publisher acked: {report["acked"]}')
    assert xs == [float(i) for i in range(COUNT)]
