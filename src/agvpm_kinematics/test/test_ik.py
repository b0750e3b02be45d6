"""Platform IK: rates against finite differences, position against independent solutions,
batch against single sample, the paper's figures, and unreachable poses."""

import math

import numpy as np
import pytest

from agvpm_kinematics import (
    Mechanism,
    height_for_leg_angle,
    paper_maneuver_1,
    paper_maneuver_2,
    platform_ik,
    rotvec_to_matrix,
    segment,
)

H = 2e-5          # FD step [s]: truncation ~ (2 pi h / T)^2 / 6 < 1e-8, rounding < 1e-10
TOL = 1e-6        # required relative agreement


def ik_at(mech, traj, level):
    """IK of a trajectory up to the given rate level (0 position ... 3 jerk)."""
    args = [traj.q, traj.R]
    rates = [(traj.q_dot, traj.omega), (traj.q_ddot, traj.omega_dot),
             (traj.q_dddot, traj.omega_ddot)]
    for k in range(level):
        args += list(rates[k])
    return platform_ik(mech, *args)


def fd_errors(mech, traj_fn, t):
    """Relative errors of the analytic rates against central differences of the level below."""
    ik = ik_at(mech, traj_fn(t), 3)
    assert np.all(ik.reachable), 'test trajectory left the workspace'
    plus, minus = ik_at(mech, traj_fn(t + H), 2), ik_at(mech, traj_fn(t - H), 2)
    errors = {}
    for low, high in [('b', 'b_dot'), ('b_dot', 'b_ddot'), ('b_ddot', 'b_dddot'),
                      ('gamma', 'gamma_dot'), ('gamma_dot', 'gamma_ddot'),
                      ('gamma_ddot', 'gamma_dddot')]:
        fd = (getattr(plus, low) - getattr(minus, low)) / (2 * H)
        errors[high] = (fd, getattr(ik, high))
    return errors


def paper_fn(mech, which):
    dq, rotvec = ((1.0, 1.0, 0.04), (0.0, 0.0, 0.0)) if which == 1 else \
        ((0.0, 0.0, 0.0), (0.0, 0.0, 0.4))
    q0 = np.array([0.0, 0.0, height_for_leg_angle(mech)])
    return lambda t: segment(t, 1.0, 3.0, q0, np.eye(3), dq, rotvec)


@pytest.mark.parametrize('which', [1, 2])
def test_rates_match_finite_differences_on_paper_maneuvers(mech, helpers, which):
    fn = paper_fn(mech, which)
    # The library maneuver is exactly this analytic trajectory.
    lib = (paper_maneuver_1 if which == 1 else paper_maneuver_2)(mech, rate_hz=50.0)
    ref = fn(lib.t)
    for name in ('q', 'q_dot', 'q_ddot', 'q_dddot', 'R', 'omega', 'omega_dot', 'omega_ddot'):
        np.testing.assert_array_equal(getattr(lib, name), getattr(ref, name))
    t = np.linspace(0.0, 4.0, 161) + 0.0037
    t = t[helpers.away_from(t, [1.0, 3.0], 5 * H)]
    for name, (fd, exact) in fd_errors(mech, fn, t).items():
        err = helpers.rel_err(fd, exact)
        assert err < TOL, f'{mech.layout} maneuver {which}: {name} rel. error {err:.2e}'


@pytest.mark.parametrize('seed', [11, 12, 13])
def test_rates_match_finite_differences_on_random_trajectories(mech, helpers, seed):
    rng = np.random.default_rng(seed)
    fn, bounds = helpers.random_trajectory(rng, mech)
    t = np.sort(rng.uniform(0.0, 4.0, 200))
    t = t[helpers.away_from(t, bounds, 5 * H)]
    worst = {}
    for name, (fd, exact) in fd_errors(mech, fn, t).items():
        assert np.max(np.abs(exact)) > 1e-3, f'{name} is trivially small'
        worst[name] = helpers.rel_err(fd, exact)
    assert max(worst.values()) < TOL, worst


