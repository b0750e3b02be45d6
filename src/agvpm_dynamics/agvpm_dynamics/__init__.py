"""Inverse dynamics of the three-legged AGV-actuated platform (paper section 3).

Pure numpy and the standard library; PyYAML is imported only by the YAML loaders and
matplotlib only by the paper reproduction's plotting. No ROS imports.

* :mod:`agvpm_dynamics.params`: :class:`PlatformParams`, :class:`DynamicsLimits`.
* :mod:`agvpm_dynamics.platform`: :func:`platform_inverse_dynamics` -> :class:`LegForces`.
* :mod:`agvpm_dynamics.chain`: :class:`ChainConfig`, :func:`solve_trajectory`,
  :class:`ChainStepper` -> :class:`ChainResult` (platform IK, platform ID, AGV IK, AGV ID,
  limit flags).
* :mod:`agvpm_dynamics.paper`: the paper's Figures 7-12 and quoted values
  (console script ``agvpm paper``).
"""

from .chain import (
    ChainConfig,
    ChainFlags,
    ChainResult,
    ChainState,
    ChainStepper,
    solve_trajectory,
)
from .params import DynamicsLimits, PlatformParams, solid_cylinder_inertia
from .platform import LegForces, platform_inverse_dynamics, platform_wrench

__all__ = [
    'ChainConfig',
    'ChainFlags',
    'ChainResult',
    'ChainState',
    'ChainStepper',
    'DynamicsLimits',
    'LegForces',
    'PlatformParams',
    'platform_inverse_dynamics',
    'platform_wrench',
    'solid_cylinder_inertia',
    'solve_trajectory',
]
