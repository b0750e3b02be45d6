"""``agvpm analyze``: the output bag equals the library chain, read back by ``rosbags``; the
streaming controller path (``ChainStepper`` one command at a time, the pose filter) gives
the same numbers; the report finds where and by how much a motion breaks a limit; bad bags
end in one line with status 2."""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from agvpm_testing import ROOT
from test_bag_support import typestore, write_rosbags_bag

BAGS = ROOT / 'bags'
START = 1_735_689_600_000_000_000


def _config():  # type: ignore[no-untyped-def]
    from agvpm_bringup.config import SuiteConfig, default_params_file
    return SuiteConfig.from_yaml(default_params_file())


def _analyze(*args: str) -> int:
    from agvpm_bringup.tools import analyze
    return analyze.main([*map(str, args), '-q'])


def _read_output(path: pathlib.Path) -> dict[str, list[tuple[int, object]]]:
    """Every message of a bag through rosbags (its own reader and CDR deserializer)."""
    from rosbags.highlevel import AnyReader
    out: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([path], default_typestore=typestore()) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    return out


def _ns(stamp: object) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)  # type: ignore[attr-defined]


def _close(got: np.ndarray, want: np.ndarray, what: str, tol: float = 1e-9) -> float:
    err = float(np.max(np.abs(got - want) / np.maximum(1.0, np.abs(want))))
    assert err < tol, f'{what}: worst relative difference {err:.3g}'
    return err


def _write(path: pathlib.Path, commands) -> pathlib.Path:  # type: ignore[no-untyped-def]
    from agvpm_bringup.tools.make_bags import write_command_bag
    write_command_bag(path, commands)
    return path


def _stepper_results(config, commands, heading=(0.0, 0.0, 0.0)):  # type: ignore[no-untyped-def]
    """The controller's path: validation, then ChainStepper.step one command at a time."""
    from agvpm_bringup.governor import validate_command
    from agvpm_kinematics.rotation import normalize_quat, quat_to_matrix
    stepper = config.chain_stepper(np.asarray(heading, dtype=float))
    out = {}
    last = None
    for k in range(len(commands)):
        c = commands
        stamp = int(c.stamp_ns[k])
        vectors = np.array([c.q_dot[k], c.omega[k], c.q_ddot[k], c.omega_dot[k],
                            c.q_dddot[k], c.omega_ddot[k]])
        problem = validate_command(stamp, last, c.q[k], c.quat[k], vectors,
                                   config.governor.quaternion_tolerance)
        if problem is not None:
            out[k] = problem[0]
            continue
        last = stamp
        jerk = bool(c.has_jerk[k])
        out[k] = stepper.step(stamp * 1e-9, c.q[k], quat_to_matrix(normalize_quat(c.quat[k])),
                              c.q_dot[k], c.omega[k], c.q_ddot[k], c.omega_dot[k],
                              c.q_dddot[k] if jerk else None, c.omega_ddot[k] if jerk else None)
    return out


# ------------------------------------------------------------------ output bag vs the library

