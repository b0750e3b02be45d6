"""Workspace checks on a platform IK result: leg elevation, reachability, AGV spacing.

The paper (4.1) finds that the required friction stays below 1 only while the leg angle stays
above about 45 deg, which sets the default minimum leg elevation. The AGVs are bodies of
finite size, so their centres must also stay apart (default 0.1 m).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .ik import PlatformIK
from .mechanism import Mechanism

__all__ = ['WorkspaceLimits', 'WorkspaceCheck', 'workspace_check', 'AGV_PAIRS']

#: AGV pairs compared by the spacing check, in the order of the pair axis.
AGV_PAIRS = ((0, 1), (1, 2), (2, 0))


@dataclass(frozen=True)
class WorkspaceLimits:
    """Workspace limits.

    Parameters
    ----------
    min_leg_angle : float
        Smallest allowed leg elevation above the floor, ``asin(r_z / l)`` [rad]
        (default 45 deg, paper 4.1).
    min_agv_distance : float
        Smallest allowed horizontal distance between two AGV reference points [m].
    """

    min_leg_angle: float = math.radians(45.0)
    min_agv_distance: float = 0.1

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_leg_angle < math.pi / 2:
            raise ValueError(f'min_leg_angle must be in [0, pi/2) [rad], got {self.min_leg_angle}')
        if not (self.min_agv_distance >= 0.0 and math.isfinite(self.min_agv_distance)):
            raise ValueError(f'min_agv_distance must be finite and >= 0 [m], got '
                             f'{self.min_agv_distance}')

    @classmethod
    def from_dict(cls, params: Mapping[str, Any]) -> WorkspaceLimits:
        """Build from ``{'min_leg_angle_deg': ..., 'min_agv_distance': ...}`` (both optional).

        Raises
        ------
        ValueError
            On unknown keys or invalid values.
        """
        unknown = set(params) - {'min_leg_angle_deg', 'min_agv_distance'}
        if unknown:
            raise ValueError(f'unknown workspace limit(s) {sorted(unknown)}; expected '
                             'min_leg_angle_deg, min_agv_distance')
        return cls(min_leg_angle=math.radians(float(params.get('min_leg_angle_deg', 45.0))),
                   min_agv_distance=float(params.get('min_agv_distance', 0.1)))


@dataclass(frozen=True, eq=False)
class WorkspaceCheck:
    """Per-sample workspace flags for batch shape ``S``; ``True`` means violated.

    Attributes
    ----------
    unreachable : ndarray of bool, shape S + (3,)
        The IK could not place the leg (``not ik.reachable``).
    leg_angle_low : ndarray of bool, shape S + (3,)
        Leg elevation below ``min_leg_angle`` (or unreachable).
    leg_angle_margin : ndarray, shape S + (3,)
        ``elevation - min_leg_angle`` [rad]; negative when violated, NaN when unreachable.
    agv_distance : ndarray, shape S + (3,)
        Horizontal distance between the AGVs of :data:`AGV_PAIRS` [m].
    agv_distance_low : ndarray of bool, shape S + (3,)
        ``agv_distance < min_agv_distance`` (or a member unreachable).
    agv_distance_margin : ndarray, shape S + (3,)
        ``agv_distance - min_agv_distance`` [m]; NaN when a member is unreachable.
    ok : ndarray of bool, shape S
        No flag set.
    """

    unreachable: NDArray[np.bool_]
    leg_angle_low: NDArray[np.bool_]
    leg_angle_margin: NDArray[np.float64]
    agv_distance: NDArray[np.float64]
    agv_distance_low: NDArray[np.bool_]
    agv_distance_margin: NDArray[np.float64]
    ok: NDArray[np.bool_]

    def violated(self) -> list[str]:
        """Names of the flags set anywhere in the batch."""
        return [name for name in ('unreachable', 'leg_angle_low', 'agv_distance_low')
                if bool(np.any(getattr(self, name)))]


def workspace_check(mech: Mechanism, ik: PlatformIK,
                    limits: WorkspaceLimits | None = None) -> WorkspaceCheck:
    """Check an IK result against the workspace limits.

    Parameters
    ----------
    mech : Mechanism
        The geometry the IK was computed for (checked for consistency of the leg count).
    ik : PlatformIK
        Result of :func:`agvpm_kinematics.platform_ik`, batch shape ``S``.
    limits : WorkspaceLimits, optional
        Defaults to ``WorkspaceLimits()``.

    Returns
    -------
    WorkspaceCheck
    """
    if limits is None:
        limits = WorkspaceLimits()
    if np.shape(ik.b)[-2:] != (mech.leg_length.shape[0], 3):
        raise ValueError(f'ik.b has shape {np.shape(ik.b)}, expected (..., 3, 3)')
    if np.shape(ik.b) == (3, 3):
        return _single(ik, limits)
    unreachable = ~np.asarray(ik.reachable)
    margin = np.asarray(ik.elevation) - limits.min_leg_angle
    b = np.asarray(ik.b)
    i, j = np.array(AGV_PAIRS).T
    delta = b[..., i, :2] - b[..., j, :2]
    distance = np.sqrt(np.sum(delta * delta, axis=-1))
    distance_margin = distance - limits.min_agv_distance
    pair_unreachable = unreachable[..., i] | unreachable[..., j]
    angle_low = unreachable | ~(margin >= 0.0)            # NaN counts as violated
    distance_low = pair_unreachable | ~(distance_margin >= 0.0)
    ok = ~(np.any(angle_low, axis=-1) | np.any(distance_low, axis=-1))
    return WorkspaceCheck(unreachable=unreachable, leg_angle_low=angle_low,
                          leg_angle_margin=margin, agv_distance=distance,
                          agv_distance_low=distance_low, agv_distance_margin=distance_margin,
                          ok=ok)


def _single(ik: PlatformIK, limits: WorkspaceLimits) -> WorkspaceCheck:
    """One pose, on Python floats (the controller's case; the same comparisons as the
    batched code, without the per-call cost of numpy on 3-element arrays)."""
    unreachable = [not r for r in np.asarray(ik.reachable).tolist()]
    margin = [e - limits.min_leg_angle for e in np.asarray(ik.elevation).tolist()]
    b = np.asarray(ik.b).tolist()
    delta = [(b[i][0] - b[j][0], b[i][1] - b[j][1]) for i, j in AGV_PAIRS]
    distance = [math.sqrt(dx * dx + dy * dy) for dx, dy in delta]
    distance_margin = [d - limits.min_agv_distance for d in distance]
    angle_low = [u or not m >= 0.0 for u, m in zip(unreachable, margin, strict=True)]
    distance_low = [unreachable[i] or unreachable[j] or not m >= 0.0
                    for (i, j), m in zip(AGV_PAIRS, distance_margin, strict=True)]
    flags = np.array(unreachable + angle_low + distance_low + [not any(angle_low + distance_low)])
    values = np.array(margin + distance + distance_margin)
    return WorkspaceCheck(unreachable=flags[0:3], leg_angle_low=flags[3:6],
                          leg_angle_margin=values[0:3], agv_distance=values[3:6],
                          agv_distance_low=flags[6:9], agv_distance_margin=values[6:9],
                          ok=flags[9, ...])
