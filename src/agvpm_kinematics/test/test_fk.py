"""Forward kinematics: FK(IK(pose)) recovers the pose; failures are reported."""

import numpy as np
import pytest

from agvpm_kinematics import (
    Mechanism,
    forward_kinematics,
    matrix_to_rotvec,
    platform_ik,
    rotvec_to_matrix,
)


def random_poses(rng, n):
    q = np.c_[rng.uniform(-2.0, 2.0, (n, 2)), rng.uniform(0.09, 0.17, n)]
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    R = rotvec_to_matrix(axis * rng.uniform(0.0, 0.35, (n, 1)))
    return q, R


def test_fk_of_ik_recovers_the_pose(mech):
    rng = np.random.default_rng(31)
    q, R = random_poses(rng, 3000)
    ik = platform_ik(mech, q, R)
    keep = np.all(ik.reachable, axis=-1) & np.all(ik.elevation > np.radians(25.0), axis=-1)
    assert keep.mean() > 0.9
    q, R, b = q[keep], R[keep], ik.b[keep]
    # Guesses off by up to ~2 cm and ~0.06 rad (e.g. a previous sample).
    q_guess = q + rng.uniform(-0.02, 0.02, q.shape)
    R_guess = rotvec_to_matrix(rng.uniform(-0.035, 0.035, q.shape)) @ R
    fk = forward_kinematics(mech, b, q_guess, R_guess)
    assert np.all(fk.converged), np.count_nonzero(~fk.converged)
    assert np.max(fk.residual) <= 1e-12
    assert np.max(np.abs(fk.q - q)) < 1e-9
    dR = matrix_to_rotvec(fk.R @ np.swapaxes(R, -1, -2))
    assert np.max(np.linalg.norm(dR, axis=-1)) < 1e-9
    np.testing.assert_allclose(np.swapaxes(fk.R, -1, -2) @ fk.R,
                               np.broadcast_to(np.eye(3), fk.R.shape), atol=1e-14)
    assert fk.iterations.max() <= 10
    # The recovered pose reproduces the AGV points through the IK.
    np.testing.assert_allclose(platform_ik(mech, fk.q, fk.R).b, b, atol=1e-9)


def test_fk_batch_equals_single_and_shapes():
    rng = np.random.default_rng(32)
    mech = Mechanism.default('ball_bottom')
    q, R = random_poses(rng, 6)
    b = platform_ik(mech, q, R).b
    guess_q, guess_R = q + 0.01, R
    fk = forward_kinematics(mech, b.reshape(2, 3, 3, 3), guess_q.reshape(2, 3, 3),
                            guess_R.reshape(2, 3, 3, 3))
    assert fk.q.shape == (2, 3, 3) and fk.R.shape == (2, 3, 3, 3)
    assert fk.converged.shape == fk.iterations.shape == fk.residual.shape == (2, 3)
    for i in range(6):
        one = forward_kinematics(mech, b[i], guess_q[i], guess_R[i])
        assert one.q.shape == (3,) and one.converged.shape == ()
        np.testing.assert_allclose(one.q, fk.q.reshape(6, 3)[i], atol=1e-15)


def test_fk_reports_non_convergence():
    mech = Mechanism.default('ball_top')
    q, R = np.array([0.0, 0.0, 0.15]), np.eye(3)
    b = platform_ik(mech, q, R).b
    # AGVs pulled apart beyond what the legs can span: no pose satisfies the constraints.
    far = b * np.array([3.0, 3.0, 1.0])
    fk = forward_kinematics(mech, far, q, R)
    assert not fk.converged
    assert fk.residual > 1e-3 or np.isnan(fk.residual)
    # Too few iterations from a poor guess: not converged, and it says so.
    fk = forward_kinematics(mech, b, q + [0.03, -0.02, 0.01], R, max_iter=1)
    assert not fk.converged and fk.iterations == 1 and fk.residual > 1e-12
    # Already at the solution: zero iterations.
    fk = forward_kinematics(mech, b, q, R)
    assert fk.converged and fk.iterations == 0
    with pytest.raises(ValueError, match='shape'):
        forward_kinematics(mech, b[:2], q, R)


