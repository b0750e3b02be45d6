"""System test: the offline analysis gives the same numbers as the live suite for the same bag.

The launcher starts the real processes (controller, three AGV drivers, observer), ``agvpm
play`` replays a sample bag -- or a bag of poses -- to the controller, and a probe in the
test process takes every setpoint, torque and leg load the controller publishes. ``agvpm
analyze`` of the same bag must give, per command stamp, the same values."""

from __future__ import annotations

import pathlib
import subprocess
import sys
import time

import numpy as np
import pytest

from agvpm_testing import ROOT, Procs, RosProbe, stamp_ns
from test_bag_support import typestore, write_rosbags_bag

pytestmark = pytest.mark.system

AGVS = (1, 2, 3)
BAGS = ROOT / 'bags'


def _topics() -> dict[str, type]:
    from agvpm_msgs.msg import AgvSetpoint, AgvTorque, LegLoad, MotionBaseStatus
    topics: dict[str, type] = {'/platform/status': MotionBaseStatus}
    for i in AGVS:
        topics[f'/agv{i}/setpoint'] = AgvSetpoint
        topics[f'/agv{i}/torque'] = AgvTorque
        topics[f'/agv{i}/leg_load'] = LegLoad
    return topics


def _values(setpoint: object, torque: object, load: object) -> np.ndarray:
    s, t, ld = setpoint, torque, load
    return np.array([
        s.position.x, s.position.y, s.velocity.x, s.velocity.y,  # type: ignore[attr-defined]
        s.acceleration.x, s.acceleration.y, s.steer_angle,  # type: ignore[attr-defined]
        s.steer_rate, s.steer_acceleration, s.drive_rate,  # type: ignore[attr-defined]
        s.drive_acceleration, t.drive_torque, t.steer_torque,  # type: ignore[attr-defined]
        ld.force.x, ld.force.y, ld.force.z, ld.normal_force,  # type: ignore[attr-defined]
        ld.friction_required, ld.leg_angle, ld.leg_elevation])  # type: ignore[attr-defined]