def test_output_bag_equals_solve_trajectory(tmp_path: pathlib.Path) -> None:
    """A sample bag through ``agvpm analyze``; the output read with rosbags equals
    ``solve_trajectory`` of the motion the bag was made from, headings starting at 0."""
    from agvpm_bringup.offline.motions import approach_turbulence
    from agvpm_dynamics.chain import solve_trajectory
    config = _config()
    out = tmp_path / 'out'
    assert _analyze(BAGS / 'approach_turbulence', '-o', out) == 0
    traj = approach_turbulence(config.chain.mechanism, 100.0)
    res = solve_trajectory(config.chain, traj, initial_heading=np.zeros(3))
    stamps = START + np.round(traj.t * 1e9).astype(np.int64)
    msgs = _read_output(out)
    n = traj.t.shape[0]
    assert sorted(msgs) == sorted(['/platform/command', '/platform/status']
                                  + [f'/agv{i}/{k}' for i in (1, 2, 3)
                                     for k in ('setpoint', 'torque', 'leg_load')])
    for topic, items in msgs.items():
        assert len(items) == n, topic
        assert [_ns(m.header.stamp) for _, m in items] == stamps.tolist(), topic
        assert [t for t, _ in items] == stamps.tolist(), topic  # logged at the command's time
    for k in range(3):
        i = k + 1
        sp = [m for _, m in msgs[f'/agv{i}/setpoint']]
        tq = [m for _, m in msgs[f'/agv{i}/torque']]
        ld = [m for _, m in msgs[f'/agv{i}/leg_load']]
        assert {m.agv for m in sp + tq + ld} == {i} and {m.mode for m in sp} == {0}
        got = np.array([[m.position.x, m.position.y, m.position.z, m.velocity.x, m.velocity.y,
                         m.acceleration.x, m.acceleration.y, m.steer_angle, m.steer_rate,
                         m.steer_acceleration, m.drive_rate, m.drive_acceleration]
                        for m in sp])
        want = np.column_stack([res.ik.b[:, k], res.ik.b_dot[:, k, :2], res.ik.b_ddot[:, k, :2],
                                res.motion.steer_angle[:, k], res.motion.steer_rate[:, k],
                                res.motion.steer_acceleration[:, k], res.motion.drive_rate[:, k],
                                res.motion.drive_acceleration[:, k]])
        _close(got, want, f'setpoint {i}')
        _close(np.array([[m.drive_torque, m.steer_torque] for m in tq]),
               np.column_stack([res.torques.drive_torque[:, k],
                                res.torques.steer_torque[:, k]]), f'torque {i}')
        got = np.array([[m.force.x, m.force.y, m.force.z, m.moment.x, m.normal_force,
                         m.friction_required, m.leg_angle, m.leg_elevation] for m in ld])
        want = np.column_stack([res.forces.force_on_agv[:, k], res.forces.moment_on_agv[:, k, 0],
                                res.forces.normal_force[:, k], res.forces.mu[:, k],
                                res.ik.gamma[:, k], res.ik.elevation[:, k]])
        _close(got, want, f'leg load {i}')
    status = [m for _, m in msgs['/platform/status']]
    assert {m.state for m in status} <= {0, 1}
    assert [m.commands_received for m in status] == list(range(1, n + 1))
    assert {m.commands_rejected for m in status} == {0}
    _close(np.array([m.max_friction_required for m in status]), res.forces.mu.max(axis=1),
           'status friction')
    # the commands are copied unchanged
    cmd = [m for _, m in msgs['/platform/command']]
    _close(np.array([[m.pose.position.x, m.jerk.z, m.twist.angular.x] for m in cmd]),
           np.column_stack([traj.q[:, 0], traj.q_dddot[:, 2], traj.omega[:, 0]]), 'commands')
    report = json.loads((tmp_path / 'out.feasibility.json').read_text())
    assert report['feasible'] is True and report['commands'] == n
    friction = next(c for c in report['checks'] if c['name'] == 'friction')
    assert friction['worst'] == pytest.approx(float(res.forces.mu.max()), rel=1e-12)
    assert friction['limit'] == config.chain.limits.max_mu