def test_finite_difference_check_detects_a_wrong_rate(helpers):
    """The FD check above is sharp enough to catch a small slip in the rate terms."""
    rng = np.random.default_rng(5)
    mech = Mechanism.default('ball_bottom')
    fn, bounds = helpers.random_trajectory(rng, mech)
    t = np.sort(rng.uniform(0.0, 4.0, 100))
    t = t[helpers.away_from(t, bounds, 5 * H)]
    tr = fn(t)
    plus, minus = ik_at(mech, fn(t + H), 1), ik_at(mech, fn(t - H), 1)
    fd_acc = (plus.b_dot - minus.b_dot) / (2 * H)
    good = platform_ik(mech, tr.q, tr.R, tr.q_dot, tr.omega, tr.q_ddot, tr.omega_dot)
    assert helpers.rel_err(fd_acc, good.b_ddot) < TOL
    # Dropping the centripetal part of the platform rotation (omega x (omega x e)) must fail:
    # emulate it by feeding an angular velocity off by 0.1 % in the acceleration level only.
    bad = platform_ik(mech, tr.q, tr.R, tr.q_dot, tr.omega * 1.001, tr.q_ddot, tr.omega_dot)
    assert helpers.rel_err(fd_acc, bad.b_ddot) > 10 * TOL


def test_position_matches_paper_equations_ball_top():
    """Eqs. 3a-3c and 4 written out literally, against the library."""
    rng = np.random.default_rng(21)
    mech = Mechanism.default('ball_top')
    q = np.c_[rng.uniform(-1, 1, (50, 2)), rng.uniform(0.1, 0.18, 50)]
    R = rotvec_to_matrix(rng.uniform(-0.2, 0.2, (50, 3)))
    ik = platform_ik(mech, q, R)
    p_abs = np.einsum('nij,kj->nki', R, mech.attach_platform)
    l_i, alpha = mech.leg_length, mech.leg_plane_angle
    beta = np.arcsin((q[:, None, 2] + p_abs[..., 2]) / l_i)
    bx = q[:, None, 0] + p_abs[..., 0] - l_i * np.cos(beta) * np.sin(alpha)
    by = q[:, None, 1] + p_abs[..., 1] - l_i * np.cos(beta) * np.cos(alpha)
    np.testing.assert_allclose(ik.gamma, beta, atol=1e-14)
    np.testing.assert_allclose(ik.b[..., 0], bx, atol=1e-15)
    np.testing.assert_allclose(ik.b[..., 1], by, atol=1e-15)
    assert np.all(ik.b[..., 2] == 0.0)


def test_position_matches_numeric_root_ball_bottom():
    """zeta from a dense scan + bisection of b_z(zeta) = 0 on the outward-leaning branch."""
    rng = np.random.default_rng(22)
    mech = Mechanism.from_dict({'layout': 'ball_bottom', 'attach_height': [0.0, 0.01, -0.005],
                                'leg_plane_angle_deg': [-170.0, 65.0, -55.0]})
    n = 40
    q = np.c_[rng.uniform(-1, 1, (n, 2)), rng.uniform(0.12, 0.17, n)]
    R = rotvec_to_matrix(rng.uniform(-0.3, 0.3, (n, 3)))
    ik = platform_ik(mech, q, R)
    assert np.all(ik.reachable)
    top = q[:, None, :] + np.einsum('nij,kj->nki', R, mech.attach_platform)
    d = np.einsum('nij,kj->nki', R, mech.leg_plane_direction)
    u = R[:, None, :, 2]
    l_i = mech.leg_length

    def bz(z):
        return top[..., 2] - l_i * (np.cos(z) * d[..., 2] + np.sin(z) * u[..., 2])

    # The branch: leaning outward means r . d > 0, i.e. zeta in (-pi/2, pi/2).
    lo, hi = np.full((n, 3), -0.0), np.full((n, 3), np.pi / 2)
    assert np.all(np.sign(bz(lo)) != np.sign(bz(hi)))
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        same = np.sign(bz(mid)) == np.sign(bz(lo))
        lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
    np.testing.assert_allclose(ik.gamma, 0.5 * (lo + hi), atol=1e-12)
    # Eqs. 14-16: in the leg frame the lower end is at (0, 0, -l_i).
    frame = np.stack([ik.x_leg, ik.y_leg, ik.z_leg], axis=-2)        # rows: leg axes, world
    in_leg = np.einsum('nkij,nkj->nki', frame, ik.b - top)
    np.testing.assert_allclose(in_leg, np.broadcast_to([0.0, 0.0, -0.2], in_leg.shape),
                               atol=1e-15)


