"""System tests of the maneuver publisher node: a separate receiver process (an echo that
also notes the arrival time of each message) checks the count, the stamps, the values (equal
to the library's trajectory) and the wall-clock schedule (rate, no drift); ``agvpm launch
--exit-after-maneuver`` runs the real node to its end."""

from __future__ import annotations

import json
import re
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from numpy.typing import NDArray

import agvpm_kinematics as kin
from agvpm_testing import Procs

pytestmark = pytest.mark.system

# Echo of /platform/command with arrival times: one JSON line {"rx_ns", "m"} per message.
RECEIVER = r'''
import json, sys, time
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from agvpm_msgs.msg import PlatformCommand
from agvpm_bringup.tools.rosutil import message_to_dict
count, timeout = int(sys.argv[1]), float(sys.argv[2])
rclpy.init()
node = Node('maneuver_test_receiver')
got = []
node.create_subscription(PlatformCommand, '/platform/command',
                         lambda m: got.append((time.time_ns(), m)),
                         QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
end = time.monotonic() + timeout
while len(got) < count and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
for rx, m in got:
    print(json.dumps({'rx_ns': rx, 'm': message_to_dict(m)}))
'''


def receive(procs: Procs, count: int, timeout: float = 60.0) -> subprocess.Popen[str]:
    return procs.start([sys.executable, '-c', RECEIVER, str(count), str(timeout)],
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def maneuver(procs: Procs, *params: str) -> subprocess.Popen[str]:
    """The node with ``-p`` parameters, waiting for any subscriber only (no suite here)."""
    args = ['--ros-args', '-p', 'wait_for_subscribers:=30.0', '-p', 'wait_for_topics:=[]',
            '-p', 'wait_for_nodes:=[]']
    for p in params:
        args += ['-p', p]
    return procs.python('agvpm_bringup.nodes.maneuver', *args, stdout=subprocess.PIPE)


def collect(receiver: subprocess.Popen[str]) -> list[dict]:
    out, err = receiver.communicate(timeout=120)
    assert receiver.returncode == 0, err
    return [json.loads(x) for x in out.splitlines()]


def arrays(got: list[dict]) -> dict[str, NDArray[np.float64]]:
    def vec(path: str) -> NDArray[np.float64]:
        rows = []
        for g in got:
            v = g['m']
            for key in path.split('.'):
                v = v[key]
            rows.append([v[c] for c in ('x', 'y', 'z', 'w') if c in v])
        return np.array(rows)

    return {
        'stamp_ns': np.array([g['m']['header']['stamp']['sec'] * 10**9
                              + g['m']['header']['stamp']['nanosec'] for g in got]),
        'rx_ns': np.array([g['rx_ns'] for g in got]),
        'q': vec('pose.position'), 'quat': vec('pose.orientation'),
        'q_dot': vec('twist.linear'), 'omega': vec('twist.angular'),
        'q_ddot': vec('accel.linear'), 'omega_dot': vec('accel.angular'),
        'q_dddot': vec('jerk'), 'omega_ddot': vec('angular_jerk'),
    }


def quat_to_matrix(quat: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrices of unit quaternions (x, y, z, w), written out here independently."""
    x, y, z, w = quat.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def assert_matches(a: dict[str, NDArray[np.float64]], traj: kin.Trajectory) -> None:
    assert len(a['q']) == len(traj.t)
    for name in ('q', 'q_dot', 'q_ddot', 'q_dddot', 'omega', 'omega_dot', 'omega_ddot'):
        np.testing.assert_array_equal(a[name], getattr(traj, name), err_msg=name)
    np.testing.assert_allclose(np.linalg.norm(a['quat'], axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(a['quat']), traj.R, atol=1e-12)
    # header.stamp = start + trajectory time, to the nanosecond
    np.testing.assert_array_equal(a['stamp_ns'] - a['stamp_ns'][0],
                                  np.round((traj.t - traj.t[0]) * 1e9).astype(np.int64))


def _mechanism() -> kin.Mechanism:
    from agvpm_bringup.nodes.maneuver import load_mechanism

    return load_mechanism(None)[0]  # what the node uses without --params-file


def test_paper1_count_values_and_schedule(procs: Procs) -> None:
    traj = kin.paper_maneuver_1(_mechanism(), rate_hz=100.0)
    receiver = receive(procs, len(traj.t))
    node = maneuver(procs, 'maneuver:=paper1', 'rate_hz:=100.0', 'start_delay:=0.5')
    got = collect(receiver)
    log, _ = node.communicate(timeout=30)
    assert node.returncode == 0, log
    a = arrays(got)
    assert_matches(a, traj)
    assert all(g['m']['has_jerk'] and g['m']['header']['frame_id'] == 'world' for g in got)
    # schedule, as the node measured it (its own clock, what it controls): each command is
    # published when it comes due
    m = re.search(r'lateness median ([0-9.]+) ms, p99 ([0-9.]+) ms', log)
    assert m, log
    assert float(m.group(1)) < 5.0, log
    # and as the receiver (another process, same system clock) took them: never early, on
    # time, and no drift -- the span is the trajectory's. The receiver's own delay is
    # bounded loosely: on the shared VM a process waits for a core for tens of ms at times
    # (agvpm_testing.CpuSteal), and one that fell two messages behind stayed there (measured
    # once: 4 ms at the start, 23 ms from mid-run on).
    latency = (a['rx_ns'] - a['stamp_ns']) * 1e-9
    print(f'node: {m.group(0)}; receiver: latency median {np.median(latency) * 1e3:.1f} ms, '
          f'max {latency.max() * 1e3:.1f} ms')
    assert latency.min() > -1e-3, latency.min()  # never early (1 ms clock read slack)
    assert np.median(latency) < 50e-3, np.median(latency)
    span = (a['rx_ns'][-1] - a['rx_ns'][0]) * 1e-9
    assert abs(span - 4.0) < 0.05, span
    assert abs(np.median(np.diff(a['rx_ns'])) * 1e-9 - 0.01) < 1e-3
    assert 'published 401 commands' in log


def test_segment_repeated_back_and_forth(procs: Procs) -> None:
    from agvpm_bringup.nodes.maneuver import back_and_forth

    rng = np.random.default_rng(42)
    dq = np.round(rng.uniform(-0.1, 0.1, 3), 3)
    rotvec = np.round(rng.uniform(-0.2, 0.2, 3), 3)
    mech = _mechanism()
    t = kin.sample_times(50.0, 1.0)
    one = kin.segment(t, 0.0, 1.0, [0.0, 0.0, kin.height_for_leg_angle(mech)], np.eye(3), dq,
                      rotvec)
    # the expectation: forward, backward, forward, built independently of back_and_forth
    want_q = np.concatenate([one.q, one.q[::-1][1:], one.q[1:]])
    traj = back_and_forth(one, 3)
    np.testing.assert_array_equal(traj.q, want_q)
    receiver = receive(procs, len(traj.t))
    node = maneuver(procs, 'maneuver:=segment', 'rate_hz:=50.0', 'repeat:=3',
                    f'segment.translation:={json.dumps(dq.tolist())}',
                    f'segment.rotation:={json.dumps(rotvec.tolist())}',
                    'segment.duration:=1', 'start_delay:=0.2')
    a = arrays(collect(receiver))
    node.communicate(timeout=30)
    assert node.returncode == 0
    assert len(a['q']) == 3 * 50 + 1
    assert_matches(a, traj)
    np.testing.assert_allclose(a['q'][50], one.q[-1], atol=0)  # turned at the end pose
    np.testing.assert_allclose(a['q'][100], one.q[0], atol=0)  # back at the start


def test_unknown_maneuver_fails_cleanly(procs: Procs) -> None:
    node = maneuver(procs, 'maneuver:=loop_the_loop')
    log, _ = node.communicate(timeout=30)
    assert node.returncode == 2
    assert "unknown maneuver 'loop_the_loop'" in log


def test_launch_exits_after_the_maneuver(procs: Procs, tmp_path: pathlib.Path) -> None:
    params = tmp_path / 'params.yaml'
    # the receiver stands in for the controller and the drivers the node waits for
    params.write_text('/**:\n  ros__parameters:\n    start_delay: 0.2\n'
                      '    wait_for_nodes: [/maneuver_test_receiver]\n'
                      '    wait_for_topics: [/platform/command]\n')
    traj = kin.paper_maneuver_2(_mechanism(), rate_hz=50.0)
    receiver = receive(procs, len(traj.t))
    launch = procs.python('agvpm_bringup.tools.launch', '--params', str(params), '--only',
                          'maneuver', '--maneuver', 'paper2', '--rate', '50', '--no-record',
                          '--exit-after-maneuver', stdout=subprocess.PIPE)
    out, _ = launch.communicate(timeout=60)
    assert launch.returncode == 0, out
    assert '[launch]   maneuver finished: ending the launch' in out
    assert '[maneuver] ' in out and 'published 201 commands' in out
    a = arrays(collect(receiver))
    assert_matches(a, traj)