def _offline(bag: pathlib.Path, out: pathlib.Path) -> dict[int, dict[int, np.ndarray]]:
    """``agvpm analyze`` of the bag: per AGV, stamp -> published values (read by rosbags)."""
    from rosbags.highlevel import AnyReader
    proc = subprocess.run([sys.executable, '-m', 'agvpm_bringup.tools.analyze', str(bag),
                           '-o', str(out), '-q'], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    by_topic: dict[str, dict[int, object]] = {}
    with AnyReader([out], default_typestore=typestore()) as reader:
        for conn, _t, raw in reader.messages():
            m = reader.deserialize(raw, conn.msgtype)
            by_topic.setdefault(conn.topic, {})[
                m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec] = m
    return {i: {s: _values(m, by_topic[f'/agv{i}/torque'][s], by_topic[f'/agv{i}/leg_load'][s])
                for s, m in by_topic[f'/agv{i}/setpoint'].items()} for i in AGVS}


def _live(procs: Procs, bag: pathlib.Path, count: int) -> dict[int, dict[int, np.ndarray]]:
    """Play the bag through the running suite; per AGV, stamp -> published values.

    The bag is played at half speed (its stamps, which are all the chain sees, unchanged):
    on a loaded two-core machine a starved controller could otherwise fall 0.25 s behind and
    take the stream for timed out. Should that happen anyway (the status says
    ``command_timeout`` before the last command), the suite is started again, up to three
    times in all."""
    for attempt in range(3):
        out, timed_out = _live_once(procs, bag, count)
        if not timed_out:
            return out
        print(f'attempt {attempt + 1}: the controller timed the stream out (machine load); '
              'again')
        procs.stop_all()
    raise AssertionError('the controller timed the stream out three times')


def _live_once(procs: Procs, bag: pathlib.Path, count: int
               ) -> tuple[dict[int, dict[int, np.ndarray]], bool]:
    from agvpm_msgs.msg import AgvSetpoint
    launch = procs.python('agvpm_bringup.tools.launch', '--no-record', '--color', 'never')
    probe = RosProbe(_topics())
    try:
        # the probe must hear the controller before the first command is played
        ready = probe.wait_for(lambda: all(
            probe.node.count_publishers(t) > 0 for t in _topics()), 60.0)
        assert ready, procs.log(launch)
        time.sleep(1.0)
        player = procs.python('agvpm_bringup.tools.play', str(bag), '--wait-subscribers', '30',
                              '--rate', '0.5', stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        _, err = player.communicate(timeout=180)
        assert player.returncode == 0, err
        assert launch.poll() is None, 'the suite died during playback:\n' + procs.log(launch)
        done = probe.wait_for(
            lambda: all(probe.count(f'/agv{i}/leg_load') >= count for i in AGVS), 20.0)
        statuses = probe.get('/platform/status')
        last = max(stamp_ns(m.last_command_stamp) for m in statuses)
        timed_out = any(m.code == 'command_timeout' and stamp_ns(m.last_command_stamp) < last
                        for m in statuses)
        if timed_out:
            return {}, True
        assert done, ({i: probe.count(f'/agv{i}/leg_load') for i in AGVS}, procs.log(launch))
        out = {}
        for i in AGVS:
            torques = {stamp_ns(m.header.stamp): m for m in probe.get(f'/agv{i}/torque')}
            loads = {stamp_ns(m.header.stamp): m for m in probe.get(f'/agv{i}/leg_load')}
            out[i] = {stamp_ns(s.header.stamp): _values(s, torques[stamp_ns(s.header.stamp)],
                                                        loads[stamp_ns(s.header.stamp)])
                      for s in probe.get(f'/agv{i}/setpoint')
                      if s.mode == AgvSetpoint.MODE_TRACK}
        codes = {m.code for m in statuses}
        assert codes <= {'', 'friction_margin', 'leg_angle_margin', 'command_timeout'}, codes
        return out, False
    finally:
        probe.close()


def _compare(live: dict[int, dict[int, np.ndarray]], offline: dict[int, dict[int, np.ndarray]],
             count: int) -> float:
    worst = 0.0
    for i in AGVS:
        assert len(offline[i]) == count
        assert sorted(live[i]) == sorted(offline[i]), f'agv{i}: stamps differ'
        for stamp, want in offline[i].items():
            got = live[i][stamp]
            err = float(np.max(np.abs(got - want) / np.maximum(1.0, np.abs(want))))
            worst = max(worst, err)
    return worst


def test_live_suite_equals_offline_analysis(procs: Procs, tmp_path: pathlib.Path) -> None:
    bag = BAGS / 'approach_turbulence'
    offline = _offline(bag, tmp_path / 'analysis')
    live = _live(procs, bag, 1601)
    worst = _compare(live, offline, 1601)
    print(f'approach_turbulence: worst relative difference live vs offline {worst:.3g}')
    assert worst < 1e-12


def test_live_suite_equals_offline_analysis_of_poses(procs: Procs,
                                                     tmp_path: pathlib.Path) -> None:
    """Poses only: the controller's pose filter and eq 24 (no jerk), live and offline."""
    from agvpm_bringup.config import SuiteConfig, default_params_file
    from agvpm_kinematics import matrix_to_quat, paper_maneuver_1
    config = SuiteConfig.from_yaml(default_params_file())
    traj = paper_maneuver_1(config.chain.mechanism, rate_hz=100.0)
    store = typestore()
    t = store.types
    start = 1_735_689_600_000_000_000
    quat = matrix_to_quat(traj.R)
    messages = []
    for k in range(traj.t.shape[0]):
        s = start + round(float(traj.t[k]) * 1e9)
        p, o = traj.q[k], quat[k]
        messages.append(('/platform/pose', 'geometry_msgs/msg/PoseStamped', s,
                         t['geometry_msgs/msg/PoseStamped'](
                             header=t['std_msgs/msg/Header'](
                                 stamp=t['builtin_interfaces/msg/Time'](
                                     sec=s // 10**9, nanosec=s % 10**9), frame_id='world'),
                             pose=t['geometry_msgs/msg/Pose'](
                                 position=t['geometry_msgs/msg/Point'](x=p[0], y=p[1], z=p[2]),
                                 orientation=t['geometry_msgs/msg/Quaternion'](
                                     x=o[0], y=o[1], z=o[2], w=o[3])))))
    bag = tmp_path / 'poses'
    write_rosbags_bag(bag, messages, store)
    offline = _offline(bag, tmp_path / 'analysis')
    live = _live(procs, bag, traj.t.shape[0])
    worst = _compare(live, offline, traj.t.shape[0])
    print(f'poses of paper maneuver 1: worst relative difference live vs offline {worst:.3g}')
    assert worst < 1e-12
