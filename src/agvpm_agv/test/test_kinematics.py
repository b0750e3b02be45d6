"""AGV inverse kinematics (paper eqs 20-24): derivatives, hold, reversal, streaming."""

import numpy as np
import pytest

from agvpm_agv import AgvParams, SteerTracker, agv_ik, first_motion_heading

H = 1e-5  # central-difference step [s]


def wrap(angle, period=2 * np.pi):
    return np.mod(angle + period / 2, period) - period / 2


def rel_err(value, reference):
    return np.max(np.abs(value - reference)) / np.max(np.abs(reference))


def ik_at(params, planar, rng_seed, t, **kw):
    traj = planar(np.random.default_rng(rng_seed), t, **kw)
    return traj, agv_ik(params, traj.b_dot, traj.b_ddot, traj.b_dddot)


@pytest.mark.parametrize('seed', [0, 1, 2])
@pytest.mark.parametrize('reverse', [True, False])
@pytest.mark.parametrize('turns', [0.0, 1.5])
def test_rates_equal_central_differences(planar, seed, reverse, turns):
    params = AgvParams(reverse_drive=reverse)
    t = np.linspace(0.0, 3.0, 301)
    traj, m = ik_at(params, planar, seed, t, turns=turns)
    _, mp = ik_at(params, planar, seed, t + H, turns=turns)
    _, mm = ik_at(params, planar, seed, t - H, turns=turns)
    assert not m.held.any()
    # the shifted grids may sit on another branch (modulo pi): compare modulo pi
    fd_angle = wrap(mp.steer_angle - mm.steer_angle, np.pi) / (2 * H)
    assert rel_err(m.steer_rate, fd_angle) < 1e-6
    fd_rate = (mp.steer_rate - mm.steer_rate) / (2 * H)
    assert rel_err(m.steer_acceleration, fd_rate) < 1e-6
    fd_drive = (mp.drive_rate - mm.drive_rate) / (2 * H)
    assert rel_err(m.drive_acceleration, fd_drive) < 1e-6
    # forward kinematics: rolling reconstructs b_dot
    r = params.wheel_radius
    rebuilt = r * m.drive_rate[..., None] * m.rolling_direction
    assert rel_err(rebuilt, traj.b_dot) < 1e-12
    # speed (eq 21) and sign
    speed = np.linalg.norm(traj.b_dot, axis=-1)
    np.testing.assert_allclose(np.abs(m.drive_rate), speed / r, rtol=1e-12)
    if not reverse:
        assert (m.drive_rate > 0).all()


def test_paper_eq22_sign_is_flipped_relative_to_eq20(planar):
    """Eq 22 as printed is -d(psi)/dt of eq 20's psi = atan(b_dot_x / b_dot_y)."""
    params = AgvParams()
    t = np.linspace(0.0, 1.0, 101)
    traj, m = ik_at(params, planar, 7, t)
    tp, _ = ik_at(params, planar, 7, t + H)
    tm, _ = ik_at(params, planar, 7, t - H)

    def psi_eq20(v):  # the paper's formula, evaluated independently of the library
        return np.arctan(v[..., 0] / v[..., 1])

    dpsi_dt = wrap(psi_eq20(tp.b_dot) - psi_eq20(tm.b_dot), np.pi) / (2 * H)
    v, a = traj.b_dot, traj.b_ddot
    eq22 = (a[..., 1] * v[..., 0] - v[..., 1] * a[..., 0]) / (v[..., 0] ** 2 + v[..., 1] ** 2)
    assert rel_err(-eq22, dpsi_dt) < 1e-6  # the slip
    assert rel_err(m.psi_dot, dpsi_dt) < 1e-6  # the library's psi_dot is right
    np.testing.assert_allclose(m.steer_rate, eq22, rtol=1e-12)
    # psi = pi/2 - steer_angle agrees with eq 20 modulo pi (atan has range (-pi/2, pi/2))
    assert np.max(np.abs(wrap(m.psi - psi_eq20(v), np.pi))) < 1e-12


def test_eq24_backward_difference(planar):
    params = AgvParams()
    dt = 1e-3
    t = np.arange(0.0, 2.0, dt)
    traj = planar(np.random.default_rng(3), t)
    exact = agv_ik(params, traj.b_dot, traj.b_ddot, traj.b_dddot)
    m = agv_ik(params, traj.b_dot, traj.b_ddot, dt=dt)
    np.testing.assert_array_equal(m.steer_rate, exact.steer_rate)
    np.testing.assert_array_equal(m.steer_acceleration[0], 0.0)
    np.testing.assert_allclose(m.steer_acceleration[1:],
                               np.diff(m.steer_rate, axis=0) / dt, rtol=1e-12, atol=1e-12)
    # first-order accurate approximation of the analytic value
    assert rel_err(m.steer_acceleration[1:], exact.steer_acceleration[1:]) < 5e-3
    with pytest.raises(ValueError, match='dt is required'):
        agv_ik(params, traj.b_dot, traj.b_ddot)


