"""The closed loop's arithmetic: the realised platform pose from the AGVs' odometry.

Pure numpy (no ROS); the platform observer node feeds it odometries and commands.

* :class:`CommandHistory` keeps the newest stamped command poses and interpolates them at
  any instant (position linearly, rotation along the geodesic: slerp), so the realised pose is
  compared with the command of the odometry's time, not with the newest command.
* :class:`PoseTracker` runs the forward kinematics on the three latest odometries. Two
  things decide whether its answer can be trusted:

  - **Which solution.** The mechanism has several assembly modes (forward-kinematic
    solutions) for one set of AGV points, and some of them map back to the same AGV points
    through the inverse kinematics too (a platform tilted by ~56 deg with the legs still
    leaning outward, for the default geometry), so a check of the IK branch alone cannot
    tell them apart. Newton converges to the solution nearest its start, so the start is
    what matters: the command at the odometry time comes first (the AGVs carry the platform
    near it unless tracking has failed), the previous solution second (no command, or the
    command's start does not converge). Seeding only from the previous solution, as a
    first version did, lets one bad tick (odometries from far-apart instants after the
    process was starved of CPU) lock the observer onto a wrong mode for good: it then
    reported 0.7 m and 180 deg of tracking error while the AGVs tracked.
  - **When.** The three odometries come from three processes at their own instants; each is
    brought to the newest one's time with its own velocity. That is sound over a few
    odometry periods, not across a gap: when they are more than ``max_spread`` apart (a
    driver stalled, starved or dead), the tick yields nothing instead of a pose extrapolated
    from stale data.

A solution is accepted only if it converged and the inverse kinematics of it returns the
measured AGV points (the IK's branch: legs leaning outward, platform above the floor).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agvpm_kinematics import Mechanism, forward_kinematics, platform_ik
from agvpm_kinematics.rotation import quat_to_matrix

__all__ = ['CommandHistory', 'Odometry', 'PoseTracker', 'Realized']

#: a command's pose: position [m] (world) and quaternion x y z w (platform to world)
Pose7 = Sequence[float]
#: a pose as arrays: position (3,) [m] and rotation matrix (3, 3), both world frame
PoseArrays = tuple[NDArray[np.float64], NDArray[np.float64]]


class CommandHistory:
    """The newest stamped command poses, interpolated in time.

    Parameters
    ----------
    keep : int
        At least this many commands are kept (at most twice as many; trimming is amortised).
    hold_s : float
        How long after the newest command its pose still stands for "now" [s].
    """

    def __init__(self, keep: int = 2000, hold_s: float = 1.0) -> None:
        if keep < 2:
            raise ValueError('keep must be >= 2')
        self.keep = keep
        self.hold_ns = int(hold_s * 1e9)
        self.stamps: list[int] = []
        self.poses: list[Pose7] = []

    def __len__(self) -> int:
        return len(self.stamps)

    def append(self, stamp_ns: int, pose: Pose7) -> bool:
        """Keep a command (stamp [ns], pose); a stamp not after the newest is ignored."""
        if self.stamps and stamp_ns <= self.stamps[-1]:
            return False
        self.stamps.append(stamp_ns)
        self.poses.append(pose)
        if len(self.stamps) >= 2 * self.keep:
            del self.stamps[:-self.keep], self.poses[:-self.keep]
        return True

    @staticmethod
    def _unit(pose: Pose7) -> tuple[list[float], list[float]] | None:
        """Position and unit quaternion of a command pose as floats; None if it is not a
        valid pose (non-finite values, a quaternion of norm < 0.5)."""
        values = [float(v) for v in pose[:7]]
        if not all(map(math.isfinite, values)):
            return None
        norm = math.sqrt(sum(v * v for v in values[3:]))
        if norm < 0.5:
            return None
        return values[:3], [v / norm for v in values[3:]]

    @classmethod
    def arrays(cls, pose: Pose7) -> PoseArrays | None:
        """A command pose as (q, R); None if it is not a valid pose (non-finite values, a
        quaternion of norm < 0.5)."""
        unit = cls._unit(pose)
        return None if unit is None else (np.array(unit[0]), quat_to_matrix(np.array(unit[1])))

    def newest_valid(self) -> PoseArrays | None:
        """The newest command that is a valid pose, as (q, R)."""
        return next((p for p in map(self.arrays, reversed(self.poses)) if p is not None), None)

    def at(self, t_ns: int) -> PoseArrays | None:
        """The command interpolated at t_ns [ns]: the position linearly, the rotation along
        the geodesic (slerp); None before the buffered stream, more than ``hold_s`` after it,
        or next to an invalid command."""
        stamps = self.stamps
        if not stamps:
            return None
        j = bisect.bisect_left(stamps, t_ns)
        if j == 0:
            return None if t_ns < stamps[0] else self.arrays(self.poses[0])
        if j == len(stamps):
            return self.arrays(self.poses[-1]) if t_ns - stamps[-1] < self.hold_ns else None
        t0, t1 = stamps[j - 1], stamps[j]
        p0, p1 = self._unit(self.poses[j - 1]), self._unit(self.poses[j])
        if p0 is None or p1 is None:
            return None
        (q0, u0), (q1, u1) = p0, p1
        s = (t_ns - t0) / (t1 - t0)
        q = np.array([a + s * (b - a) for a, b in zip(q0, q1, strict=True)])
        return q, quat_to_matrix(np.array(_slerp(u0, u1, s)))


def _slerp(u0: list[float], u1: list[float], s: float) -> list[float]:
    """Unit quaternion a fraction s of the way from u0 to u1 along the shorter arc (the
    geodesic between the two rotations)."""
    if sum(a * b for a, b in zip(u0, u1, strict=True)) < 0.0:
        u1 = [-b for b in u1]         # q and -q are the same rotation: take the shorter arc
    # the angle between them, accurate also when it is tiny (acos of the dot is not)
    theta = 2.0 * math.atan2(math.dist(u0, u1), math.hypot(*(a + b for a, b in zip(u0, u1,
                                                                                  strict=True))))
    if theta < 1e-12:
        return list(u0)
    w0, w1 = math.sin((1.0 - s) * theta), math.sin(s * theta)
    out = [w0 * a + w1 * b for a, b in zip(u0, u1, strict=True)]
    norm = math.sqrt(sum(v * v for v in out))
    return [v / norm for v in out]


@dataclass(frozen=True)
class Odometry:
    """One AGV's odometry: stamp [ns], reference point b_i [m] and its velocity [m/s], both
    world frame."""

    stamp_ns: int
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]


@dataclass(frozen=True)
class Realized:
    """A realised platform pose at ``stamp_ns`` [ns]: ``q`` (3,) [m] and ``R`` (3, 3),
    world frame; ``seed`` says where the forward kinematics started ('command', 'previous'
    or 'newest command'); ``command``: the command at ``stamp_ns`` (None outside the
    command stream)."""

    stamp_ns: int
    q: NDArray[np.float64]
    R: NDArray[np.float64]
    seed: str
    command: PoseArrays | None


class PoseTracker:
    """The realised platform pose from three odometries (see the module docstring).

    Parameters
    ----------
    mech : Mechanism
        Geometry and layout, as the controller's.
    max_spread_s : float
        Largest time between the oldest and the newest of the three odometries [s]; beyond
        it :meth:`update` returns None.
    branch_tol : float
        How close the IK of a solution must come to the measured AGV points [m].
    """

    def __init__(self, mech: Mechanism, max_spread_s: float = 0.2,
                 branch_tol: float = 1e-6) -> None:
        if not max_spread_s > 0:
            raise ValueError('max_spread_s must be > 0')
        self.mech = mech
        self.max_spread_ns = int(max_spread_s * 1e9)
        self.branch_tol = branch_tol
        self.previous: PoseArrays | None = None

    def agv_points(self, odoms: Sequence[Odometry]) -> tuple[int, NDArray[np.float64]] | None:
        """The three AGV points brought to the newest odometry's time, with that time [ns];
        None when the odometries are more than ``max_spread_s`` apart."""
        stamps = [o.stamp_ns for o in odoms]
        newest = max(stamps)
        if newest - min(stamps) > self.max_spread_ns:
            return None
        b = np.array([o.position + o.velocity * ((newest - o.stamp_ns) * 1e-9) for o in odoms])
        return newest, b

    def solve(self, b: NDArray[np.float64], seeds: Sequence[tuple[str, PoseArrays | None]]
              ) -> tuple[str, PoseArrays] | None:
        """FK of the AGV points b (3, 3) from each seed in turn: the first that converges on
        the IK's branch, with the seed's name."""
        for name, seed in seeds:
            if seed is None:
                continue
            fk = forward_kinematics(self.mech, b, seed[0], seed[1])
            if not bool(fk.converged):
                continue
            back = platform_ik(self.mech, fk.q, fk.R).b
            if np.all(np.abs(back - b) <= self.branch_tol):   # NaN (unreachable) fails too
                return name, (np.asarray(fk.q), np.asarray(fk.R))
        return None

    def update(self, odoms: Sequence[Odometry], command: CommandHistory) -> Realized | None:
        """The realised pose at the newest odometry's time, None when there is none to
        trust (odometries too far apart, no seed, no solution on the IK's branch)."""
        points = self.agv_points(odoms)
        if points is None:
            return None
        stamp_ns, b = points
        at = command.at(stamp_ns)
        found = self.solve(b, [('command', at), ('previous', self.previous),
                               # odometry from before the first command (AGVs standing)
                               ('newest command', command.newest_valid()
                                if at is None and self.previous is None else None)])
        if found is None:
            return None
        name, pose = found
        self.previous = pose
        return Realized(stamp_ns, pose[0], pose[1], name, at)
