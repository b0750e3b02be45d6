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


@pytest.mark.parametrize('use_jerk', [True, False])
def test_tracker_state_and_restore(planar, reversing, use_jerk):
    """A restored snapshot continues exactly where it was taken, whatever came after it."""
    params = AgvParams()
    dt = 1e-3
    t = np.arange(0.0, 2.0, dt)
    smooth = planar(np.random.default_rng(6), t, turns=1.0)
    stop = reversing(t, 2.5)
    traj = type(smooth)(*(np.concatenate([s[:, :2], p], axis=1)
                          for s, p in zip(smooth, stop, strict=True)))
    jerk = traj.b_dddot if use_jerk else [None] * len(t)
    expected, _ = _stream(params, traj, use_jerk, dt, np.array([0.1, -3.0, 7.0]))
    seed = np.array([0.1, -3.0, 7.0])
    tracker = SteerTracker(params, initial_heading=seed)
    before = tracker.state()
    seed[:] = 5.0  # the tracker keeps its own copy of the initial heading
    k0 = 1200      # the third AGV has stopped and reversed by then
    for k in range(k0):
        tracker.update(traj.b_dot[k], traj.b_ddot[k], jerk[k], dt)
    saved = tracker.state()
    heading = tracker.heading
    for k in range(300, 400):  # trial updates from elsewhere on the trajectory
        tracker.update(-traj.b_dot[k], traj.b_ddot[k], jerk[k], dt)
    assert not np.allclose(tracker.heading, heading)
    tracker.restore(saved)
    np.testing.assert_array_equal(tracker.heading, heading)
    for k in range(k0, k0 + 50):
        m = tracker.update(traj.b_dot[k], traj.b_ddot[k], jerk[k], dt)
        _assert_motion_equal(m, _Fields({name: v[k] for name, v in expected.items()}))
    tracker.restore(before)
    m = tracker.update(traj.b_dot[0], traj.b_ddot[0], jerk[0], dt)
    _assert_motion_equal(m, _Fields({name: v[0] for name, v in expected.items()}))
    with pytest.raises(TypeError):
        tracker.restore(None)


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


def _stop_and_go(rng, n, n_agv=3):
    """Random walk of headings with stops (exactly 0, below and at hold_speed) and reversals
    in stretches of random length, shape (n, n_agv, 3) each for b_dot, b_ddot, b_dddot."""
    heading = np.cumsum(rng.normal(0.0, 0.05, (n, n_agv)), axis=0)
    speed = 0.3 + 0.1 * np.sin(np.cumsum(rng.normal(0.0, 0.1, (n, n_agv)), axis=0))
    edges = np.sort(rng.integers(0, n, (12, n_agv)), axis=0)
    for k in range(0, 12, 2):  # rests, some spanning whole chunks
        for i in range(n_agv):
            speed[edges[k, i]:edges[k + 1, i], i] = rng.choice([0.0, 1e-4, 1e-3 * (1 - 1e-16)])
    flips = rng.random((n, n_agv)) < 0.002
    speed *= np.where(np.cumsum(flips, axis=0) % 2, -1.0, 1.0)  # drive direction reversals
    b_dot = np.stack([speed * np.cos(heading), speed * np.sin(heading), 0 * speed], -1)
    b_ddot = rng.normal(0.0, 1.0, b_dot.shape)
    b_dddot = rng.normal(0.0, 10.0, b_dot.shape)
    return b_dot, b_ddot, b_dddot


@pytest.mark.parametrize('use_jerk', [True, False])
@pytest.mark.parametrize('reverse', [True, False])
def test_long_trajectory_equals_streaming(use_jerk, reverse):
    """Across the evaluation chunks of a long trajectory: stops, restarts and reversals."""
    rng = np.random.default_rng(31)
    params = AgvParams(reverse_drive=reverse)
    n = 3 * 4096 + 17
    b_dot, b_ddot, b_dddot = _stop_and_go(rng, n)
    b_dot[100:103] = [[1e-3, 0.0, 0.0], [6e-4, 8e-4, 0.0], [0.0, -1e-3, 0.0]]  # at hold_speed
    b_dot[4000:12300] *= 1e-4  # all AGVs at rest for whole chunks, after turns and reversals
    jerk = b_dddot if use_jerk else None
    dt = 1e-3
    traj = type('T', (), {'b_dot': b_dot, 'b_ddot': b_ddot, 'b_dddot': b_dddot})
    for heading in (np.array([0.4, 2.0, -7.0]), None):
        batch = agv_ik(params, b_dot, b_ddot, jerk, dt=dt, initial_heading=heading)
        seed = heading if heading is not None else first_motion_heading(params, b_dot)
        streamed, tracker = _stream(params, traj, use_jerk, dt, seed)
        _assert_motion_equal(batch, _Fields(streamed))
        np.testing.assert_array_equal(tracker.heading, batch.steer_angle[-1])
        assert batch.held.any() and (~batch.held).any()
        if reverse:
            assert batch.reversed.any() and (~batch.reversed).any()
        rest = batch[9000]
        assert rest.held.all() and (rest.reversed.any() or (abs(rest.steer_angle) > np.pi).any())


