"""Tests of ``agvpm monitor``: ``--once`` renders a snapshot of messages that a separate test
process publishes (values, modes, status, rates); the renderer alone on hand-made messages."""

from __future__ import annotations

import math
import re
import subprocess
import sys
import types

import numpy as np
import pytest

from agvpm_testing import Procs

# Publishes distinctive per-AGV values on /agv<i>/{setpoint,torque,leg_load} at 20 Hz, a
# /platform/status at 5 Hz and nothing on /agv<i>/odom, from when a subscriber (the monitor)
# appears; agv3's setpoint stream stops after 0.25 s (so it goes stale). The values are
# passed as JSON in argv[1].
PUBLISHER = r'''
import json, math, sys, time
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from agvpm_msgs.msg import AgvSetpoint, AgvTorque, LegLoad, MotionBaseStatus
v = json.loads(sys.argv[1])
rclpy.init()
node = Node('monitor_test_publisher')
qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
pubs = {}
for i in (1, 2, 3):
    pubs[i] = (node.create_publisher(AgvSetpoint, f'/agv{i}/setpoint', qos),
               node.create_publisher(AgvTorque, f'/agv{i}/torque', qos),
               node.create_publisher(LegLoad, f'/agv{i}/leg_load', qos))
status = node.create_publisher(MotionBaseStatus, '/platform/status', qos)
while pubs[3][0].get_subscription_count() == 0 or status.get_subscription_count() == 0:
    rclpy.spin_once(node, timeout_sec=0.05)
time.sleep(0.2)
period, k, t0 = 0.05, 0, time.monotonic()
while time.monotonic() - t0 < 30.0:
    for i in (1, 2, 3):
        a = v[str(i)]
        if i != 3 or k < 5:
            pubs[i][0].publish(AgvSetpoint(agv=i, mode=a['mode'], steer_angle=a['steer_angle'],
                                           drive_rate=a['drive_rate']))
        pubs[i][1].publish(AgvTorque(agv=i, drive_torque=a['drive_torque'],
                                     steer_torque=a['steer_torque']))
        pubs[i][2].publish(LegLoad(agv=i, normal_force=a['normal_force'],
                                   friction_required=a['mu'], leg_elevation=a['elevation']))
    if k % 4 == 0:
        status.publish(MotionBaseStatus(state=2, reason='leg 2 unreachable',
                                        code='unreachable', commands_received=k,
                                        commands_rejected=7, max_friction_required=0.875,
                                        min_leg_elevation=math.radians(48.6)))
    k += 1
    time.sleep(max(0.0, t0 + k * period - time.monotonic()))
'''


def _agv_values(rng: np.random.Generator) -> dict:
    return {str(i): {'mode': int(m), 'steer_angle': float(rng.uniform(-3, 3)),
                     'drive_rate': float(rng.uniform(-20, 20)),
                     'drive_torque': float(rng.uniform(-0.05, 0.05)),
                     'steer_torque': float(rng.uniform(-1e-5, 1e-5)),
                     'normal_force': float(rng.uniform(1, 4)), 'mu': float(rng.uniform(0, 1)),
                     'elevation': float(rng.uniform(0.7, 1.3))}
            for i, m in zip((1, 2, 3), (0, 1, 2), strict=True)}


def _cells(text: str, label: str) -> list[str]:
    """The three agv columns of the row starting with ``label``."""
    line = next(x for x in text.splitlines() if x.startswith(label))
    return [line[21 + 17 * k: 21 + 17 * (k + 1)].strip() for k in range(3)]


