"""The controller's decisions without ROS: assessment, chain forks, the setpoint limiter and
the Supervisor (TRACK identity with the library, rejection, brake, blend, stop, fuzz).

Independent references: the library's batch chain (``solve_trajectory``) for TRACK, direct
formulas on the published fields for the setpoint limits (:func:`step_ratios`, simpler
bounds than the limiter's own reachability test), the closed-form rest pose for the brake.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agvpm_bringup.config import SuiteConfig, default_params_file
from agvpm_bringup.governor import Mode, PlatformMotion
from agvpm_bringup.safety import (ChainOutputs, SetpointLimiter, SetpointLimits, SetpointMode,
                                  State, Supervisor, WheelState, assess, measured_pose,
                                  solve)
from agvpm_dynamics.chain import solve_trajectory
from agvpm_kinematics import paper_maneuver_1, paper_maneuver_2, platform_ik
from agvpm_kinematics.maneuvers import height_for_leg_angle, segment
from agvpm_kinematics.rotation import matrix_to_quat, quat_to_matrix, rotvec_to_matrix

CONFIG = SuiteConfig.from_yaml(default_params_file())
LIMITS = SetpointLimits.from_config(CONFIG)
T0_NS = 1_000_000_000_000  # stamps of the test streams start at 1000 s


# -- helpers -----------------------------------------------------------------------------------

def _ns(t: float) -> int:
    """Seconds -> integer nanoseconds (setpoint stamps)."""
    return int(round(float(t) * 1e9))


def command(traj, k: int, t0_ns: int = T0_NS):  # type: ignore[no-untyped-def]
    """Sample k of a trajectory as Supervisor.command arguments (stamp, q, quat, vectors, f)."""
    stamp = t0_ns + int(round(float(traj.t[k]) * 1e9))
    vectors = np.array([traj.q_dot[k], traj.omega[k], traj.q_ddot[k], traj.omega_dot[k],
                        traj.q_dddot[k], traj.omega_ddot[k]])

    def motion(unit: np.ndarray) -> PlatformMotion:
        return PlatformMotion(stamp * 1e-9, traj.q[k], quat_to_matrix(unit), *vectors)

    return stamp, traj.q[k].copy(), matrix_to_quat(traj.R[k]), vectors, motion


def step_ratios(samples: list[tuple[float, int, ChainOutputs]], lim: SetpointLimits
                ) -> dict[str, float]:
    """Worst ratio, over consecutive published samples (t, mode, outputs), of each setpoint
    step to its limit (> 1: violated). A heading step right after a setpoint at rest in
    TRACK mode (the AGV steers in place before its first motion) is reported apart as
    ``presteer`` (rad)."""
    worst = dict.fromkeys(('steer_rate', 'steer_rate_change', 'heading_change', 'drive_rate',
                           'drive_rate_change', 'drive_acceleration',
                           'drive_acceleration_change', 'position_change'), 0.0)
    worst['presteer'] = 0.0
    r = lim.wheel_radius
    for (t0, _, a), (t1, mode, b) in zip(samples, samples[1:], strict=False):
        dt = t1 - t0
        assert dt > 0, 'setpoint times must increase'
        ratios = {
            'steer_rate': np.abs(b.steer_rate) / lim.max_steer_rate,
            'steer_rate_change': np.abs(b.steer_rate - a.steer_rate)
            / (lim.max_steer_acceleration * dt),
            'drive_rate': np.abs(b.drive_rate) / lim.max_drive_rate,
            'drive_rate_change': np.abs(b.drive_rate - a.drive_rate)
            / (lim.max_drive_acceleration * dt + lim.max_drive_jerk * dt * dt / 4),
            'drive_acceleration': np.abs(b.drive_acceleration) / lim.max_drive_acceleration,
            'drive_acceleration_change': np.abs(b.drive_acceleration - a.drive_acceleration)
            / (lim.max_drive_jerk * dt),
            'position_change': np.linalg.norm((b.b - a.b)[:, :2], axis=1)
            / (lim.max_drive_rate * r * dt),
        }
        heading = np.abs(b.steer_angle - a.steer_angle) / (
            lim.max_steer_rate * dt + lim.max_steer_acceleration * dt * dt / 4)
        at_rest = (np.abs(a.drive_rate) * r < lim.rest_speed) & (a.steer_rate == 0.0)
        presteer = at_rest & (mode == int(SetpointMode.TRACK))
        ratios['heading_change'] = np.where(presteer, 0.0, heading)
        worst['presteer'] = max(worst['presteer'], float(np.max(np.where(
            presteer, np.abs(b.steer_angle - a.steer_angle), 0.0))))
        for key, value in ratios.items():
            worst[key] = max(worst[key], float(np.max(value)))
    return worst


class Harness:
    """A Supervisor driven by a command list and a 100 Hz tick on a simulated wall clock."""

    def __init__(self, tick_rate: float = 100.0) -> None:
        self.sup = Supervisor(CONFIG, tick_rate)
        self.period = 1.0 / tick_rate
        self.wall = 0.0
        self.next_tick = 0.0
        self.samples: list[tuple[float, int, ChainOutputs]] = []
        self.events: list[tuple[float, str, str, int]] = []  # wall, code, mode, rejected

    def _record(self, outcome) -> None:  # type: ignore[no-untyped-def]
        if outcome.sample is not None:
            assert outcome.sample.all_finite()
            self.samples.append((outcome.stamp_ns * 1e-9, int(outcome.mode), outcome.sample))
        self.events.append((self.wall, self.sup.code, self.sup.governor.mode.value,
                            self.sup.rejected))

    def run_until(self, wall: float) -> None:
        while self.next_tick <= wall:
            self.wall = self.next_tick
            self._record(self.sup.tick(self.wall))
            self.next_tick += self.period
        self.wall = wall

    def send(self, wall: float, args) -> None:  # type: ignore[no-untyped-def]
        self.run_until(wall)
        self._record(self.sup.command(*args, wall))


def _play(h: Harness, traj, start_wall: float = 0.0, skip=(), edit=None) -> None:  # type: ignore[no-untyped-def]
    for k in range(len(traj.t)):
        if k in skip:
            continue
        args = command(traj, k)
        if edit is not None and k in edit:
            args = edit[k](args)
        h.send(start_wall + float(traj.t[k]), args)


# -- assessment and forks ----------------------------------------------------------------------

def _rest(z: float, a=(0.0, 0.0, 0.0), v=(0.0, 0.0, 0.0)) -> PlatformMotion:
    zero = np.zeros(3)
    return PlatformMotion(0.0, np.array([0.0, 0.0, z]), np.eye(3), np.array(v, float), zero,
                          np.array(a, float), zero)


@pytest.mark.parametrize(('motion', 'code'), [
    (_rest(0.5), 'unreachable'),
    (_rest(height_for_leg_angle(CONFIG.chain.mechanism, math.radians(44.0))),
     'leg_angle_limit'),  # friction is exceeded too below 45 deg; the leg angle is the cause
    (_rest(0.15, a=(3.0, 0.0, -4.0)), 'friction_limit'),
    (_rest(0.15, v=(2.0, 0.0, 0.0)), 'agv_speed_limit'),
    (_rest(0.15, v=(0.4, 0.0, 0.0), a=(0.0, 0.0, 8.0)), 'agv_acceleration_limit'),
    (_rest(0.15), None),
])
def test_assess_codes_and_precedence(motion: PlatformMotion, code: str | None) -> None:
    out = solve(CONFIG.chain_stepper(np.zeros(3)), motion, CONFIG.workspace)
    problem = assess(out, CONFIG)
    assert (problem and problem[0]) == code, problem
    if code in ('agv_speed_limit', 'agv_acceleration_limit'):
        assert assess(out, CONFIG, actuators=False) is None


def test_fork_leaves_the_chain_untouched() -> None:
    traj = paper_maneuver_1(CONFIG.chain.mechanism, rate_hz=100.0)
    a, b = CONFIG.chain_stepper(np.zeros(3)), CONFIG.chain_stepper(np.zeros(3))
    wild = PlatformMotion(0.0, traj.q[150], traj.R[150], np.array([0.0, -1.0, 0.0]),
                          np.zeros(3), np.zeros(3), np.zeros(3))
    for k in range(len(traj.t)):
        m = PlatformMotion(float(traj.t[k]), traj.q[k], traj.R[k], traj.q_dot[k],
                           traj.omega[k], traj.q_ddot[k], traj.omega_dot[k])
        if k % 7 == 3:  # try a wild sample on a fork, as the controller does
            solve(a.copy(), dataclasses.replace(wild, t=m.t + 1e-3), CONFIG.workspace)
        out_a, out_b = solve(a, m, CONFIG.workspace), solve(b, m, CONFIG.workspace)
        assert np.array_equal(out_a.steer_angle, out_b.steer_angle)
        assert np.array_equal(out_a.steer_acceleration, out_b.steer_acceleration)


# -- the limiter -------------------------------------------------------------------------------

def _chain_outputs(traj) -> list[ChainOutputs]:  # type: ignore[no-untyped-def]
    stepper = CONFIG.chain_stepper(np.zeros(3))
    return [solve(stepper, PlatformMotion(float(traj.t[k]), traj.q[k], traj.R[k],
                                          traj.q_dot[k], traj.omega[k], traj.q_ddot[k],
                                          traj.omega_dot[k], traj.q_dddot[k],
                                          traj.omega_ddot[k]), CONFIG.workspace)
            for k in range(len(traj.t))]


def test_library_maneuvers_pass_the_step_check_but_for_the_presteer() -> None:
    for make, rate in ((paper_maneuver_1, 100.0), (paper_maneuver_1, 1000.0),
                       (paper_maneuver_2, 100.0)):
        traj = make(CONFIG.chain.mechanism, rate_hz=rate)
        outs = _chain_outputs(traj)
        lim = SetpointLimiter(LIMITS, CONFIG.chain.agv)
        strict = []
        for k, out in enumerate(outs):
            assert lim.problem(out, _ns(traj.t[k])) is None, (make.__name__, rate, k)
            if lim.state is not None and lim.problem(out, _ns(traj.t[k]),
                                                     presteer=False) is not None:
                strict.append(k)
            lim.commit(out, _ns(traj.t[k]))
        moving = np.array([np.linalg.norm(o.b_dot[:, :2], axis=1)
                           >= CONFIG.chain.agv.hold_speed for o in outs])
        first_motion = set(np.argmax(moving, axis=0).tolist())  # per AGV
        # the wheels are seeded at heading 0; the first motion is diagonal (maneuver 1)
        # or tangential (maneuver 2): a heading step at each AGV's first motion only
        assert strict and set(strict) <= first_motion, (make.__name__, rate, strict)



@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2 ** 32 - 1), dt=st.sampled_from([1e-3, 0.01, 0.0137, 0.1]),
       scale=st.sampled_from([1e-3, 0.1, 1.0, 100.0]))
def test_limited_setpoints_stay_within_the_limits(seed: int, dt: float, scale: float) -> None:
    """From any state within the limits toward any reference, the limited sample keeps every
    setpoint limit and is consistent (heading and drive rate integrate their rates)."""
    rng = np.random.default_rng(seed)
    lim = LIMITS
    prev = WheelState(
        0, rng.uniform(-10, 10, 3), rng.uniform(-1, 1, 3) * lim.max_steer_rate,
        rng.uniform(-1, 1, 3) * lim.max_drive_rate,
        rng.uniform(-1, 1, 3) * lim.max_drive_acceleration, rng.normal(size=(3, 3)),
        rng.normal(size=(3, 3)))
    ref = _chain_outputs(paper_maneuver_1(CONFIG.chain.mechanism, rate_hz=10.0))[20]
    ref = ChainOutputs(**{**vars(ref),
                          'b_dot': rng.normal(size=(3, 3)) * scale,
                          'b_ddot': rng.normal(size=(3, 3)) * scale * 10,
                          'steer_angle': rng.normal(size=3) * scale,
                          'steer_rate': rng.normal(size=3) * scale,
                          'drive_rate': rng.normal(size=3) * scale * 50})
    limiter = SetpointLimiter(lim, CONFIG.chain.agv)
    limiter.state = prev
    out, unchanged = limiter.limit(ref, _ns(dt))
    assert out.all_finite()
    if unchanged:
        assert limiter.problem(ref, _ns(dt), presteer=False) is None
        return
    eps = 1e-9
    r = lim.wheel_radius
    assert np.all(np.abs(out.steer_rate) <= lim.max_steer_rate * (1 + eps))
    assert np.all(np.abs(out.steer_rate - prev.steer_rate)
                  <= lim.max_steer_acceleration * dt * (1 + eps))
    assert np.allclose(out.steer_angle - prev.steer_angle,
                       0.5 * dt * (out.steer_rate + prev.steer_rate), rtol=0, atol=1e-12)
    assert np.all(np.abs(out.drive_acceleration) <= lim.max_drive_acceleration * (1 + eps))
    assert np.all(np.abs(out.drive_acceleration - prev.drive_acceleration)
                  <= lim.max_drive_jerk * dt * (1 + eps))
    assert np.allclose(out.drive_rate - prev.drive_rate,
                       0.5 * dt * (out.drive_acceleration + prev.drive_acceleration),
                       rtol=0, atol=1e-9)
    u = np.stack([np.cos(out.steer_angle), np.sin(out.steer_angle)], axis=-1)
    assert np.allclose(out.b_dot[:, :2], r * out.drive_rate[:, None] * u, atol=1e-12)
    assert np.array_equal(out.b, ref.b)  # the position stays the plan


def test_limiter_converges_back_to_the_library() -> None:
    """Knocked off a moving reference (heading 0.5 rad off, speed 0.2 m/s off), the limited
    setpoints rejoin it and then pass it through unchanged."""
    traj = segment(np.arange(0, 4.0, 0.01), 0.5, 3.5, [0.0, 0.0, 0.15], np.eye(3),
                   [0.6, 0.3, 0.0], [0.0, 0.0, 0.0])
    outs = _chain_outputs(traj)
    lim = SetpointLimiter(LIMITS, CONFIG.chain.agv)
    k0 = 150
    ref = outs[k0]
    off = {'steer_angle': ref.steer_angle + 0.5,
           'drive_rate': ref.drive_rate + 0.2 / LIMITS.wheel_radius}
    start = ChainOutputs(**{**vars(ref), **off})
    lim.commit(start, _ns(traj.t[k0]))
    samples = [(float(traj.t[k0]), 0, start)]
    joined = None
    for k in range(k0 + 1, len(outs)):
        out, unchanged = lim.limit(outs[k], _ns(traj.t[k]))
        lim.commit(out, _ns(traj.t[k]))
        samples.append((float(traj.t[k]), 1, out))
        if unchanged and joined is None:
            joined = float(traj.t[k] - traj.t[k0])
        if joined is not None:
            assert unchanged, 'left the reference again'
    assert joined is not None and joined < 0.6, joined
    worst = step_ratios(samples, LIMITS)
    assert max(worst.values()) <= 1.0 + 1e-9, worst


# -- the supervisor ----------------------------------------------------------------------------

def test_track_is_the_library_bit_for_bit() -> None:
    for make in (paper_maneuver_1, paper_maneuver_2):
        traj = make(CONFIG.chain.mechanism, rate_hz=100.0)
        h = Harness()
        _play(h, traj)
        h.run_until(float(traj.t[-1]) + 1.0)
        track = [out for _, mode, out in h.samples if mode == int(SetpointMode.TRACK)]
        assert len(track) == len(traj.t)
        lib = solve_trajectory(CONFIG.chain, traj, initial_heading=np.zeros(3))
        # (the batch chain and the quaternion round trip of a command differ in the last bits)
        for k, out in enumerate(track):
            assert np.allclose(out.b, lib.ik.b[k], rtol=0, atol=1e-12)
            for name in ('steer_angle', 'steer_rate', 'steer_acceleration', 'drive_rate',
                         'drive_acceleration'):
                assert np.allclose(getattr(out, name), getattr(lib.motion, name)[k],
                                   rtol=1e-12, atol=1e-12), (make.__name__, k, name)
        codes = [e[1] for e in h.events]
        assert set(codes) == {'', 'command_timeout'}
        assert h.sup.governor.mode == Mode.HOLD  # the timeout after the end, at rest
        worst = step_ratios(h.samples, LIMITS)
        assert max(v for k, v in worst.items() if k != 'presteer') <= 1.0 + 1e-9, worst


def _nan(args):  # type: ignore[no-untyped-def]
    stamp, q, quat, vectors, motion = args
    q = q.copy()
    q[1] = math.nan
    return stamp, q, quat, vectors, motion


@pytest.mark.parametrize(('k_bad', 'duration'), [(150, 8.0), (200, 16.0), (250, 8.0)])
def test_rejection_mid_maneuver_brakes_smoothly_and_blends_back(k_bad: int,
                                                                duration: float) -> None:
    """Refused at 0.73, 1.47 (top speed: 2.2 m to stop) and 0.76 m/s; the blend back at
    0.2 m/s relative speed then takes up to 11 s."""
    traj = paper_maneuver_1(CONFIG.chain.mechanism, rate_hz=100.0, duration=duration)
    h = Harness()
    _play(h, traj, edit={k_bad: _nan})
    h.run_until(float(traj.t[-1]) + 1.0)
    events = h.events
    refused = [e for e in events if e[1] == 'non_finite']
    assert refused and refused[0][3] == 1
    t_bad = (T0_NS * 1e-9) + float(traj.t[k_bad])
    brake = [(t, out) for t, mode, out in h.samples if mode == int(SetpointMode.HOLD)
             and t > t_bad - 0.01]
    speeds = np.array([np.abs(out.drive_rate).max() * LIMITS.wheel_radius for _, out in brake])
    # the AGVs slow down to rest (they never speed up by more than the acceleration the
    # brake had to ramp out: a^2 / (2 jerk))
    a0 = np.linalg.norm(traj.q_ddot[k_bad - 1])
    assert speeds.max() <= speeds[0] + a0 ** 2 / (2 * CONFIG.governor.stop_jerk) + 1e-3
    assert speeds[-1] == 0.0
    worst = step_ratios(h.samples, LIMITS)
    assert max(v for k, v in worst.items() if k != 'presteer') <= 1.0 + 1e-9, worst
    # back in TRACK at the final pose (the stream ends at rest after t = 3 s)
    assert h.sup.governor.mode == Mode.HOLD
    assert np.linalg.norm(h.sup.governor.executed.q - traj.q[-1]) < 1e-3


def test_timeout_stop_resume_and_stale_commands() -> None:
    traj = segment(np.arange(0, 9.0, 0.01), 0.2, 5.8, [0.0, 0.0, 0.15], np.eye(3),
                   [1.5, 0.0, 0.0], [0.0, 0.0, 0.0])
    h = Harness()
    n = len(traj.t)
    _play(h, traj, skip=range(150, n))  # a gap from 1.5 s on: command timeout
    h.run_until(2.5)
    assert h.sup.code == 'command_timeout' and h.sup.governor.mode == Mode.HOLD
    decel = [out.drive_acceleration for t, mode, out in h.samples
             if mode == int(SetpointMode.STOP)]
    # pure translation: the AGVs decelerate like the platform
    assert np.abs(np.array(decel)).max() * LIMITS.wheel_radius <= (
        CONFIG.governor.stop_deceleration * (1 + 1e-9))
    h.sup.stop()
    for k in range(250, 300):  # ignored while stopped
        h.send(float(traj.t[k]), command(traj, k))
    assert h.sup.code == 'stop_requested' and h.sup.governor.mode == Mode.HOLD
    h.sup.resume()
    assert h.sup.code == 'resume_requested'
    for k in range(300, n):
        h.send(float(traj.t[k]), command(traj, k))
    h.run_until(float(traj.t[-1]) + 1.0)
    assert [e[1] for e in h.events].count('blending') > 10
    assert np.linalg.norm(h.sup.governor.executed.q - traj.q[-1]) < 1e-3
    worst = step_ratios(h.samples, LIMITS)
    assert max(v for k, v in worst.items() if k != 'presteer') <= 1.0 + 1e-9, worst


_OPS = st.sampled_from(['valid', 'valid', 'valid', 'valid', 'nan', 'inf', 'huge', 'zero_quat',
                        'skew_quat', 'high', 'low', 'fast', 'repeat', 'back', 'burst', 'gap',
                        'stop', 'resume', 'jump'])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ops=st.lists(_OPS, min_size=20, max_size=120), seed=st.integers(0, 2 ** 16))
def test_supervisor_fuzz(ops: list[str], seed: int) -> None:
    """Random mixes of valid motion and garbage: nothing non-finite is published, every
    refusal has a code and a reason, setpoints stay within the limits throughout."""
    rng = np.random.default_rng(seed)
    traj = segment(np.arange(0, 4.0, 0.01), 0.2, 3.2, [0.0, 0.0, 0.15], np.eye(3),
                   [0.9, -0.6, 0.005], [0.0, 0.0, 0.3])
    h = Harness()
    k, wall = 0, 0.0
    for op in ops:
        k = min(k + 1, len(traj.t) - 1)
        wall += 0.01
        args = command(traj, k)
        stamp, q, quat, vectors, motion = args
        rejected = h.sup.rejected
        if op == 'stop':
            h.run_until(wall)
            h.sup.stop()
            continue
        if op == 'resume':
            h.run_until(wall)
            h.sup.resume()
            continue
        if op == 'gap':
            wall += rng.uniform(0.1, 1.5)
        if op == 'burst':
            for _ in range(int(rng.integers(2, 20))):
                k = min(k + 1, len(traj.t) - 1)
                h.send(wall, command(traj, k))
            continue
        bad = {'nan': 'non_finite', 'inf': 'non_finite', 'huge': 'out_of_range',
               'zero_quat': 'bad_quaternion', 'skew_quat': 'bad_quaternion',
               'repeat': 'stamp_not_increasing', 'back': 'stamp_not_increasing'}
        if op in ('nan', 'inf'):
            vectors = vectors.copy()
            bad_value = math.nan if op == 'nan' else -math.inf
            vectors[rng.integers(0, 6), rng.integers(0, 3)] = bad_value
        elif op == 'huge':
            q = q.copy()
            q[rng.integers(0, 3)] = 1e300
        elif op == 'zero_quat':
            quat = np.zeros(4)
        elif op == 'skew_quat':
            quat = quat * 1.05
        elif op == 'high':
            q = q + np.array([0, 0, 0.2])
        elif op == 'low':
            q = q - np.array([0, 0, 0.02])
        elif op == 'fast':
            vectors = vectors.copy()
            vectors[0] = [2.0, 0, 0]
        elif op == 'jump':
            q = q + np.array([0.05, 0.0, 0.0])
        elif op in ('repeat', 'back') and h.sup.last_stamp_ns is not None:
            stamp = h.sup.last_stamp_ns - (0 if op == 'repeat' else 10_000_000)
        else:
            bad.pop(op, None)
        h.send(wall, (stamp, q, quat, vectors, motion))
        if op in bad and not (op in ('repeat', 'back') and h.sup.last_stamp_ns is None):
            assert h.sup.rejected == rejected + 1 and h.sup.code == bad[op], (op, h.sup.code)
        if h.sup.rejected > rejected:
            assert h.sup.state == State.REJECTED and h.sup.code and h.sup.reason
    h.run_until(wall + 3.0)
    worst = step_ratios(h.samples, LIMITS)
    assert max(v for key, v in worst.items() if key != 'presteer') <= 1.0 + 1e-9, worst


def test_a_refused_far_future_stamp_does_not_block_the_stream() -> None:
    traj = segment(np.arange(0, 5.0, 0.01), 0.2, 2.2, [0.0, 0.0, 0.15], np.eye(3),
                   [0.3, 0.0, 0.0], [0.0, 0.0, 0.0])
    h = Harness()
    _play(h, traj, skip=range(100, len(traj.t)))
    h.send(1.005, command(traj, 100, t0_ns=T0_NS + 3600 * 10 ** 9))  # an hour ahead
    assert h.sup.code == 'stamp_gap' and h.sup.rejected == 1
    for k in range(100, len(traj.t)):
        h.send(float(traj.t[k]) + 0.01, command(traj, k))
    h.run_until(float(traj.t[-1]) + 0.2)
    assert h.sup.rejected == 1  # the stream itself goes on being accepted
    assert h.sup.governor.mode == Mode.TRACK and h.sup.code == ''


def test_the_hold_clock_stops_once_at_rest() -> None:
    """At rest the held samples' clock only creeps, so a new stream stamped a little late
    (or by a slower clock) is taken; a command older than the held motion is skipped."""
    traj = segment(np.arange(0, 3.0, 0.01), 0.2, 1.2, [0.0, 0.0, 0.15], np.eye(3),
                   [0.2, 0.0, 0.0], [0.0, 0.0, 0.0])
    h = Harness()
    _play(h, traj, skip=range(70, len(traj.t)))  # the timeout comes at 0.94 s
    h.run_until(6.0)
    assert h.sup.governor.mode == Mode.HOLD
    held = h.sup.governor.executed.t - T0_NS * 1e-9
    assert held < 2.5, held  # not 6 s: the clock stopped when the AGVs were at rest
    # a new stream, stamped from 0.3 s before the held motion on: its first 0.3 s are
    # skipped (stale, not refused), then it is blended into
    late = segment(np.arange(0, 2.0, 0.01), 0.5, 1.5, h.sup.governor.executed.q, np.eye(3),
                   [0.1, 0.0, 0.0], [0.0, 0.0, 0.0])
    codes = []
    for k in range(len(late.t)):
        h.send(6.0 + float(late.t[k]), command(late, k, t0_ns=T0_NS + int((held - 0.3) * 1e9)))
        codes.append(h.sup.code)
    assert codes[:30] == ['stale_command'] * 30 and 'blending' in codes[30:], codes[:40]
    assert h.sup.rejected == 0 and h.sup.governor.mode == Mode.TRACK


def test_a_stamp_from_the_future_is_refused_in_every_mode() -> None:
    traj = segment(np.arange(0, 3.0, 0.01), 0.2, 1.2, [0.0, 0.0, 0.15], np.eye(3),
                   [0.2, 0.0, 0.0], [0.0, 0.0, 0.0])
    sup = Supervisor(CONFIG)
    lead = CONFIG.governor.max_stamp_lead
    for k in range(len(traj.t)):
        stamp, q, quat, vectors, motion = command(traj, k)
        if k in (50, 150, 280):  # tracking, braking (after 150), holding
            future = command(traj, k, t0_ns=T0_NS + int((lead + 60.0) * 1e9))
            sup.command(*future, float(traj.t[k]), clock_ns=stamp)
            assert sup.code == 'stamp_in_future', (k, sup.code)
        if k == 150:
            sup.stop()
        sup.command(stamp, q, quat, vectors, motion, float(traj.t[k]),
                    clock_ns=stamp + int(lead * 1e9))  # within the lead: taken
        sup.tick(float(traj.t[k]))
    assert sup.rejected == 3
    sup.resume()
    later = segment(np.arange(0, 1.0, 0.01), 0.2, 0.8, sup.governor.executed.q, np.eye(3),
                    [0.05, 0.0, 0.0], [0.0, 0.0, 0.0])
    for k in range(len(later.t)):
        args = command(later, k, t0_ns=T0_NS + 4 * 10 ** 9)
        sup.command(*args, 4.0 + float(later.t[k]), clock_ns=args[0])
    assert sup.rejected == 3 and sup.governor.mode in (Mode.BLEND, Mode.TRACK)


# -- the start of a restarted controller -------------------------------------------------------

def test_measured_pose_inverts_the_inverse_kinematics() -> None:
    """FK of the AGV positions of random poses near the start pose gives the pose back
    (independent: the inverse kinematics that made the positions)."""
    rng = np.random.default_rng(11)
    mech = CONFIG.chain.mechanism
    h0 = height_for_leg_angle(mech)
    for _ in range(20):
        q = np.array([*rng.uniform(-1.0, 1.0, 2), h0 + rng.uniform(-0.01, 0.01)])
        R = rotvec_to_matrix(rng.uniform(-0.15, 0.15, 3))
        b = platform_ik(mech, q, R).b
        q_m, R_m, mismatch = measured_pose(mech, b)
        assert np.abs(q_m - q).max() < 1e-9 and np.abs(R_m - R).max() < 1e-9
        assert mismatch < 1e-9


def _stopped_at(traj, k: int, sup: Supervisor, wall: float,  # type: ignore[no-untyped-def]
                speed: float = 0.0) -> np.ndarray:
    """The AGVs stopped where sample k of ``traj`` put them, wheels at its headings: their
    odometry and joint states fed to ``sup`` at ``wall``; returns their positions (3, 3)."""
    out = _chain_outputs(traj)[k]
    b = out.b.copy()
    for i in range(3):
        sup.odometry(i, b[i], np.array([speed, 0.0, 0.0]), wall)
        sup.joint_state(i, float(out.steer_angle[i]), wall)
    return b


def _seeded_sample(t: float, b: np.ndarray, steer: np.ndarray, first: ChainOutputs
                   ) -> tuple[float, int, ChainOutputs]:
    """The measured wheel state (at rest at ``b`` with headings ``steer``) as a sample
    published at ``t``, for step_ratios."""
    zero = np.zeros(3)
    return (t, int(SetpointMode.HOLD), dataclasses.replace(
        first, b=b, b_dot=np.zeros((3, 3)), steer_angle=steer, steer_rate=zero,
        drive_rate=zero, drive_acceleration=zero))


def test_a_restart_starts_from_the_measured_pose_and_blends_within_the_limits() -> None:
    """The AGVs stopped at the pose of t = 2 s of maneuver 1 (mid-move); the commands resume
    at t = 2.3 s (0.42 m further). The first setpoint is where the AGVs are, the setpoint
    stream keeps the limits from their measured state on, and the base blends into the
    stream (the reference without odometry: the first setpoint at the command's pose)."""
    traj = paper_maneuver_1(CONFIG.chain.mechanism, rate_hz=100.0, duration=10.0)
    k_stop, k_resume = 200, 230
    # today's start, without odometry: at the first command's pose, 0.42 m away
    ref = Harness()
    b_stop = _stopped_at(traj, k_stop, Supervisor(CONFIG), 0.0)
    ref.send(float(traj.t[k_resume]), command(traj, k_resume))
    gap_ref = np.linalg.norm((ref.samples[0][2].b - b_stop)[:, :2], axis=1)
    assert gap_ref.min() > 0.3, gap_ref
    # with the odometry of the stopped AGVs
    h = Harness()
    h.run_until(float(traj.t[k_resume]) - 0.05)
    assert not h.samples  # before the first command nothing is published
    b_stop = _stopped_at(traj, k_stop, h.sup, h.wall)
    sent = 0
    for k in range(k_resume, len(traj.t)):
        wall = float(traj.t[k])
        if sent % 2 == 0:  # the drivers' odometry at 50 Hz, still at rest
            for i in range(3):
                h.sup.odometry(i, b_stop[i], np.zeros(3), wall)
                h.sup.joint_state(i, float(h.sup.heading_seed[i]), wall)
        h.send(wall, command(traj, k))
        sent += 1
        if k == k_resume:
            assert h.sup.governor.mode == Mode.BLEND and h.sup.code == 'blending'
            assert len(h.samples) == 1
            t_first, _, first = h.samples[0]
            # the seeded state: one controller tick before the first command
            seeded = _seeded_sample(t_first - 0.01, b_stop, h.sup.heading_seed, first)
    gap = np.linalg.norm((first.b - b_stop)[:, :2], axis=1)
    assert gap.max() < 1e-6, gap
    assert np.array_equal(first.steer_angle, seeded[2].steer_angle)
    worst = step_ratios([seeded, *h.samples], LIMITS)
    assert max(v for k, v in worst.items() if k != 'presteer') <= 1.0 + 1e-9, worst
    assert worst['presteer'] <= LIMITS.max_steer_rate * 0.01 + 1e-9, worst
    assert h.sup.rejected == 0
    assert h.sup.governor.mode == Mode.TRACK and h.sup.code == ''
    assert np.linalg.norm(h.sup.governor.executed.q - traj.q[-1]) < 1e-9


def test_a_restart_refuses_to_start_where_it_cannot_tell_the_pose() -> None:
    """Inconsistent positions (FK fails), AGVs still moving, one driver without odometry:
    refused with a reason, nothing published, and the base starts once the AGVs are
    measured consistently at rest."""
    traj = paper_maneuver_1(CONFIG.chain.mechanism, rate_hz=100.0, duration=4.0)
    h = Harness()
    b = _stopped_at(traj, 200, h.sup, 0.0)
    h.sup.odometry(0, b[0] + [0.6, 0.0, 0.0], np.zeros(3), 0.0)  # 0.6 m off: no mechanism
    h.send(0.01, command(traj, 210))
    assert h.sup.code == 'start_pose' and h.sup.state == State.REJECTED
    assert 'inconsistent with the fixed leg lengths' in h.sup.reason
    _stopped_at(traj, 200, h.sup, 0.02, speed=2 * CONFIG.chain.agv.hold_speed)
    h.send(0.03, command(traj, 211))
    assert h.sup.code == 'start_moving'
    _stopped_at(traj, 200, h.sup, 0.04)
    h.sup.odom_wall[2] = -10.0  # driver 3's last odometry is old
    h.send(0.05, command(traj, 212))
    assert h.sup.code == 'start_unknown' and 'AGV(s) 3 not' in h.sup.reason
    h.run_until(0.5)
    assert not h.samples and h.sup.governor.mode == Mode.IDLE and h.sup.rejected == 3
    _stopped_at(traj, 200, h.sup, 0.5)
    h.send(0.51, command(traj, 213))
    assert h.sup.rejected == 3 and len(h.samples) == 1
    assert np.linalg.norm((h.samples[0][2].b - b)[:, :2], axis=1).max() < 1e-6


def test_a_first_setpoint_far_from_the_odometry_is_refused(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The last net: a start whose first setpoint is 5 cm from an AGV's odometry (here a
    forward kinematics made to be off by 5 cm) is refused, and nothing is published."""
    import agvpm_bringup.safety as safety

    real = safety.measured_pose

    def off(mech, b):  # type: ignore[no-untyped-def]
        q, R, mismatch = real(mech, b)
        return q + np.array([0.05, 0.0, 0.0]), R, mismatch

    monkeypatch.setattr(safety, 'measured_pose', off)
    traj = paper_maneuver_1(CONFIG.chain.mechanism, rate_hz=100.0, duration=4.0)
    h = Harness()
    _stopped_at(traj, 200, h.sup, 0.0)
    h.send(0.01, command(traj, 210))
    assert h.sup.code == 'start_position' and not h.samples, h.sup.reason
    assert '0.050 m from its measured position' in h.sup.reason
    h.run_until(0.3)
    assert not h.samples and h.sup.governor.mode == Mode.IDLE


def test_without_odometry_the_base_starts_at_the_command_and_stale_headings_refuse() -> None:
    """No odometry at all (a fresh start: the drivers home at their first setpoint): the
    first setpoint is the command's own, as before. Fresh odometry with joint states of 1 s
    ago: the wheel state is not known (``start_unknown``)."""
    traj = paper_maneuver_1(CONFIG.chain.mechanism, rate_hz=100.0, duration=4.0)
    h = Harness()
    h.send(0.01, command(traj, 1))
    ik = platform_ik(CONFIG.chain.mechanism, traj.q[1], traj.R[1])
    assert h.sup.rejected == 0 and len(h.samples) == 1
    assert np.abs(h.samples[0][2].b - ik.b).max() < 1e-12
    h = Harness()
    _stopped_at(traj, 200, h.sup, 0.0)
    for i in range(3):
        h.sup.odometry(i, h.sup.odom_b[i], np.zeros(3), 1.0)
    h.send(1.01, command(traj, 210))
    assert h.sup.code == 'start_unknown' and not h.samples


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_all_finite_finds_one_bad_number_in_any_published_field(bad):
    ref = _chain_outputs(paper_maneuver_1(CONFIG.chain.mechanism, rate_hz=10.0))[20]
    assert ref.all_finite()
    names = [f.name for f in dataclasses.fields(ChainOutputs)
             if f.name not in ('flags', 'workspace_problem')]
    assert len(names) == 19
    for name in names:
        for index in (0, -1):       # the first and the last number of the field
            value = np.array(getattr(ref, name), dtype=float)
            value.reshape(-1)[index] = bad
            assert not dataclasses.replace(ref, **{name: value}).all_finite(), (name, index)


def test_a_bag_replayed_twice_is_blended_into_without_a_refusal() -> None:
    """The README's flow offline: the paper's maneuver-1 bag through the Supervisor, 2 s of
    silence (command timeout, brake, hold), then the bag again, restamped to the present as
    ``agvpm play`` does. The second replay starts 1.41 m away and 4 cm lower than where the
    first left the platform; the blend takes the height error out on its own channel and
    nothing is refused (with one clip of the whole offset the platform was carried to
    z = 0.20 m, out of reach, and refused)."""
    import struct

    from agvpm_bringup import conversions as conv
    from agvpm_bringup.tools.bagio.reader import Bag
    sup = Supervisor(CONFIG, 100.0)
    bag = Bag(str(pathlib.Path(__file__).resolve().parents[3] / 'bags' / 'paper_maneuver_1'))
    msgs = [d for _n, _log, _p, d in bag.messages(['/platform/command'])]
    assert len(msgs) == 401

    def stamp(d: bytes) -> int:
        sec, nsec = struct.unpack_from('<iI', d, 4)
        return sec * 10**9 + nsec

    first = stamp(msgs[0])
    tick = 100.0

    def replay(offset_ns: int, wall0: float) -> tuple[list[str], float]:
        nonlocal tick
        refused = []
        for d in msgs:
            s = stamp(d) + offset_ns
            wall = wall0 + (stamp(d) - first) * 1e-9
            while tick + 0.01 <= wall:
                tick += 0.01
                sup.tick(tick)
            b = bytearray(d)
            struct.pack_into('<iI', b, 4, *divmod(s, 10**9))
            arrays, has_jerk, _ = conv.command_wire(bytes(b))
            stamp_ns, q, quat, vectors = arrays
            rejected = sup.rejected
            sup.command(stamp_ns, q, quat, vectors,
                        lambda unit, a=arrays, j=has_jerk: conv.arrays_motion(a, unit, j), wall)
            if sup.rejected != rejected:
                refused.append(sup.code)
        return refused, wall

    refused, wall = replay(0, 100.0)
    assert refused == []
    for _ in range(200):  # 2 s of silence
        tick += 0.01
        sup.tick(tick)
    assert sup.code == 'command_timeout' and sup.governor.mode == Mode.HOLD
    held = sup.governor.executed.q.copy()
    start = conv.command_wire(msgs[0])[0][1]
    offset = start - held
    assert math.hypot(offset[0], offset[1]) > 1.0 and abs(offset[2]) > 0.03, offset
    refused, _ = replay(int((tick + 1.0 - 100.0) * 1e9), tick + 1.0)
    assert refused == [], refused
