"""Pure-numpy kinematics of the three-legged AGV-actuated platform (Rekleitis, Nahon, Saha).

No ROS imports: this package depends on numpy and the standard library only (PyYAML is
imported lazily by :meth:`Mechanism.from_yaml`).

Frames: ``world`` (paper frame n, z up, AGVs on z = 0) and ``platform`` (frame k, origin at the
platform mass centre). ``R`` is ``platform_to_world``; quaternions are (x, y, z, w); angular
rates are expressed in the world frame; SI units throughout.
"""

from .fk import FKResult, forward_kinematics
from .ik import SINGULAR_TOL, PlatformIK, platform_ik
from .maneuvers import (
    PAPER_START_BETA,
    Trajectory,
    compose,
    cycloidal_profile,
    height_for_leg_angle,
    hold,
    paper_maneuver_1,
    paper_maneuver_2,
    sample_times,
    segment,
)
from .mechanism import LAYOUTS, Mechanism, radial_leg_plane_angle
from .memory import keep_freed_memory
from .rotation import (
    check_unit_quaternion,
    matrix_to_quat,
    matrix_to_rotvec,
    normalize_quat,
    quat_norm_error,
    quat_to_matrix,
    rotvec_to_matrix,
    skew,
)
from .workspace import AGV_PAIRS, WorkspaceCheck, WorkspaceLimits, workspace_check

__all__ = [
    # geometry
    'LAYOUTS', 'Mechanism', 'radial_leg_plane_angle',
    # kinematics
    'SINGULAR_TOL', 'PlatformIK', 'platform_ik', 'FKResult', 'forward_kinematics',
    # trajectories
    'PAPER_START_BETA', 'Trajectory', 'compose', 'cycloidal_profile', 'height_for_leg_angle',
    'hold', 'paper_maneuver_1', 'paper_maneuver_2', 'sample_times', 'segment',
    # workspace
    'AGV_PAIRS', 'WorkspaceCheck', 'WorkspaceLimits', 'workspace_check',
    # process setting for repeated large batches
    'keep_freed_memory',
    # rotations
    'check_unit_quaternion', 'matrix_to_quat', 'matrix_to_rotvec', 'normalize_quat',
    'quat_norm_error', 'quat_to_matrix', 'rotvec_to_matrix', 'skew',
]
