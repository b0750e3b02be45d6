"""keep_freed_memory: the allocator setting applies on glibc and does not change results."""

import platform

import numpy as np

from agvpm_kinematics import Mechanism, keep_freed_memory, paper_maneuver_1, platform_ik


def test_keep_freed_memory_applies_on_glibc_and_results_are_unchanged():
    mech = Mechanism.default('ball_bottom')
    traj = paper_maneuver_1(mech, rate_hz=1000.0)
    before = platform_ik(mech, traj.q, traj.R, traj.q_dot, traj.omega)
    applied = keep_freed_memory()
    if platform.libc_ver()[0] == 'glibc':
        assert applied
    after = platform_ik(mech, traj.q, traj.R, traj.q_dot, traj.omega)
    np.testing.assert_array_equal(np.asarray(after.b), np.asarray(before.b))
    np.testing.assert_array_equal(np.asarray(after.b_dot), np.asarray(before.b_dot))
