"""Workspace flags and margins."""

import math

import numpy as np
import pytest

from agvpm_kinematics import (
    Mechanism,
    WorkspaceLimits,
    paper_maneuver_1,
    platform_ik,
    rotvec_to_matrix,
    workspace_check,
)


def test_paper_maneuver_1_stays_in_the_workspace(mech):
    traj = paper_maneuver_1(mech, rate_hz=100.0)
    check = workspace_check(mech, platform_ik(mech, traj.q, traj.R))
    assert np.all(check.ok) and check.violated() == []
    np.testing.assert_allclose(check.leg_angle_margin[0], math.radians(48.6 - 45.0), atol=1e-12)
    assert np.all(check.agv_distance > 0.1)


def test_low_legs_close_agvs_and_unreachable_are_flagged():
    mech = Mechanism.default('ball_top')
    h = np.array([0.2 * math.sin(math.radians(a)) for a in (60.0, 40.0)] + [0.3])
    q = np.c_[np.zeros((3, 2)), h]
    ik = platform_ik(mech, q, np.eye(3))
    check = workspace_check(mech, ik)
    np.testing.assert_array_equal(check.ok, [True, False, False])
    np.testing.assert_array_equal(check.leg_angle_low[1], True)
    np.testing.assert_allclose(check.leg_angle_margin[1], math.radians(40.0 - 45.0), atol=1e-12)
    np.testing.assert_array_equal(check.unreachable[2], True)
    assert np.all(np.isnan(check.leg_angle_margin[2]))
    assert np.all(check.agv_distance_low[2]) and np.all(np.isnan(check.agv_distance[2]))
    # Spacing: with legs nearly vertical the AGVs sit just outside the attachment circle
    # (radius 0.06 + l cos(89 deg), spacing 0.110 m); a 0.12 m minimum flags every pair.
    hi = platform_ik(mech, [0.0, 0.0, 0.2 * math.sin(math.radians(89.0))], np.eye(3))
    limits = WorkspaceLimits(min_leg_angle=math.radians(45.0), min_agv_distance=0.12)
    check = workspace_check(mech, hi, limits)
    spacing = math.sqrt(3) * (0.06 + 0.2 * math.cos(math.radians(89.0)))
    np.testing.assert_allclose(check.agv_distance, spacing, atol=1e-12)
    np.testing.assert_allclose(check.agv_distance_margin, spacing - 0.12, atol=1e-12)
    assert np.all(check.agv_distance_low) and not check.ok
    assert check.violated() == ['agv_distance_low']


def test_limits_validation():
    assert WorkspaceLimits.from_dict({'min_leg_angle_deg': 30.0}).min_leg_angle == \
        pytest.approx(math.radians(30.0))
    with pytest.raises(ValueError, match='unknown'):
        WorkspaceLimits.from_dict({'min_leg_angle': 0.5})
    with pytest.raises(ValueError):
        WorkspaceLimits(min_agv_distance=-1.0)
    with pytest.raises(ValueError):
        WorkspaceLimits(min_leg_angle=2.0)


def test_single_pose_equals_the_batch(mech):
    """The float path of one pose gives the batched path's values and flags exactly."""
    rng = np.random.default_rng(4)
    n = 400
    q = np.c_[rng.uniform(-0.3, 0.3, (n, 2)), rng.uniform(-0.02, 0.3, n)]
    R = rotvec_to_matrix(rng.uniform(-0.7, 0.7, (n, 3)))
    q[:3] = np.nan
    batch_ik = platform_ik(mech, q, R)
    limits = WorkspaceLimits(min_agv_distance=0.25)
    batch = workspace_check(mech, batch_ik, limits)
    assert not batch.ok.all() and batch.ok.any() and batch.unreachable.any()
    assert batch.agv_distance_low.any() and batch.leg_angle_low.any()
    for i in range(n):
        one = workspace_check(mech, platform_ik(mech, q[i], R[i]), limits)
        for name in ('unreachable', 'leg_angle_low', 'leg_angle_margin', 'agv_distance',
                     'agv_distance_low', 'agv_distance_margin', 'ok'):
            a, b = getattr(one, name), getattr(batch, name)[i]
            assert a.shape == b.shape and a.dtype == b.dtype, name
            np.testing.assert_array_equal(a, b, err_msg=f'{name} at {i}')