def _reference_ik(params, b_dot, b_ddot, b_dddot, dt, heading):
    """The rules of the module docstring for one AGV, one sample after the other, (N, 3)."""
    period = np.pi if params.reverse_drive else 2.0 * np.pi
    r = params.wheel_radius
    out = {name: [] for name in ('steer_angle', 'steer_rate', 'steer_acceleration',
                                 'drive_rate', 'drive_acceleration', 'held', 'reversed')}
    ref, branch, prev_rate = heading, 0.0, np.nan
    for k in range(len(b_dot)):
        (vx, vy), (ax, ay) = b_dot[k, :2], b_ddot[k, :2]
        moving = np.hypot(vx, vy) >= params.hold_speed
        if moving:
            raw = np.arctan2(vy, vx)  # eq 20
            if np.isnan(ref):
                ref = raw
            jump = (ref - raw) / period  # nearest branch to the previous heading
            branch += np.round(jump) if np.isfinite(jump) else 0.0
            ref = raw
            speed2 = vx * vx + vy * vy
            cross = vx * ay - vy * ax
            rate = cross / speed2  # eq 22
            if b_dddot is not None:
                jx, jy = b_dddot[k, :2]
                acc = (vx * jy - vy * jx) / speed2 - cross * (2.0 * (vx * ax + vy * ay)) / (
                    speed2 * speed2)
            else:
                acc = (rate - prev_rate) / dt if np.isfinite(prev_rate) else 0.0  # eq 24
        else:
            rate = acc = 0.0
        angle = ref + branch * period
        known = np.isfinite(angle)
        ux, uy = np.cos(angle), np.sin(angle)
        out['steer_angle'].append(angle)
        out['steer_rate'].append(rate)
        out['steer_acceleration'].append(acc)
        out['drive_rate'].append((ux * vx + uy * vy) / r if known else 0.0)
        out['drive_acceleration'].append((ux * ax + uy * ay) / r if known else 0.0)
        out['held'].append(not moving)
        out['reversed'].append(bool(params.reverse_drive and known and branch % 2 == 1))
        prev_rate = rate
    return {name: np.array(v) for name, v in out.items()}


@pytest.mark.parametrize('reverse', [True, False])
def test_equals_sample_by_sample_reference(reverse):
    rng = np.random.default_rng(41)
    params = AgvParams(reverse_drive=reverse)
    b_dot, b_ddot, b_dddot = _stop_and_go(rng, 5000, n_agv=2)
    for jerk, dt in ((b_dddot, None), (None, 1e-3)):
        batch = agv_ik(params, b_dot, b_ddot, jerk, dt=dt, initial_heading=[np.nan, 0.3])
        for i, heading in enumerate((first_motion_heading(params, b_dot[:, 0], time_axis=True),
                                     0.3)):
            ref = _reference_ik(params, b_dot[:, i], b_ddot[:, i],
                                None if jerk is None else jerk[:, i], dt, heading)
            _assert_motion_equal(batch[:, i], _Fields(ref))


