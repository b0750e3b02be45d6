"""Inverse dynamics of the three-legged AGV-actuated platform (paper section 3).

Pure numpy and the standard library; PyYAML is imported only by the YAML loaders.

* :mod:`agvpm_dynamics.params`: :class:`PlatformParams`, :class:`DynamicsLimits`.
* :mod:`agvpm_dynamics.platform`: :func:`platform_inverse_dynamics` -> :class:`LegForces`.
"""

from .params import DynamicsLimits, PlatformParams, solid_cylinder_inertia
from .platform import LegForces, platform_inverse_dynamics, platform_wrench

__all__ = [
    'DynamicsLimits',
    'LegForces',
    'PlatformParams',
    'platform_inverse_dynamics',
    'platform_wrench',
    'solid_cylinder_inertia',
]