def test_leg_frames_and_invariants(mech):
    rng = np.random.default_rng(23)
    q = np.c_[rng.uniform(-1, 1, (200, 2)), rng.uniform(0.08, 0.19, 200)]
    R = rotvec_to_matrix(rng.uniform(-0.4, 0.4, (200, 3)))
    ik = platform_ik(mech, q, R)
    ok = ik.reachable
    assert ok.mean() > 0.5
    frame = np.stack([ik.x_leg, ik.y_leg, ik.z_leg], axis=-1)[ok]
    np.testing.assert_allclose(np.swapaxes(frame, -1, -2) @ frame,
                               np.broadcast_to(np.eye(3), frame.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(frame), 1.0, atol=1e-14)
    np.testing.assert_allclose(ik.r[ok], 0.2 * ik.z_leg[ok], atol=1e-16)
    np.testing.assert_allclose(ik.b[ok], (ik.top - ik.r)[ok], atol=1e-16)
    np.testing.assert_allclose(np.linalg.norm(ik.r[ok], axis=-1), 0.2, atol=1e-15)
    assert np.all(ik.b[..., 2][ok] == 0.0)
    np.testing.assert_allclose(ik.elevation[ok], np.arcsin(ik.r[..., 2][ok] / 0.2), atol=1e-14)
    # Leaning outward: the leg's horizontal part points from the AGV toward the platform.
    horizontal = ik.r[..., :2] * (ik.p_abs[..., :2])
    assert np.all(np.sum(horizontal, axis=-1)[ok] < 0.0)
    if mech.layout == 'ball_top':
        np.testing.assert_array_equal(ik.gamma, ik.elevation)
        np.testing.assert_array_equal(ik.x_leg[0], mech.joint_axis)


def test_batch_equals_single_sample(mech):
    """Bit-identical: the single-pose fast path and the chunked batch path."""
    rng = np.random.default_rng(24)
    n = 4096 + 37                    # more than one chunk
    q = np.c_[rng.uniform(-1, 1, (n, 2)), rng.uniform(0.0, 0.25, n)]
    R = rotvec_to_matrix(rng.uniform(-0.6, 0.6, (n, 3)))
    rates = list(rng.normal(size=(6, n, 3)))
    batch = platform_ik(mech, q, R, *rates)
    assert 0 < np.count_nonzero(~batch.reachable) < 3 * n   # both kinds present
    fields = ['p_abs', 'top', 'b', 'r', 'x_leg', 'y_leg', 'z_leg', 'gamma', 'elevation',
              'reachable', 'b_dot', 'gamma_dot', 'b_ddot', 'gamma_ddot', 'b_dddot',
              'gamma_dddot']
    for i in list(rng.choice(n, 60, replace=False)) + [0, 4095, 4096, n - 1]:
        single = platform_ik(mech, q[i], R[i], *(a[i] for a in rates))
        for name in fields:
            np.testing.assert_array_equal(getattr(batch, name)[i], getattr(single, name),
                                          err_msg=f'{name} at sample {i}')
    # Other batch shapes and broadcasting give the same numbers.
    shaped = platform_ik(mech, q[:60].reshape(3, 20, 3), R[:60].reshape(3, 20, 3, 3),
                         *(a[:60].reshape(3, 20, 3) for a in rates))
    assert shaped.b_dddot.shape == (3, 20, 3, 3) and shaped.gamma.shape == (3, 20, 3)
    np.testing.assert_array_equal(shaped.b_ddot.reshape(60, 3, 3), batch.b_ddot[:60])
    empty = platform_ik(mech, np.zeros((0, 3)), np.eye(3), np.zeros((0, 3)))
    assert empty.b.shape == (0, 3, 3) and empty.b_dot.shape == (0, 3, 3)
    one_R = platform_ik(mech, q[:5], R[7])
    for i in range(5):
        np.testing.assert_array_equal(one_R.b[i], platform_ik(mech, q[i], R[7]).b)


def test_missing_rate_partner_is_zero_and_levels_are_checked(mech):
    q, R = np.array([0.1, -0.2, 0.15]), rotvec_to_matrix([0.05, -0.1, 0.2])
    v = np.array([0.3, -0.1, 0.02])
    a = platform_ik(mech, q, R, q_dot=v)
    b = platform_ik(mech, q, R, q_dot=v, omega=np.zeros(3))
    np.testing.assert_array_equal(a.b_dot, b.b_dot)
    assert a.b_ddot is None and a.b_dddot is None and a.gamma_ddot is None
    assert platform_ik(mech, q, R).b_dot is None
    with pytest.raises(ValueError, match='velocity level'):
        platform_ik(mech, q, R, q_ddot=v)
    with pytest.raises(ValueError, match='acceleration level'):
        platform_ik(mech, q, R, q_dot=v, q_dddot=v)
    with pytest.raises(ValueError, match='shape'):
        platform_ik(mech, q[:2], R)
    with pytest.raises(ValueError, match='shape'):
        platform_ik(mech, q, R[:2])


def test_paper_leg_angles_maneuver_1():
    """Paper 4.1: beta goes from 48.6 deg to 71.8 deg."""
    mech = Mechanism.default('ball_top')
    traj = paper_maneuver_1(mech)
    ik = platform_ik(mech, traj.q, traj.R)
    beta = np.degrees(ik.gamma)
    np.testing.assert_allclose(beta[0], 48.6, atol=1e-12)
    np.testing.assert_allclose(beta[traj.t >= 3.0], 71.8, atol=0.05)
    assert np.all(np.diff(beta[:, 0]) >= -1e-12)          # rises monotonically


def test_paper_leg_angle_constant_in_maneuver_2():
    """Paper 4.2: the height stays constant, so beta stays at 48.6 deg (ball_top)."""
    mech = Mechanism.default('ball_top')
    traj = paper_maneuver_2(mech)
    ik = platform_ik(mech, traj.q, traj.R, traj.q_dot, traj.omega, traj.q_ddot,
                     traj.omega_dot)
    np.testing.assert_allclose(np.degrees(ik.gamma), 48.6, atol=1e-10)
    np.testing.assert_allclose(ik.gamma_dot, 0.0, atol=1e-12)


def test_pure_translation_gives_identical_agv_motion_for_both_layouts():
    """Paper 4.1: 'the two joint configurations have the same behavior for pure translation'."""
    top, bottom = Mechanism.default('ball_top'), Mechanism.default('ball_bottom')
    rng = np.random.default_rng(25)
    trajs = [paper_maneuver_1(top, rate_hz=200.0)]
    q0 = np.array([0.0, 0.0, height_for_leg_angle(top)])
    t = np.linspace(0, 4, 301)
    trajs.append(segment(t, 0.5, 3.5, q0, np.eye(3), rng.uniform(-1, 1, 3) * [1, 1, 0.03],
                         np.zeros(3)))
    for tr in trajs:
        args = (tr.q, tr.R, tr.q_dot, tr.omega, tr.q_ddot, tr.omega_dot, tr.q_dddot,
                tr.omega_ddot)
        a, b = platform_ik(top, *args), platform_ik(bottom, *args)
        for name in ('b', 'b_dot', 'b_ddot', 'b_dddot', 'gamma', 'gamma_dot', 'gamma_ddot'):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-13,
                                       err_msg=name)


