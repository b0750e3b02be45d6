"""Rotation helpers against independent constructions."""

import numpy as np
import pytest

from agvpm_kinematics import (
    check_unit_quaternion,
    matrix_to_quat,
    matrix_to_rotvec,
    normalize_quat,
    quat_norm_error,
    quat_to_matrix,
    rotvec_to_matrix,
    skew,
)


def axis_angle_matrix(axis, angle):
    """Independent: rotate the basis with the vector form of Rodrigues' formula."""
    axis = axis / np.linalg.norm(axis)
    out = np.empty((3, 3))
    for j, e in enumerate(np.eye(3)):
        out[:, j] = (e * np.cos(angle) + np.cross(axis, e) * np.sin(angle)
                     + axis * np.dot(axis, e) * (1 - np.cos(angle)))
    return out


def test_quaternion_matrix_round_trip_and_independent_formula():
    rng = np.random.default_rng(51)
    quat = normalize_quat(rng.normal(size=(500, 4)))
    R = quat_to_matrix(quat)
    np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)
    back = matrix_to_quat(R)
    assert np.all(back[:, 3] >= 0)
    np.testing.assert_allclose(back, quat * np.sign(quat[:, 3:4]), atol=1e-14)
    for i in range(20):
        x, y, z, w = quat[i]
        angle = 2 * np.arctan2(np.linalg.norm([x, y, z]), w)
        np.testing.assert_allclose(R[i], axis_angle_matrix(np.array([x, y, z]), angle),
                                   atol=1e-14)
    # ROS order (x, y, z, w): 90 deg about z.
    np.testing.assert_allclose(quat_to_matrix([0, 0, np.sqrt(0.5), np.sqrt(0.5)]),
                               [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)


def test_rotvec_exp_log_including_small_and_near_pi_angles():
    rng = np.random.default_rng(52)
    axis = rng.normal(size=(600, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = np.concatenate([rng.uniform(0, np.pi - 1e-3, 400), np.logspace(-12, -2, 100),
                            np.pi - np.logspace(-9, -3, 100)])
    phi = axis * angle[:, None]
    R = rotvec_to_matrix(phi)
    for i in range(0, 600, 37):
        np.testing.assert_allclose(R[i], axis_angle_matrix(axis[i], angle[i]), atol=1e-14)
    back = matrix_to_rotvec(R)
    np.testing.assert_allclose(back, phi, atol=1e-9)         # near pi the log is ill-posed
    np.testing.assert_allclose(back[:500], phi[:500], atol=1e-14)
    np.testing.assert_array_equal(rotvec_to_matrix(np.zeros(3)), np.eye(3))
    np.testing.assert_array_equal(matrix_to_rotvec(np.eye(3)), np.zeros(3))


def test_skew_and_quaternion_checks():
    rng = np.random.default_rng(53)
    a, b = rng.normal(size=(2, 10, 3))
    np.testing.assert_allclose(skew(a) @ b[..., None], np.cross(a, b)[..., None], atol=1e-15)
    q = np.array([0.0, 0.0, 0.0, 1.0])
    assert quat_norm_error(q) == 0.0
    check_unit_quaternion(np.stack([q, normalize_quat([1.0, 2.0, 3.0, 4.0])]))
    with pytest.raises(ValueError, match='not normalised'):
        check_unit_quaternion([0.0, 0.0, 0.0, 1.1])
    with pytest.raises(ValueError, match='non-finite'):
        check_unit_quaternion([np.nan, 0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match='zero quaternion'):
        normalize_quat(np.zeros(4))
    with pytest.raises(ValueError, match=r'\(\.\.\., 4\)'):
        quat_to_matrix(np.zeros(3))


def test_one_quaternion_on_floats_equals_the_batch_bit_for_bit():
    """normalize_quat and quat_to_matrix take a float path for a single quaternion (the
    controller's case); it gives the batch's results exactly."""
    rng = np.random.default_rng(12)
    quats = rng.normal(size=(1000, 4)) * rng.uniform(0.1, 10.0, (1000, 1))
    unit = normalize_quat(quats)
    mats = quat_to_matrix(unit)
    for k in range(len(quats)):
        one = normalize_quat(quats[k])
        assert one.shape == (4,) and one.tobytes() == unit[k].tobytes()
        m = quat_to_matrix(one)
        assert m.shape == (3, 3) and m.tobytes() == mats[k].tobytes()
    with pytest.raises(ValueError, match='zero'):
        normalize_quat(np.zeros(4))
    with pytest.raises(ValueError, match='zero'):
        normalize_quat(np.zeros((2, 4)))


def test_one_matrix_to_quaternion_on_floats_equals_the_batch_bit_for_bit():
    """matrix_to_quat takes a float path for one matrix (the observer's case): the batch's
    result exactly, on every branch of Shepperd's method, on ties, and on non-finite or
    non-orthogonal input."""
    rng = np.random.default_rng(13)
    quats = normalize_quat(rng.normal(size=(2000, 4)))
    mats = [quat_to_matrix(quats)]
    # each of the four candidates the largest: rotations by ~pi about x, y, z, and small ones
    for axis in np.eye(3):
        mats.append(rotvec_to_matrix((np.pi - rng.uniform(0, 0.3, (200, 1))) * axis
                                     + rng.normal(0, 0.05, (200, 3))))
    mats.append(rotvec_to_matrix(rng.normal(0, 0.1, (200, 3))))
    special = np.array([np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]),
                        np.diag([-1.0, -1.0, 1.0]),
                        np.diag([-1.0 / 3, -1.0 / 3, -1.0 / 3]),     # a three-way tie
                        np.full((3, 3), np.nan), np.full((3, 3), np.inf),
                        np.diag([np.nan, 1.0, 1.0]), np.diag([1.0, 1.0, np.nan]),
                        np.zeros((3, 3)), rng.normal(size=(3, 3)), 1e300 * np.eye(3)])
    mats.append(special)
    batch = np.concatenate(mats)
    with np.errstate(invalid='ignore', over='ignore'):
        expected = matrix_to_quat(batch)
        for k in range(len(batch)):
            one = matrix_to_quat(batch[k])
            assert one.shape == (4,)
            assert one.tobytes() == expected[k].tobytes() or (
                np.isnan(one).all() and np.isnan(expected[k]).all()), (k, one, expected[k])
    assert {int(np.argmax(np.abs(q))) for q in expected[:-len(special)]} == {0, 1, 2, 3}