def test_streaming_controller_path_without_jerk(tmp_path: pathlib.Path) -> None:
    """Commands without jerk (eq 24 with the actual, uneven stamps), some with jerk, and some
    the controller refuses: the offline analysis, in windows far shorter than the stream,
    equals ChainStepper fed one command at a time after the controller's validation."""
    from agvpm_bringup.offline import analysis as an
    from agvpm_kinematics import paper_maneuver_2
    config = _config()
    rng = np.random.default_rng(21)
    traj = paper_maneuver_2(config.chain.mechanism, rate_hz=100.0)
    c = an.Commands.from_trajectory(traj, START)
    n = len(c)
    stamps = c.stamp_ns + rng.integers(-3_000_000, 3_000_000, size=n)
    stamps[0] = c.stamp_ns[0]
    has_jerk = np.ones(n, dtype=bool)
    has_jerk[:150] = False
    has_jerk[200:330] = False
    quat = c.quat.copy()
    quat[240] *= 1.01          # refused: not a unit quaternion
    q = c.q.copy()
    q[260, 1] = np.nan         # refused: not finite
    stamps[280] = stamps[279]  # refused: stamp repeats
    c = dataclasses.replace(c, stamp_ns=stamps, has_jerk=has_jerk, quat=quat, q=q)
    expected = _stepper_results(config, c)
    assert expected[240] == 'bad_quaternion' and expected[260] == 'non_finite'
    assert expected[280] == 'stamp_not_increasing'
    windows = []
    an.analyze(c, config, sink=lambda w, _a: windows.append(w), window=37)
    worst = 0.0
    for w in windows:
        for j in range(len(w)):
            res = expected[w.start + j]
            if isinstance(res, str):
                assert not w.solved[j] and w.state[j] == 2
                continue
            got = np.concatenate([w.b[j].ravel(), w.steer_angle[j], w.steer_rate[j],
                                  w.steer_acceleration[j], w.drive_torque[j], w.steer_torque[j],
                                  w.mu[j]])
            want = np.concatenate([res.ik.b.ravel(), res.motion.steer_angle,
                                   res.motion.steer_rate, res.motion.steer_acceleration,
                                   res.torques.drive_torque, res.torques.steer_torque,
                                   res.forces.mu])
            worst = max(worst, _close(got, want, f'command {w.start + j}', 1e-12))
    assert any(np.any(w.steer_acceleration[~np.isnan(w.steer_acceleration)] != 0)
               for w in windows)  # eq 24 is exercised
    # the command line gives the same, through a bag
    executed = np.concatenate([w.executed for w in windows])
    bag = _write(tmp_path / 'in', c)
    out = tmp_path / 'out'
    assert _analyze(bag, '-o', out, '--no-copy-input') == 3  # refused commands: infeasible
    msgs = _read_output(out)
    setpoints = {_ns(m.header.stamp): m for _, m in msgs['/agv2/setpoint']}
    assert sorted(setpoints) == sorted(c.stamp_ns[executed].tolist())
    for k, res in expected.items():
        if isinstance(res, str) or not executed[k]:
            continue
        m = setpoints[int(c.stamp_ns[k])]
        _close(np.array([m.steer_angle, m.steer_acceleration, m.drive_rate]),
               np.array([res.motion.steer_angle[1], res.motion.steer_acceleration[1],
                         res.motion.drive_rate[1]]), f'bag command {k}', 1e-12)
    codes = [(m.code, m.state, m.commands_rejected) for _, m in msgs['/platform/status']]
    for k, code in ((240, 'bad_quaternion'), (260, 'non_finite'),
                    (280, 'stamp_not_increasing')):
        assert codes[k][:2] == (code, 2) and codes[k][2] == codes[k - 1][2] + 1
    assert codes[-1][2] == n - int(executed.sum())


def _supervisor(config, commands):  # type: ignore[no-untyped-def]
    """The live controller's decisions without ROS (``safety.Supervisor``, no ticks): per
    command the published sample (None when refused) and the status code."""
    from agvpm_bringup.governor import PlatformMotion
    from agvpm_bringup.safety import Supervisor
    from agvpm_kinematics.rotation import quat_to_matrix
    sup = Supervisor(config)
    c = commands
    out = []
    for k in range(len(c)):
        jerk = bool(c.has_jerk[k])

        def motion(unit, k=k, jerk=jerk):  # type: ignore[no-untyped-def]
            return PlatformMotion(int(c.stamp_ns[k]) * 1e-9, c.q[k], quat_to_matrix(unit),
                                  c.q_dot[k], c.omega[k], c.q_ddot[k], c.omega_dot[k],
                                  c.q_dddot[k] if jerk else None,
                                  c.omega_ddot[k] if jerk else None)
        vectors = np.array([c.q_dot[k], c.omega[k], c.q_ddot[k], c.omega_dot[k],
                            c.q_dddot[k], c.omega_ddot[k]])
        res = sup.command(int(c.stamp_ns[k]), c.q[k], c.quat[k], vectors, motion,
                          int(c.stamp_ns[k]) * 1e-9)
        out.append((res.sample if res.from_command else None, sup.code))
    return out