def test_maneuver_2_agv_paths_ball_top_much_shorter():
    """Paper 4.2 / Fig. 10: the revolute-at-AGV layout needs far smaller AGV motion."""
    lengths = {}
    for layout in ('ball_top', 'ball_bottom'):
        mech = Mechanism.default(layout)
        traj = paper_maneuver_2(mech)
        b = platform_ik(mech, traj.q, traj.R).b
        lengths[layout] = np.sum(np.linalg.norm(np.diff(b, axis=0), axis=-1), axis=0)
    print(f"\nmaneuver 2 AGV path length per leg [m]: ball_top {lengths['ball_top']}, "
          f"ball_bottom {lengths['ball_bottom']}")
    # Independent expectations: ball_top AGVs follow the attachment points (radius 0.06 m),
    # ball_bottom AGVs turn rigidly with the platform at radius 0.06 + l cos(beta).
    beta = math.radians(48.6)
    np.testing.assert_allclose(lengths['ball_top'], 0.4 * 0.06, rtol=1e-6)
    np.testing.assert_allclose(lengths['ball_bottom'], 0.4 * (0.06 + 0.2 * math.cos(beta)),
                               rtol=1e-6)
    assert np.all(lengths['ball_top'] < 0.5 * lengths['ball_bottom'])


def test_ball_bottom_zeta_equals_beta_at_level_pose():
    rng = np.random.default_rng(26)
    q = np.c_[rng.uniform(-1, 1, (20, 2)), rng.uniform(0.05, 0.19, 20)]
    R = rotvec_to_matrix(np.c_[np.zeros((20, 2)), rng.uniform(-3, 3, 20)])   # yaw only
    a = platform_ik(Mechanism.default('ball_top'), q, np.eye(3))
    b = platform_ik(Mechanism.default('ball_bottom'), q, np.eye(3))
    np.testing.assert_allclose(b.gamma, a.gamma, atol=1e-15)
    yawed = platform_ik(Mechanism.default('ball_bottom'), q, R)
    np.testing.assert_allclose(yawed.gamma, a.gamma, atol=1e-14)


