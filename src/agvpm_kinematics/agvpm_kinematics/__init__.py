"""Pure-numpy kinematics of the three-legged AGV-actuated platform (Rekleitis, Nahon, Saha).

No ROS imports: this package depends on numpy and the standard library only (PyYAML is
imported lazily by :meth:`Mechanism.from_yaml`).
"""

from .ik import SINGULAR_TOL, PlatformIK, platform_ik
from .mechanism import LAYOUTS, Mechanism, radial_leg_plane_angle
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

__all__ = [
    'LAYOUTS', 'Mechanism', 'radial_leg_plane_angle',
    'SINGULAR_TOL', 'PlatformIK', 'platform_ik',
    'check_unit_quaternion', 'matrix_to_quat', 'matrix_to_rotvec', 'normalize_quat',
    'quat_norm_error', 'quat_to_matrix', 'rotvec_to_matrix', 'skew',
]
