"""Trajectories: analytic derivatives against finite differences, end conditions, the paper's
maneuvers, composition and holds."""

import math

import numpy as np
import pytest

from agvpm_kinematics import (
    Mechanism,
    compose,
    cycloidal_profile,
    height_for_leg_angle,
    hold,
    matrix_to_rotvec,
    paper_maneuver_1,
    paper_maneuver_2,
    rotvec_to_matrix,
    sample_times,
    segment,
)

H = 1e-5


def fd_check(fn, t, helpers, tol=1e-6):
    """Central differences of each level against the analytic next level."""
    mid, plus, minus = fn(t), fn(t + H), fn(t - H)
    for low, high in [('q', 'q_dot'), ('q_dot', 'q_ddot'), ('q_ddot', 'q_dddot'),
                      ('omega', 'omega_dot'), ('omega_dot', 'omega_ddot')]:
        fd = (getattr(plus, low) - getattr(minus, low)) / (2 * H)
        err = helpers.rel_err(fd, getattr(mid, high))
        assert err < tol, f'{high}: {err:.2e}'
    # omega from the rotation matrices: R(t+h) R(t-h)^T = exp(2 h [omega]x) + O(h^3).
    w_fd = matrix_to_rotvec(plus.R @ np.swapaxes(minus.R, -1, -2)) / (2 * H)
    err = helpers.rel_err(w_fd, mid.omega)
    assert err < tol, f'omega from R: {err:.2e}'


def test_segment_derivatives_match_finite_differences(helpers):
    rng = np.random.default_rng(41)
    q0, R0 = rng.normal(size=3), rotvec_to_matrix(rng.normal(size=3))
    dq, phi = rng.normal(size=3), rng.normal(size=3)
    t = np.linspace(-0.5, 3.5, 400) + 1e-3
    t = t[helpers.away_from(t, [0.2, 2.7], 5 * H)]
    fd_check(lambda s: segment(s, 0.2, 2.7, q0, R0, dq, phi), t, helpers)


def test_composed_trajectory_derivatives_match_finite_differences(helpers, mech):
    rng = np.random.default_rng(42)
    fn, bounds = helpers.random_trajectory(rng, mech, n_segments=4)
    t = np.sort(rng.uniform(0.0, 4.0, 300))
    t = t[helpers.away_from(t, bounds, 5 * H)]
    fd_check(fn, t, helpers)
    tr = fn(t)
    # The composed angular rates really turn (not a fixed axis): omega x omega_dot != 0.
    assert np.max(np.linalg.norm(np.cross(tr.omega, tr.omega_dot), axis=-1)) > 1e-3


def test_segment_end_conditions():
    rng = np.random.default_rng(43)
    q0, R0 = rng.normal(size=3), rotvec_to_matrix(rng.normal(size=3))
    dq, phi = rng.normal(size=3), rng.uniform(-1.0, 1.0, 3)
    t = np.array([-1.0, 0.5, 1.0, 3.0, 3.5, 10.0])
    tr = segment(t, 1.0, 3.0, q0, R0, dq, phi)
    for i in (0, 1, 2):                         # before and at the start
        np.testing.assert_allclose(tr.q[i], q0, atol=1e-15)
        np.testing.assert_allclose(tr.R[i], R0, atol=1e-15)
    for i in (3, 4, 5):                         # at and after the end
        np.testing.assert_allclose(tr.q[i], q0 + dq, atol=1e-15)
        np.testing.assert_allclose(tr.R[i], rotvec_to_matrix(phi) @ R0, atol=1e-14)
    for name in ('q_dot', 'q_ddot', 'omega', 'omega_dot'):
        np.testing.assert_allclose(getattr(tr, name)[[0, 1, 2, 3, 4, 5]], 0.0, atol=1e-15,
                                   err_msg=name)
    for name in ('q_dddot', 'omega_ddot'):
        np.testing.assert_array_equal(getattr(tr, name)[[0, 1, 4, 5]], 0.0)
    # Mid-way: half the move, peak speed 2 / T times the displacement.
    mid = segment(np.array([2.0]), 1.0, 3.0, q0, R0, dq, phi)
    np.testing.assert_allclose(mid.q[0], q0 + 0.5 * dq, atol=1e-15)
    np.testing.assert_allclose(mid.q_dot[0], dq, atol=1e-15)
    s, s1, s2, s3 = cycloidal_profile(np.array([1.5]), 1.0, 3.0)
    np.testing.assert_allclose(s2, math.pi / 2.0, rtol=1e-15)   # peak acceleration 2 pi / T^2
    with pytest.raises(ValueError, match='after its start'):
        cycloidal_profile(t, 3.0, 1.0)