@pytest.mark.parametrize('case', ['sample bag', 'too fast', 'stamp jitter', 'late start',
                                  'stamp gap'])
def test_decisions_equal_the_controllers(case: str) -> None:
    """The analysis refuses the first command the controller (``safety.Supervisor``) refuses,
    for the same reason, and publishes the same values for every command before."""
    from agvpm_bringup.offline import analysis as an
    from agvpm_bringup.offline.motions import takeoff_roll
    from agvpm_kinematics import height_for_leg_angle, sample_times, segment
    config = _config()
    mech = config.chain.mechanism
    rng = np.random.default_rng(23)
    t = sample_times(100.0, 4.0)
    high = (0.0, 0.0, height_for_leg_angle(mech, math.radians(60.0)))
    if case == 'sample bag':
        c = an.Commands.from_trajectory(takeoff_roll(mech, 100.0), START)
    elif case == 'too fast':
        c = an.Commands.from_trajectory(segment(t, 1.0, 3.0, high, np.eye(3), (1.7, 0, 0),
                                                (0, 0, 0)), START)
    elif case == 'stamp jitter':  # no jerk: eq 24 on uneven stamps, the limiter objects
        c = an.Commands.from_trajectory(segment(t, 0.5, 3.5, high, np.eye(3), (0.5, 0.3, 0),
                                                (0, 0, 0.3)), START)
        stamps = c.stamp_ns + rng.integers(-3_000_000, 3_000_000, size=len(c))
        stamps[0] = c.stamp_ns[0]
        c = dataclasses.replace(c, stamp_ns=stamps, has_jerk=np.zeros(len(c), dtype=bool))
    elif case == 'late start':  # already moving at the first command: the governor blends
        c = an.Commands.from_trajectory(segment(t, 0.0, 2.0, high, np.eye(3), (0.3, 0, 0),
                                                (0, 0, 0)), START).select(slice(50, None))
    else:
        c = an.Commands.from_trajectory(segment(t, 1.0, 3.0, high, np.eye(3), (0.3, 0, 0),
                                                (0, 0, 0)), START)
        c = c.select(np.r_[0:150, 180:len(c)])  # 0.31 s without commands
    windows = []
    result = an.analyze(c, config, sink=lambda w, _a: windows.append(w), window=64)
    executed = np.concatenate([w.executed for w in windows])
    codes = [result.status_table[k][0] for w in windows for k in w.code]
    steer = np.concatenate([w.steer_angle for w in windows])
    torque = np.concatenate([w.drive_torque for w in windows])
    live = _supervisor(config, c)
    live_first = next((k for k, (s, _) in enumerate(live) if s is None), None)
    first = None if executed.all() else int(np.argmax(~executed))
    assert first == live_first
    if first is not None:
        assert codes[first] == live[first][1]
    for k in range(len(c) if first is None else first):
        sample, code = live[k]
        if case == 'late start':
            continue  # the controller publishes its blend (status 'blending'), not the command
        assert code == codes[k]
        _close(np.concatenate([sample.steer_angle, sample.drive_torque]),
               np.concatenate([steer[k], torque[k]]), f'command {k}', 1e-12)
    expected = {'sample bag': None, 'too fast': 'agv_speed_limit',
                'stamp jitter': 'setpoint_jump', 'late start': None, 'stamp gap': 'stamp_gap'}
    assert (None if first is None else codes[first]) == expected[case]
    assert result.feasible == (expected[case] is None)
    if case == 'late start':
        assert result.report['warnings'] == {'blending': 1}


