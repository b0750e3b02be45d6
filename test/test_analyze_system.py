"""System test: the offline analysis gives the same numbers as the live suite for the same bag.

The launcher starts the real processes (controller, three AGV drivers, observer), ``agvpm
play`` replays a sample bag -- or a bag of poses -- to the controller, and a probe in the
test process takes every setpoint, torque and leg load the controller publishes. ``agvpm
analyze`` of the same bag must give, per command stamp, the same values.

The player starts once it sees the controller's subscription; the first few commands can
still be lost while the controller's side of the connection forms (DDS discovery). Both bags
start with a second at rest, and a command at rest leaves no state behind in the chain (the
wheels hold their heading, the platform IK has none), so the test accepts a lost prefix of
that second and compares every command the controller did execute. The suite and the analysis
read a parameter file whose command timeout is 2 s instead of 0.25 s: on a loaded two-core
machine a starved controller could otherwise take the stream for ended (the numbers of the
chain do not depend on it)."""

from __future__ import annotations

import pathlib
import subprocess
import sys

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


def _params(tmp: pathlib.Path) -> pathlib.Path:
    """The suite's parameter file with a command timeout of 2 s (module docstring)."""
    from agvpm_bringup.config import default_params_file
    text = default_params_file().read_text()
    assert text.count('command_timeout: 0.25') == 1
    path = tmp / 'params.yaml'
    path.write_text(text.replace('command_timeout: 0.25', 'command_timeout: 2.0'))
    return path