def test_unreachable_poses_are_flagged_and_nan(mech):
    level = np.eye(3)
    cases = {
        'too high': (np.array([0.0, 0.0, 0.25]), level),
        'below floor': (np.array([0.0, 0.0, -0.01]), level),
        'at floor': (np.array([0.0, 0.0, 0.0]), level),
        'legs vertical (singular)': (np.array([0.0, 0.0, 0.2]), level),
    }
    if mech.layout == 'ball_bottom':
        # Tilted 90 deg about n1: the planes of legs 1 and 2 no longer reach the floor
        # (|C| > rho), although their upper ends are below the leg length.
        cases['leg plane cannot close'] = (np.array([0.0, 0.0, 0.15]),
                                           rotvec_to_matrix([math.pi / 2, 0.0, 0.0]))
    rates = [np.ones(3)] * 6
    for name, (q, R) in cases.items():
        ik = platform_ik(mech, q, R, *rates)
        assert not np.all(ik.reachable), name
        bad = ~ik.reachable
        for field in ('b', 'r', 'y_leg', 'z_leg', 'b_dot', 'b_ddot', 'b_dddot'):
            assert np.all(np.isnan(getattr(ik, field)[bad])), (name, field)
        for field in ('gamma', 'elevation', 'gamma_dot', 'gamma_ddot', 'gamma_dddot'):
            assert np.all(np.isnan(getattr(ik, field)[bad])), (name, field)
        assert np.all(np.isfinite(ik.p_abs)) and np.all(np.isfinite(ik.top))
        # Batched path flags the same legs.
        batch = platform_ik(mech, np.stack([q, q]), np.stack([R, R]),
                            *(np.stack([a, a]) for a in rates))
        np.testing.assert_array_equal(batch.reachable[0], ik.reachable)
    # Just inside the workspace every leg is fine.
    ok = platform_ik(mech, np.array([0.0, 0.0, 0.2 * math.sin(math.radians(89.0))]), level)
    assert np.all(ok.reachable)
    # The singular band is set by singular_tol.
    near = np.array([0.0, 0.0, 0.2 * math.cos(1e-4)])          # legs 1e-4 rad off vertical
    assert np.all(platform_ik(mech, near, level).reachable)
    assert not np.any(platform_ik(mech, near, level, singular_tol=1e-3).reachable)