def test_vectorised_limiter_equals_the_controllers_per_sample() -> None:
    """``setpoint_jumps`` over a whole stream equals ``SetpointLimiter.problem`` asked sample
    by sample (each sample then committed), on a stream where it objects often."""
    from agvpm_bringup.governor import PlatformMotion
    from agvpm_bringup.offline import analysis as an
    from agvpm_bringup.safety import SetpointLimiter, SetpointLimits, solve
    from agvpm_dynamics.chain import solve_trajectory
    from agvpm_kinematics import height_for_leg_angle, sample_times, segment
    config = _config()
    mech = config.chain.mechanism
    rng = np.random.default_rng(24)
    t = sample_times(100.0, 4.0)
    traj = segment(t, 0.5, 3.5, (0.0, 0.0, height_for_leg_angle(mech, math.radians(60.0))),
                   np.eye(3), (0.5, 0.3, 0.0), (0.0, 0.0, 0.3))
    t = t + rng.uniform(-3e-3, 3e-3, size=t.shape) * (np.arange(t.size) > 0)
    t = np.round(t * 1e9) * 1e-9  # whole-nanosecond stamps, as messages carry them
    # with the jerk (exact steer acceleration) the chain does not depend on the stamps
    res = solve_trajectory(config.chain, traj, np.zeros(3))
    limits = SetpointLimits.from_config(config)
    cur = an.WheelStates.of(res, t)
    jumps = an.setpoint_jumps(limits, cur, *cur.shifted(None))
    limiter = SetpointLimiter(limits, config.chain.agv)
    stepper = config.chain_stepper(np.zeros(3))
    found = []
    for k in range(t.size):
        m = PlatformMotion(float(t[k]), traj.q[k], traj.R[k], traj.q_dot[k], traj.omega[k],
                           traj.q_ddot[k], traj.omega_dot[k], traj.q_dddot[k],
                           traj.omega_ddot[k])
        out = solve(stepper, m, config.workspace)
        stamp_ns = round(float(t[k]) * 1e9)  # the controller works on the published stamps
        found.append(limiter.problem(out, stamp_ns) is not None)
        limiter.commit(out, stamp_ns)
    assert 5 < sum(found) < t.size - 5  # the stream exercises both answers
    np.testing.assert_array_equal(jumps.any(axis=-1), np.array(found))


def test_look_ahead_equals_the_library_default() -> None:
    from agvpm_bringup.offline import analysis as an
    from agvpm_dynamics.chain import solve_trajectory
    from agvpm_kinematics import paper_maneuver_2
    config = _config()
    traj = paper_maneuver_2(config.chain.mechanism, rate_hz=200.0)
    res = solve_trajectory(config.chain, traj)
    windows = []
    an.analyze(an.Commands.from_trajectory(traj, START), config, None,
               sink=lambda w, _a: windows.append(w), window=101)
    steer = np.concatenate([w.steer_angle for w in windows])
    _close(steer, res.motion.steer_angle, 'look-ahead steer angle', 1e-12)
    zero = np.concatenate([w.steer_angle for w in an.iter_windows(
        an.Commands.from_trajectory(traj, START), config)])
    assert np.abs(zero[0]).max() == 0.0  # the controller's default: held at 0 before moving
    assert np.abs(steer[0]).max() > 0.5


def test_initial_heading_option(tmp_path: pathlib.Path) -> None:
    out = tmp_path / 'out'
    assert _analyze(BAGS / 'paper_maneuver_1', '-o', out, '--initial-heading-deg', '30') == 0
    first = _read_output(out)['/agv3/setpoint'][0][1]
    assert first.steer_angle == pytest.approx(math.radians(30.0), abs=1e-15)  # held at rest


# ------------------------------------------------------------------------------- the report