def test_paper_maneuvers():
    for layout in ('ball_top', 'ball_bottom'):
        mech = Mechanism.default(layout)
        m1, m2 = paper_maneuver_1(mech), paper_maneuver_2(mech)
        for tr in (m1, m2):
            assert len(tr) == 4001 and tr.t[0] == 0.0 and tr.t[-1] == 4.0
            np.testing.assert_array_equal(tr.t[1000], 1.0)
            h0 = 0.2 * math.sin(math.radians(48.6))
            np.testing.assert_allclose(tr.q[0], [0.0, 0.0, h0], atol=1e-16)
            np.testing.assert_array_equal(tr.R[0], np.eye(3))
        np.testing.assert_allclose(m1.q[-1] - m1.q[0], [1.0, 1.0, 0.04], atol=1e-15)
        np.testing.assert_allclose(m1.R, np.broadcast_to(np.eye(3), m1.R.shape), atol=0)
        np.testing.assert_allclose(matrix_to_rotvec(m2.R[-1]), [0.0, 0.0, 0.4], atol=1e-15)
        np.testing.assert_allclose(m2.q, np.broadcast_to(m2.q[0], m2.q.shape), atol=0)
        moving = (m1.t > 1.0) & (m1.t < 3.0)
        assert np.all(np.linalg.norm(m1.q_dot[moving], axis=-1) > 0)
        assert np.all(m1.q_dot[~moving] == 0.0) and np.all(m2.omega[~moving] == 0.0)
    # Any sample rate.
    tr = paper_maneuver_2(mech, rate_hz=333.0, duration=3.5)
    np.testing.assert_allclose(np.diff(tr.t), 1 / 333.0, rtol=1e-12)
    assert tr.t[-1] <= 3.5 and tr.t[-1] > 3.5 - 1 / 333.0
    assert height_for_leg_angle(mech, math.pi / 2) == pytest.approx(0.2)


def test_sample_times_and_hold():
    t = sample_times(1000.0, 4.0)
    assert t.shape == (4001,) and t[3000] == 3.0
    assert sample_times(10.0, 0.0).shape == (1,)
    with pytest.raises(ValueError):
        sample_times(0.0, 1.0)
    R = rotvec_to_matrix([0.1, 0.2, 0.3])
    tr = hold(t[:5], [1.0, 2.0, 0.15], R)
    np.testing.assert_array_equal(tr.R, np.broadcast_to(R, (5, 3, 3)))
    for name in ('q_dot', 'q_ddot', 'q_dddot', 'omega', 'omega_dot', 'omega_ddot'):
        np.testing.assert_array_equal(getattr(tr, name), 0.0)
    # Composing with a hold at the identity changes nothing.
    seg = segment(t[:50] * 100, 0.5, 3.0, np.zeros(3), R, [0.1, 0, 0], [0, 0, 0.2])
    same = compose(seg, hold(seg.t, np.zeros(3), np.eye(3)))
    for name in ('q', 'q_dot', 'R', 'omega', 'omega_dot', 'omega_ddot'):
        np.testing.assert_allclose(getattr(same, name), getattr(seg, name), atol=1e-15)
    with pytest.raises(ValueError, match='same sample times'):
        compose(seg, hold(seg.t[:3], np.zeros(3), np.eye(3)))
