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