def test_infeasible_motion_where_and_by_how_much(tmp_path: pathlib.Path) -> None:
    """1.7 m in 2 s at 60 deg legs: the AGVs exceed 1.5 m/s around the middle of the move.
    The report's span and worst value equal a direct computation from the library's b_dot;
    the output bag has no setpoint there and REJECTED statuses with the speed code."""
    from agvpm_bringup.offline import analysis as an
    from agvpm_dynamics.chain import solve_trajectory
    from agvpm_kinematics import height_for_leg_angle, sample_times, segment
    config = _config()
    mech = config.chain.mechanism
    t = sample_times(100.0, 4.0)
    traj = segment(t, 1.0, 3.0, (0.0, 0.0, height_for_leg_angle(mech, math.radians(60.0))),
                   np.eye(3), (1.7, 0.0, 0.0), (0.0, 0.0, 0.0))
    bag = _write(tmp_path / 'fast', an.Commands.from_trajectory(traj, START))
    out = tmp_path / 'out'
    report_path = tmp_path / 'report.json'
    assert _analyze(bag, '-o', out, '--report', report_path) == 3
    report = json.loads(report_path.read_text())
    assert report['feasible'] is False
    speed = np.hypot(*np.moveaxis(solve_trajectory(config.chain, traj,
                                                   np.zeros(3)).ik.b_dot[..., :2], -1, 0))
    over = np.flatnonzero(speed.max(axis=1) > config.chain.agv_limits.max_speed)
    check = next(c for c in report['checks'] if c['name'] == 'agv_speed')
    assert not check['ok'] and check['violations'] == over.size
    assert check['spans_total'] == 1
    assert check['spans'][0]['start_t'] == pytest.approx(t[over[0]], abs=1e-9)
    assert check['spans'][0]['end_t'] == pytest.approx(t[over[-1]], abs=1e-9)
    assert check['worst'] == pytest.approx(float(speed.max()), rel=1e-12)
    assert check['worst_t'] == pytest.approx(float(t[np.argmax(speed.max(axis=1))]), abs=1e-9)
    assert check['margin'] == pytest.approx(1.5 - float(speed.max()), rel=1e-9)
    others = {c['name']: c for c in report['checks'] if c['name'] != 'agv_speed'}
    # the final limiter also bounds the drive rate: it objects within the same span only
    continuity = others.pop('setpoint_continuity')
    span = check['spans'][0]
    assert all(span['start_t'] <= s['start_t'] and s['end_t'] <= span['end_t']
               for s in continuity['spans'])
    assert all(c['ok'] for c in others.values())
    assert report['refusals'] == {'agv_speed_limit': int(over.size)}
    msgs = _read_output(out)
    stamps = START + np.round(t * 1e9).astype(np.int64)
    refused = set(stamps[over].tolist())
    assert {_ns(m.header.stamp) for _, m in msgs['/agv1/setpoint']} == \
        set(stamps.tolist()) - refused
    for _, m in msgs['/platform/status']:
        if _ns(m.header.stamp) in refused:
            assert (m.state, m.code) == (2, 'agv_speed_limit')
            assert 'speed limit' in m.reason
    # --include-refused writes their values too, to show by how much
    out2 = tmp_path / 'out2'
    assert _analyze(bag, '-o', out2, '--include-refused') == 3
    assert len(_read_output(out2)['/agv1/setpoint']) == t.shape[0]


def test_pose_topic_goes_through_the_controllers_pose_filter(tmp_path: pathlib.Path) -> None:
    """PoseStamped with uneven stamps: the analysis equals the controller's path, the pose
    filter and ChainStepper one pose at a time."""
    from agvpm_bringup.offline import analysis as an
    from agvpm_bringup.pose_filter import PoseDifferentiator
    from agvpm_kinematics import paper_maneuver_1
    from agvpm_kinematics.rotation import quat_to_matrix
    config = _config()
    rng = np.random.default_rng(22)
    traj = paper_maneuver_1(config.chain.mechanism, rate_hz=100.0)
    c = an.Commands.from_trajectory(traj, START)
    stamps = c.stamp_ns + rng.integers(-300_000, 300_000, size=len(c))
    stamps[0] = c.stamp_ns[0]
    store = typestore()
    t = store.types
    messages = []
    for k in range(len(c)):
        p, o = c.q[k], c.quat[k]
        s = int(stamps[k])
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
    out = tmp_path / 'out'
    # /platform/pose is found without --topic; the stamp jitter makes the filter's
    # acceleration noisy, which may break a limit: compare every value anyway
    assert _analyze(bag, '-o', out, '--include-refused') in (0, 3)
    filt = PoseDifferentiator(config.governor.quaternion_tolerance)
    stepper = config.chain_stepper(np.zeros(3))
    got = {_ns(m.header.stamp): m for _, m in _read_output(out)['/agv1/torque']}
    assert len(got) == len(c)
    for k in range(len(c)):
        m = filt.update(int(stamps[k]) * 1e-9, c.q[k], c.quat[k])
        res = stepper.step(m.t, m.q, quat_to_matrix(c.quat[k]), m.v, m.w, m.a, m.alpha)
        msg = got[int(stamps[k])]
        _close(np.array([msg.drive_torque, msg.steer_torque]),
               np.array([res.torques.drive_torque[0], res.torques.steer_torque[0]]),
               f'pose {k}', 1e-9)