def _batch(mech, b, q, R, **kw):
    """The batch path for one pose (a batch of one)."""
    fk = forward_kinematics(mech, b[None], q[None], R[None], **kw)
    return fk.q[0], fk.R[0], bool(fk.converged[0]), int(fk.iterations[0]), float(fk.residual[0])


def test_one_pose_on_floats_agrees_with_the_batch(mech):
    """One pose takes the float path (its own linear solve); the batch path is the
    reference: the same verdict and number of steps, the pose to rounding."""
    rng = np.random.default_rng(33)
    q, R = random_poses(rng, 400)
    b = platform_ik(mech, q, R).b
    ok = np.all(np.isfinite(b), axis=(-1, -2))
    q, R, b = q[ok], R[ok], b[ok]
    cases = []
    for k in range(len(q)):
        # near guesses (a previous sample), poor ones, the solution itself, few iterations
        dq = rng.uniform(-0.05, 0.05, 3) * (k % 4 != 0)
        dR = rotvec_to_matrix(rng.uniform(-0.1, 0.1, 3) * (k % 4 != 0))
        cases.append((b[k], q[k] + dq, dR @ R[k], {} if k % 7 else {'max_iter': k % 3}))
    # unreachable AGV points, non-finite input
    cases.append((b[0] * [3.0, 3.0, 1.0], q[0], R[0], {}))
    cases.append((np.full((3, 3), np.nan), q[0], R[0], {}))
    cases.append((b[0], np.array([np.inf, 0.0, 0.1]), R[0], {}))
    steps = set()
    for b_k, q_k, R_k, kw in cases:
        one = forward_kinematics(mech, b_k, q_k, R_k, **kw)
        assert one.q.shape == (3,) and one.R.shape == (3, 3) and one.converged.shape == ()
        ref_q, ref_R, ref_ok, ref_it, ref_res = _batch(mech, b_k, q_k, R_k, **kw)
        assert bool(one.converged) == ref_ok and int(one.iterations) == ref_it
        steps.add(ref_it)
        if ref_ok:
            assert np.max(np.abs(one.q - ref_q)) < 1e-12
            assert np.max(np.abs(one.R - ref_R)) < 1e-12
            assert float(one.residual) <= 1e-12
        elif np.isfinite(ref_res) and ref_it <= 2:
            # stopped early (max_iter): the same iterate
            np.testing.assert_allclose(float(one.residual), ref_res, rtol=1e-9)
        elif np.isfinite(ref_res):
            # 50 steps without converging: the iterates wander, rounding shows
            assert float(one.residual) > 1e-12
        else:
            assert np.isnan(float(one.residual))
    assert {0, 1, 2} <= steps and max(steps) >= 4


def test_one_pose_with_a_singular_jacobian_is_solved_as_the_batch_does(monkeypatch):
    """A zero pivot hands the pose to the batch path (its pseudo-inverse step)."""
    from agvpm_kinematics import fk as fk_module
    mech = Mechanism.default('ball_top')
    b = platform_ik(mech, np.array([0.0, 0.0, 0.15]), np.eye(3)).b
    # R = 0: every p_i = 0, so the rotation columns of the Jacobian vanish
    q0, R0 = np.array([0.0, 0.0, 0.15]), np.zeros((3, 3))
    solves = []
    real = fk_module._solve6
    monkeypatch.setattr(fk_module, '_solve6', lambda a, r: solves.append(real(a, r))
                        or solves[-1])
    one = forward_kinematics(mech, b, q0, R0, max_iter=3)
    assert solves == [None]          # the float path met the zero pivot and gave up
    ref_q, ref_R, ref_ok, ref_it, _res = _batch(mech, b, q0, R0, max_iter=3)
    assert int(one.iterations) == ref_it and bool(one.converged) == ref_ok
    np.testing.assert_array_equal(one.q, ref_q)   # the batch path itself: bit for bit
    np.testing.assert_array_equal(one.R, ref_R)