@pytest.mark.system
def test_once_renders_a_snapshot_of_published_messages(procs: Procs) -> None:
    import json

    rng = np.random.default_rng(7)
    values = _agv_values(rng)
    out = procs.python('agvpm_bringup.tools.monitor', '--once', '--wait', '5',
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    procs.start([sys.executable, '-c', PUBLISHER, json.dumps(values)])
    text, err = out.communicate(timeout=60)
    assert out.returncode == 0, err
    assert '\x1b' not in text  # not a terminal
    assert re.search(r'state REJECTED +reason: leg 2 unreachable +code: unreachable', text), text
    assert 'rejected 7' in text and 'max mu 0.875' in text
    assert 'min leg elevation 48.6 deg' in text
    assert _cells(text, 'mode') == ['TRACK', 'HOLD', 'STOP']
    for label, key, conv, fmt in [
            ('drive torque [N m]', 'drive_torque', float, '+.4e'),
            ('steer torque [N m]', 'steer_torque', float, '+.4e'),
            ('steer angle [deg]', 'steer_angle', math.degrees, '+.2f'),
            ('drive rate [rad/s]', 'drive_rate', float, '+.3f'),
            ('mu [1]', 'mu', float, '.3f'),
            ('normal force [N]', 'normal_force', float, '.3f'),
            ('leg elevation [deg]', 'elevation', math.degrees, '.2f')]:
        want = [format(conv(values[str(i)][key]), fmt) for i in (1, 2, 3)]
        assert _cells(text, label) == want, (label, text)
    # rates of the 20 Hz streams, the stopped one (agv3 setpoint) and the silent one (odom)
    for label in ('torque [Hz | s]', 'leg_load [Hz | s]'):
        for cell in _cells(text, label):
            rate, age = (float(x) for x in cell.split('|'))
            assert 17.0 < rate < 23.0, (label, cell)
            assert 0.0 <= age < 0.5, (label, cell)
    sp = _cells(text, 'setpoint [Hz | s]')
    assert all(17.0 < float(c.split('|')[0]) < 23.0 for c in sp[:2]), sp
    assert sp[2].split('|')[0].strip() == '-' and float(sp[2].split('|')[1]) > 1.0, sp
    assert _cells(text, 'odom [Hz | s]') == ['never'] * 3
    m = re.search(r'status \[Hz \| s\] ([\d.]+) \|', text)
    assert m and 4.0 < float(m.group(1)) < 6.0, text


@pytest.mark.system
def test_once_without_any_publisher_says_so(procs: Procs) -> None:
    out = procs.python('agvpm_bringup.tools.monitor', '--once', '--wait', '0.5',
                       stdout=subprocess.PIPE)
    text, _ = out.communicate(timeout=60)
    assert out.returncode == 1
    assert 'no /platform/status yet' in text
    assert _cells(text, 'torque [Hz | s]') == ['never'] * 3


def test_render_rates_ages_and_staleness() -> None:
    from agvpm_bringup.tools.monitor import MonitorState, render

    rng = np.random.default_rng(3)
    state = MonitorState()
    # 50 Hz torque on agv1 with jitter, from t = 10 s to 13 s; agv2 one message at 10 s
    times = 10.0 + np.arange(151) * 0.02 + rng.uniform(-2e-3, 2e-3, 151)
    torque = types.SimpleNamespace(drive_torque=0.0125, steer_torque=-4.5e-7)
    for t in times:
        state.topics['/agv1/torque'].add(torque, float(t))
    state.topics['/agv2/torque'].add(torque, 10.0)
    now = float(times[-1]) + 0.01
    stats = state.topics['/agv1/torque']
    recent = times[times >= now - 2.0]
    assert stats.rate(now) == pytest.approx((len(recent) - 1) / (recent[-1] - recent[0]))
    assert stats.rate(now) == pytest.approx(50.0, rel=0.01)
    assert stats.age(now) == pytest.approx(0.01)
    assert not stats.stale(now) and state.topics['/agv2/torque'].stale(now)
    text = '\n'.join(render(state, now, colour=True))
    assert '+1.2500e-02' in text and '-4.5000e-07' in text
    row = next(x for x in text.splitlines() if x.startswith('torque [Hz | s]'))
    assert '50.' in row and '\x1b[31m' in row  # agv2's torque is stale: red
    # with no colour there is no escape sequence at all
    assert '\x1b' not in '\n'.join(render(state, now, colour=False))


def test_rate_of_a_burst_is_the_rate_of_its_stamps() -> None:
    """Messages queued until the match arrive at once: their header stamps, 50 Hz here,
    give the rate, not the arrival times (which gave tens of kHz)."""
    from agvpm_bringup.tools.monitor import TopicStats
    stats = TopicStats()
    for k in range(50):    # one second of a 50 Hz topic, delivered within 1 ms
        sec, frac = divmod(100.0 + k * 0.02, 1.0)
        msg = types.SimpleNamespace(header=types.SimpleNamespace(
            stamp=types.SimpleNamespace(sec=int(sec), nanosec=round(frac * 1e9))))
        stats.add(msg, 5.0 + k * 2e-5)
    assert stats.rate(5.01) == pytest.approx(50.0, rel=1e-6)
    # without headers the arrivals are all there is
    plain = TopicStats()
    for k in range(3):
        plain.add(types.SimpleNamespace(), 5.0 + k * 0.1)
    assert plain.rate(5.3) == pytest.approx(10.0)


def test_rate_at_rest_is_the_rate_of_the_arrivals() -> None:
    """The setpoints of a base at rest come at 10 Hz with stamps 1 us apart (the held
    time): the arrivals give the rate, not the stamps (which gave 104857.6 Hz)."""
    from agvpm_bringup.tools.monitor import TopicStats
    stats = TopicStats()
    for k in range(20):    # two seconds at 10 Hz, stamps 1 us apart
        msg = types.SimpleNamespace(header=types.SimpleNamespace(
            stamp=types.SimpleNamespace(sec=100, nanosec=1000 * k)))
        stats.add(msg, 5.0 + k * 0.1)
    assert stats.rate(5.0 + 19 * 0.1) == pytest.approx(10.0, rel=1e-6)


@pytest.mark.system
def test_plain_prints_a_snapshot_per_refresh(procs: Procs) -> None:
    import signal
    import time

    mon = procs.python('agvpm_bringup.tools.monitor', '--plain', '--rate', '4',
                       stdout=subprocess.PIPE)
    time.sleep(3.0)
    mon.send_signal(signal.SIGINT)
    text, _ = mon.communicate(timeout=30)
    assert mon.returncode == 0
    # about 4 per second once running (start-up takes part of the 3 s)
    assert 4 <= text.count('agvpm monitor ') <= 13, text.count('agvpm monitor ')
    assert '\x1b' not in text


@pytest.mark.system
def test_redraws_in_place_on_a_terminal(procs: Procs) -> None:
    import os
    import pty
    import select
    import signal
    import time

    master, slave = pty.openpty()
    try:
        mon = procs.python('agvpm_bringup.tools.monitor', '--rate', '5', stdout=slave,
                           stderr=slave)
        os.close(slave)
        buf = b''
        deadline = time.monotonic() + 20.0
        while buf.count(b'\x1b[H') < 3:
            assert time.monotonic() < deadline, buf[-2000:]
            if select.select([master], [], [], 0.2)[0]:
                buf += os.read(master, 65536)
        mon.send_signal(signal.SIGINT)
        end = time.monotonic() + 10.0
        while mon.poll() is None and time.monotonic() < end:
            if select.select([master], [], [], 0.1)[0]:
                try:
                    buf += os.read(master, 65536)
                except OSError:
                    break
        assert mon.wait(timeout=10) == 0
    finally:
        os.close(master)
    assert buf.startswith(b'\x1b[?25l\x1b[2J\x1b[H')  # hide the cursor, clear, home
    assert b'\x1b[?25h' in buf  # cursor shown again at the end
    assert b'agvpm monitor' in buf and b'\x1b[K' in buf