@pytest.mark.parametrize('use_jerk', [True, False])
def test_stop_and_reverse_with_drive_reversal(reversing, use_jerk):
    params = AgvParams(reverse_drive=True)
    angle = 0.6
    dt = 1e-3
    t = np.arange(0.0, 2.0, dt)
    traj = reversing(t, angle)
    m = agv_ik(params, traj.b_dot, traj.b_ddot, traj.b_dddot if use_jerk else None, dt=dt)
    speed = np.linalg.norm(traj.b_dot, axis=-1)
    moving = speed >= params.hold_speed
    np.testing.assert_array_equal(m.held, ~moving)
    # heading never changes: held at rest (first motion taken before it), reversed drive
    np.testing.assert_allclose(m.steer_angle, angle, atol=1e-12)
    assert m.held[0].all() and m.held[-1].all()
    np.testing.assert_array_equal(m.steer_rate[m.held], 0.0)
    np.testing.assert_array_equal(m.steer_acceleration[m.held], 0.0)
    tau = t - 0.5
    forward = moving[:, 0] & (tau < 0.5)
    backward = moving[:, 0] & (tau > 0.5)
    assert (m.drive_rate[forward] > 0).all() and (m.drive_rate[backward] < 0).all()
    assert not m.reversed[forward].any() and m.reversed[backward].all()
    assert m.reversed[-1].all()  # stays reversed while held after the motion


def test_stop_and_reverse_without_drive_reversal(reversing):
    params = AgvParams(reverse_drive=False)
    angle = 0.6
    t = np.arange(0.0, 2.0, 1e-3)
    traj = reversing(t, angle)
    m = agv_ik(params, traj.b_dot, traj.b_ddot, traj.b_dddot)
    tau = t - 0.5
    moving = ~m.held[:, 0]
    np.testing.assert_allclose(m.steer_angle[:, 0][tau < 0.5], angle, atol=1e-12)
    after = m.steer_angle[:, 0][tau > 0.5]
    np.testing.assert_allclose(np.abs(after - angle), np.pi, atol=1e-12)
    np.testing.assert_allclose(after, after[0])
    assert (m.drive_rate[moving] > 0).all()
    assert not m.reversed.any()


@pytest.mark.parametrize('reverse, new_dir_deg, expect_deg, sign', [
    (True, 100.0, -80.0, -1.0),
    (True, 80.0, 80.0, 1.0),
    (True, -170.0, 10.0, -1.0),
    (False, 100.0, 100.0, 1.0),
    (False, -170.0, -170.0, 1.0),
])
def test_restart_after_stop(reverse, new_dir_deg, expect_deg, sign):
    """Move along 0 deg, stop, then move along new_dir: steer <= 90 deg with reversal."""
    params = AgvParams(reverse_drive=reverse)
    n = 30
    b_dot = np.zeros((n, 1, 3))
    b_dot[5:10, 0, 0] = 0.2
    new = np.deg2rad(new_dir_deg)
    b_dot[20:, 0, :2] = 0.2 * np.array([np.cos(new), np.sin(new)])
    m = agv_ik(params, b_dot, np.zeros_like(b_dot), np.zeros_like(b_dot))
    np.testing.assert_allclose(m.steer_angle[:20, 0], 0.0, atol=1e-15)
    np.testing.assert_allclose(m.steer_angle[20:, 0], np.deg2rad(expect_deg), atol=1e-12)
    np.testing.assert_allclose(m.drive_rate[20:, 0], sign * 0.2 / params.wheel_radius)
    np.testing.assert_array_equal(m.held[:, 0], np.r_[[True] * 5, [False] * 5,
                                                     [True] * 10, [False] * 10])
    np.testing.assert_array_equal(m.reversed[20:, 0], sign < 0)


def test_heading_is_continuous_over_several_turns(planar):
    for reverse in (True, False):
        params = AgvParams(reverse_drive=reverse)
        t = np.linspace(0.0, 3.0, 3001)
        traj, m = ik_at(params, planar, 11, t, turns=3.0)
        step = np.abs(np.diff(m.steer_angle, axis=0))
        assert step.max() < 0.05  # no 2 pi (or pi) jumps
        total = m.steer_angle[-1] - m.steer_angle[0]
        assert np.all(np.abs(total) > 5 * np.pi)  # about 3 turns, not wrapped
        np.testing.assert_array_equal(m.drive_rate > 0, True)


def test_initial_heading_branch_and_reversal():
    params = AgvParams()
    b_dot = np.zeros((10, 3))
    b_dot[4:, :2] = 0.1 * np.array([np.cos(0.3), np.sin(0.3)])
    zeros = np.zeros_like(b_dot)
    m = agv_ik(params, b_dot, zeros, zeros, initial_heading=0.3 + 4 * np.pi, time_axis=True)
    np.testing.assert_allclose(m.steer_angle, 0.3 + 4 * np.pi, rtol=0, atol=1e-12)
    m = agv_ik(params, b_dot, zeros, zeros, initial_heading=0.3 + np.pi, time_axis=True)
    np.testing.assert_allclose(m.steer_angle, 0.3 + np.pi, atol=1e-12)
    assert (m.drive_rate[4:] < 0).all() and m.reversed[4:].all()
    # no initial heading, never moving: heading unknown (NaN), no drive
    m = agv_ik(params, zeros, zeros, zeros, time_axis=True)
    assert np.isnan(m.steer_angle).all() and (m.drive_rate == 0).all()