# ------------------------------------------------------------------------------- bad input

def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, '-m', 'agvpm_bringup.tools.analyze', *args],
                          capture_output=True, text=True, timeout=120)


def bad_bags(tmp: pathlib.Path) -> dict[str, pathlib.Path]:
    """Bags that must be refused, by what is wrong with them (shared with the plot tests)."""
    import shutil

    from agvpm_bringup.tools.bagio.writer import BagWriter
    from agvpm_bringup.offline.outputs import topic_meta
    src = BAGS / 'takeoff_roll' / 'takeoff_roll_0.mcap'
    out: dict[str, pathlib.Path] = {'missing': tmp / 'nothing-here'}
    (tmp / 'empty_dir').mkdir()
    out['empty directory'] = tmp / 'empty_dir'
    with BagWriter(tmp / 'no_messages', fsync=False) as w:
        w.add_topic(topic_meta('/platform/command', 'agvpm_msgs/msg/PlatformCommand'))
    out['no messages'] = tmp / 'no_messages'
    data = src.read_bytes()
    (tmp / 'truncated.mcap').write_bytes(data[:len(data) // 2])
    out['truncated'] = tmp / 'truncated.mcap'
    corrupt = bytearray(data)
    for k in range(2000, 2064):
        corrupt[k] ^= 0x5A
    (tmp / 'corrupt.mcap').write_bytes(bytes(corrupt))
    out['corrupt chunk'] = tmp / 'corrupt.mcap'
    (tmp / 'text.mcap').write_text('not a bag\n')
    out['not a bag'] = tmp / 'text.mcap'
    store = typestore()
    s = store.types['std_msgs/msg/String'](data='hello')
    write_rosbags_bag(tmp / 'wrong_type', [('/platform/command', 'std_msgs/msg/String', 1, s)],
                      store)
    out['wrong type'] = tmp / 'wrong_type'
    write_rosbags_bag(tmp / 'other_topic', [('/chatter', 'std_msgs/msg/String', 1, s)], store)
    out['no command topic'] = tmp / 'other_topic'
    shutil.copytree(BAGS / 'takeoff_roll', tmp / 'missing_file')
    (tmp / 'missing_file' / 'takeoff_roll_0.mcap').unlink()
    out['file named in metadata missing'] = tmp / 'missing_file'
    return out


def test_bad_bags_end_in_one_line(tmp_path: pathlib.Path) -> None:
    for what, path in bad_bags(tmp_path).items():
        proc = _run(str(path), '--no-output')
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2, (what, proc.returncode, proc.stderr)
        assert len(lines) == 1 and lines[0].startswith('agvpm analyze: '), (what, proc.stderr)
        assert 'Traceback' not in proc.stderr and proc.stdout == '', what
    proc = _run(str(BAGS / 'takeoff_roll'), '--no-output', '--params', str(tmp_path / 'x.yaml'))
    assert proc.returncode == 2 and 'parameter file' in proc.stderr
    proc = _run(str(BAGS / 'takeoff_roll'), '--no-output', '--topic', '/platform/pose')
    assert proc.returncode == 2 and 'no topic /platform/pose' in proc.stderr


def test_feasible_bag_prints_the_report(tmp_path: pathlib.Path) -> None:
    proc = _run(str(BAGS / 'coordinated_turn'), '-o', str(tmp_path / 'o'))
    assert proc.returncode == 0, proc.stderr
    assert 'FEASIBLE' in proc.stdout and 'friction mu' in proc.stdout
    assert (tmp_path / 'o.feasibility.json').is_file()