def test_hold_threshold_is_hypot():
    """Held exactly where np.hypot(b_dot_x, b_dot_y) < hold_speed, at the threshold too."""
    params = AgvParams(hold_speed=1e-3)
    h = params.hold_speed
    speeds = np.array([np.nextafter(h, 0), h, np.nextafter(h, 1), h * (1 - 1e-13),
                       h * (1 + 1e-13), 0.5 * h, 2 * h, 0.0, 1.0, 1.0])
    angle = np.linspace(0.1, 6.0, speeds.size)
    b_dot = np.stack([speeds * np.cos(angle), speeds * np.sin(angle), 0 * speeds], -1)
    b_dot[-2] = [np.inf, np.nan, 0.0]  # hypot(inf, nan) = inf: moving
    b_dot[-1] = [np.nan, 1.0, 0.0]
    expect_held = ~(np.hypot(b_dot[:, 0], b_dot[:, 1]) >= h)
    zeros = np.zeros_like(b_dot)
    with np.errstate(invalid='ignore'):
        batch = agv_ik(params, b_dot, zeros, zeros, initial_heading=0.0, time_axis=True)
        np.testing.assert_array_equal(batch.held, expect_held)
        tracker = SteerTracker(params, initial_heading=np.zeros(1))
        for k in range(len(b_dot)):
            m = tracker.update(b_dot[k:k + 1], zeros[k:k + 1], zeros[k:k + 1])
            assert m.held[0] == expect_held[k]
            _assert_motion_equal(m, batch[k:k + 1])
    # a hold speed whose square is not a normal number: np.hypot decides everywhere
    tiny = AgvParams(hold_speed=1e-170)
    v = np.array([[2e-170, 0.0, 0.0], [1e-171, 0.0, 0.0], [1e-169, 1e-169, 0.0]])
    m = agv_ik(tiny, v, np.zeros_like(v), np.zeros_like(v))
    np.testing.assert_array_equal(m.held, [False, True, False])


@pytest.mark.parametrize('shape', [(), (1,), (20,), (4, 5)])
def test_batch_shapes_stream_and_single(shape):
    """Any batch shape S; more AGVs than the float path takes go through arrays."""
    rng = np.random.default_rng(51)
    n = 300
    m = int(np.prod(shape))
    b_dot, b_ddot, _ = _stop_and_go(rng, n, n_agv=m)
    b_dot, b_ddot = (x.reshape((n,) + shape + (3,)) for x in (b_dot, b_ddot))
    params = AgvParams()
    heading = rng.uniform(-4.0, 4.0, shape)
    batch = agv_ik(params, b_dot, b_ddot, dt=1e-3, initial_heading=heading, time_axis=True)
    assert batch.steer_angle.shape == (n,) + shape
    tracker = SteerTracker(params, initial_heading=heading)
    for k in range(n):
        _assert_motion_equal(tracker.update(b_dot[k], b_ddot[k], dt=1e-3), batch[k])
    for k in (1, 150, n - 1):
        single = agv_ik(params, b_dot[k], b_ddot[k], dt=1e-3,
                        initial_heading=batch.steer_angle[k - 1], time_axis=False)
        np.testing.assert_array_equal(single.steer_angle, batch.steer_angle[k])
        np.testing.assert_array_equal(single.held, batch.held[k])


def test_non_finite_and_degenerate_inputs_stream_like_the_batch():
    """NaN and inf rates, a zero dt and speeds whose square underflows: the one-sample
    evaluation (Python floats, numpy where a float would raise) equals the batch."""
    rng = np.random.default_rng(61)
    b_dot, b_ddot, b_dddot = _stop_and_go(rng, 400)
    b_dot[rng.random(b_dot.shape) < 0.01] = np.nan
    b_ddot[rng.random(b_ddot.shape) < 0.01] = np.inf
    with np.errstate(invalid='ignore', divide='ignore', over='ignore'):
        for params in (AgvParams(), AgvParams(hold_speed=1e-170)):
            if params.hold_speed < 1e-100:
                b_dot[::7, 1, :2] = 1e-165  # moving, but |b_dot|^2 underflows to 0
            batch = agv_ik(params, b_dot, b_ddot, b_dddot, initial_heading=0.2)
            tracker = SteerTracker(params, initial_heading=0.2)
            for k in range(len(b_dot)):
                _assert_motion_equal(tracker.update(b_dot[k], b_ddot[k], b_dddot[k]), batch[k])
        params = AgvParams()
        tracker = SteerTracker(params, initial_heading=0.2)
        tracker.update(b_dot[0], b_ddot[0], dt=1e-3)
        m = tracker.update(b_dot[1], b_ddot[1], dt=0.0)  # numpy's inf/NaN, no exception
        assert not np.isfinite(m.steer_acceleration[~m.held]).any()