def _assert_motion_equal(a, b, rows=...):
    for name in ('steer_angle', 'steer_rate', 'steer_acceleration', 'drive_rate',
                 'drive_acceleration', 'held', 'reversed'):
        np.testing.assert_array_equal(np.asarray(getattr(a, name))[rows],
                                      np.asarray(getattr(b, name))[rows], err_msg=name)


def _stream(params, traj, use_jerk, dt, initial_heading):
    tracker = SteerTracker(params, initial_heading=initial_heading)
    out = [tracker.update(traj.b_dot[k], traj.b_ddot[k],
                          traj.b_dddot[k] if use_jerk else None, dt)
           for k in range(len(traj.b_dot))]
    return {name: np.stack([getattr(o, name) for o in out])
            for name in ('steer_angle', 'steer_rate', 'steer_acceleration', 'drive_rate',
                         'drive_acceleration', 'held', 'reversed')}, tracker


class _Fields:
    def __init__(self, d):
        self.__dict__.update(d)


@pytest.mark.parametrize('use_jerk', [True, False])
@pytest.mark.parametrize('reverse', [True, False])
def test_trajectory_equals_streaming(planar, reversing, use_jerk, reverse):
    params = AgvParams(reverse_drive=reverse)
    dt = 1e-3
    t = np.arange(0.0, 2.0, dt)
    rng = np.random.default_rng(5)
    smooth = planar(rng, t, turns=1.0)
    stop = reversing(t, 2.5)
    # three AGVs: two smooth, one stopping and reversing (starts at rest)
    traj = type(smooth)(*(np.concatenate([s[:, :2], p], axis=1)
                          for s, p in zip(smooth, stop, strict=True)))
    jerk = traj.b_dddot if use_jerk else None
    for heading in (np.array([0.1, -3.0, 7.0]), None):
        batch = agv_ik(params, traj.b_dot, traj.b_ddot, jerk, dt=dt, initial_heading=heading)
        seed = heading if heading is not None else first_motion_heading(params, traj.b_dot)
        streamed, tracker = _stream(params, traj, use_jerk, dt, seed)
        _assert_motion_equal(batch, _Fields(streamed))
        np.testing.assert_array_equal(tracker.heading, batch.steer_angle[-1])
    # an unseeded tracker cannot look ahead: NaN until the first motion, then identical
    batch = agv_ik(params, traj.b_dot, traj.b_ddot, jerk, dt=dt)
    streamed, _ = _stream(params, traj, use_jerk, dt, None)
    first = np.argmax(~batch.held[:, 2])
    assert np.isnan(streamed['steer_angle'][:first, 2]).all()
    _assert_motion_equal(batch, _Fields(streamed), rows=slice(first, None))
    tracker.reset()
    assert tracker.heading is None


def test_batch_equals_single(planar):
    params = AgvParams()
    t = np.linspace(0.0, 2.0, 201)
    traj = planar(np.random.default_rng(9), t)
    batch = agv_ik(params, traj.b_dot, traj.b_ddot, traj.b_dddot)
    assert batch.steer_angle.shape == (201, 3)
    for leg in range(3):
        one = agv_ik(params, traj.b_dot[:, leg], traj.b_ddot[:, leg], traj.b_dddot[:, leg],
                     time_axis=True)
        assert one.steer_angle.shape == (201,)
        _assert_motion_equal(batch[:, leg], one)
    for k in (1, 50, 200):
        single = agv_ik(params, traj.b_dot[k], traj.b_ddot[k], traj.b_dddot[k],
                        initial_heading=batch.steer_angle[k - 1])
        assert single.steer_angle.shape == (3,)
        _assert_motion_equal(batch[k], single)
        scalar = agv_ik(params, traj.b_dot[k, 1], traj.b_ddot[k, 1], traj.b_dddot[k, 1],
                        initial_heading=batch.steer_angle[k - 1, 1])
        assert scalar.steer_angle.shape == ()
        _assert_motion_equal(batch[k, 1], scalar)


def test_input_validation():
    params = AgvParams()
    with pytest.raises(ValueError, match='last axis'):
        agv_ik(params, np.zeros((4, 3, 5)), np.zeros((4, 3, 5)))
    with pytest.raises(ValueError, match='b_ddot'):
        agv_ik(params, np.zeros((4, 3, 3)), np.zeros((4, 2, 3)), dt=0.1)
    with pytest.raises(ValueError, match='initial_heading'):
        agv_ik(params, np.zeros((4, 3, 3)), np.zeros((4, 3, 3)), dt=0.1,
               initial_heading=np.zeros(2))
    tracker = SteerTracker(params)
    tracker.update(np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match='reset'):
        tracker.update(np.zeros((2, 3)), np.zeros((2, 3)), dt=0.1)
    with pytest.raises(ValueError, match='dt is required'):
        tracker.update(np.zeros((3, 3)), np.zeros((3, 3)))