def _offline(bag: pathlib.Path, out: pathlib.Path, params: pathlib.Path
             ) -> dict[int, dict[int, np.ndarray]]:
    """``agvpm analyze`` of the bag: per AGV, stamp -> published values (read by rosbags)."""
    from rosbags.highlevel import AnyReader
    proc = subprocess.run([sys.executable, '-m', 'agvpm_bringup.tools.analyze', str(bag),
                           '-o', str(out), '--params', str(params), '-q'],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    by_topic: dict[str, dict[int, object]] = {}
    with AnyReader([out], default_typestore=typestore()) as reader:
        for conn, _t, raw in reader.messages():
            m = reader.deserialize(raw, conn.msgtype)
            by_topic.setdefault(conn.topic, {})[
                m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec] = m
    return {i: {s: _values(m, by_topic[f'/agv{i}/torque'][s], by_topic[f'/agv{i}/leg_load'][s])
                for s, m in by_topic[f'/agv{i}/setpoint'].items()} for i in AGVS}


def _live(procs: Procs, bag: pathlib.Path, count: int, params: pathlib.Path
          ) -> dict[int, dict[int, np.ndarray]]:
    """Play the bag through the running suite; per AGV, stamp -> published values.

    The bag is played at half speed (its stamps, which are all the chain sees, unchanged),
    to spare a loaded machine. Should the controller still take the stream for ended (the
    status says ``command_timeout`` before the last command), the suite is started again,
    up to three times in all."""
    for attempt in range(3):
        out, timed_out = _live_once(procs, bag, count, params)
        if not timed_out:
            return out
        print(f'attempt {attempt + 1}: the controller timed the stream out (machine load); '
              'again')
        procs.stop_all()
    raise AssertionError('the controller timed the stream out three times')


def _live_once(procs: Procs, bag: pathlib.Path, count: int, params: pathlib.Path
               ) -> tuple[dict[int, dict[int, np.ndarray]], bool]:
    from agvpm_msgs.msg import AgvSetpoint
    launch = procs.python('agvpm_bringup.tools.launch', '--no-record', '--color', 'never',
                          '--params', str(params))
    probe = RosProbe(_topics())
    try:
        # the probe must hear the controller before the first command is played
        assert probe.wait_matched(list(_topics()), 60.0), procs.log(launch)
        # the recorded stamps: the analysis of the same bag is compared stamp by stamp
        player = procs.python('agvpm_bringup.tools.play', str(bag), '--wait-subscribers', '30',
                              '--rate', '0.5', '--original-stamps',
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        _, err = player.communicate(timeout=180)
        assert player.returncode == 0, err
        assert launch.poll() is None, 'the suite died during playback:\n' + procs.log(launch)
        # the controller has published everything once it times the ended stream out
        done = probe.wait_for(lambda: any(m.code == 'command_timeout'
                                          for m in probe.get('/platform/status')), 30.0)

        def complete() -> bool:  # the probe has taken every torque and load of the setpoints
            for i in AGVS:
                have = ({stamp_ns(m.header.stamp) for m in probe.get(f'/agv{i}/torque')}
                        & {stamp_ns(m.header.stamp) for m in probe.get(f'/agv{i}/leg_load')})
                if any(stamp_ns(m.header.stamp) not in have
                       for m in probe.get(f'/agv{i}/setpoint')):
                    return False
            return True
        done = done and probe.wait_for(complete, 30.0)
        done = done and all(probe.count(f'/agv{i}/leg_load') >= count for i in AGVS)
        statuses = probe.get('/platform/status')
        last = max(stamp_ns(m.last_command_stamp) for m in statuses)
        timed_out = any(m.code == 'command_timeout' and stamp_ns(m.last_command_stamp) < last
                        for m in statuses)
        if timed_out:
            return {}, True
        assert done, ({i: probe.count(f'/agv{i}/leg_load') for i in AGVS}, procs.log(launch))
        out = {}
        for i in AGVS:
            # the setpoints first: the controller publishes a sample's torques and loads
            # before its setpoints
            setpoints = [m for m in probe.get(f'/agv{i}/setpoint')
                         if m.mode == AgvSetpoint.MODE_TRACK]
            torques = {stamp_ns(m.header.stamp): m for m in probe.get(f'/agv{i}/torque')}
            loads = {stamp_ns(m.header.stamp): m for m in probe.get(f'/agv{i}/leg_load')}
            lost = [stamp_ns(m.header.stamp) for m in setpoints
                    if stamp_ns(m.header.stamp) not in torques
                    or stamp_ns(m.header.stamp) not in loads]
            assert not lost, f'agv{i}: setpoints without torque or leg load: {lost[:5]}'
            out[i] = {stamp_ns(m.header.stamp): _values(m, torques[stamp_ns(m.header.stamp)],
                                                        loads[stamp_ns(m.header.stamp)])
                      for m in setpoints}
        codes = [m.code for m in statuses]
        changes = [(c, stamp_ns(m.last_command_stamp) - stamp_ns(statuses[0].last_command_stamp))
                   for j, (c, m) in enumerate(zip(codes, statuses, strict=True))
                   if j == 0 or c != codes[j - 1]]
        assert set(codes) <= {'', 'friction_margin', 'leg_angle_margin', 'command_timeout'}, \
            changes
        return out, False
    finally:
        probe.close()


def _compare(live: dict[int, dict[int, np.ndarray]], offline: dict[int, dict[int, np.ndarray]],
             count: int, rest: int) -> float:
    """Worst relative difference; the live stamps must be the offline ones but for a prefix
    of at most ``rest`` commands (the bag's rest before it moves)."""
    worst = 0.0
    for i in AGVS:
        assert len(offline[i]) == count
        stamps = sorted(offline[i])
        missed = count - len(live[i])
        assert 0 <= missed < rest and sorted(live[i]) == stamps[missed:], \
            f'agv{i}: stamps differ ({missed} missed)'
        if missed:
            print(f'agv{i}: the controller missed the first {missed} commands (at rest)')
        for stamp, got in live[i].items():
            want = offline[i][stamp]
            err = float(np.max(np.abs(got - want) / np.maximum(1.0, np.abs(want))))
            worst = max(worst, err)
    return worst


def test_live_suite_equals_offline_analysis(procs: Procs, tmp_path: pathlib.Path) -> None:
    bag = BAGS / 'coordinated_turn'
    params = _params(tmp_path)
    offline = _offline(bag, tmp_path / 'analysis', params)
    live = _live(procs, bag, 1101, params)
    worst = _compare(live, offline, 1201, 100)
    print(f'coordinated_turn: worst relative difference live vs offline {worst:.3g}')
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
    params = _params(tmp_path)
    offline = _offline(bag, tmp_path / 'analysis', params)
    live = _live(procs, bag, traj.t.shape[0] - 100, params)
    worst = _compare(live, offline, traj.t.shape[0], 100)
    print(f'poses of paper maneuver 1: worst relative difference live vs offline {worst:.3g}')
    assert worst < 1e-12
