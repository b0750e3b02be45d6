"""One executed sample of the chain, and whether it is safe to execute.

:func:`solve` runs the library chain for one :class:`~agvpm_bringup.governor.PlatformMotion`
and flattens the result into :class:`ChainOutputs` (per-AGV arrays, batch of one).
:func:`assess` says why a sample must not be executed (the first violated limit, as a code
and a sentence), :meth:`ChainOutputs.warning` when a margin is small. Pure numpy.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from agvpm_bringup.config import SuiteConfig
from agvpm_bringup.governor import PlatformMotion
from agvpm_dynamics.chain import ChainFlags, ChainStepper
from agvpm_kinematics import WorkspaceLimits, workspace_check
from agvpm_kinematics.workspace import WorkspaceCheck

FloatArray = NDArray[np.float64]

#: chain flag -> (status code, sentence); the order is the order of precedence
_FLAG_REASONS = {
    'unreachable': ('unreachable', 'the platform pose is out of reach of leg(s) {legs}'),
    'ill_conditioned': ('ill_conditioned', 'the leg forces are ill-conditioned (singular pose)'),
    'lift_off': ('lift_off', 'leg(s) {legs} would lift off their AGVs'),
    'friction_exceeded': ('friction_limit',
                          'AGV(s) {legs} need friction mu = {mu} above the limit {max_mu:g}'),
    'speed_exceeded': ('agv_speed_limit', 'AGV(s) {legs} would exceed the speed limit'),
    'acceleration_exceeded': ('agv_acceleration_limit',
                              'AGV(s) {legs} would exceed the acceleration limit'),
    'steer_rate_exceeded': ('steer_rate_limit', 'AGV(s) {legs} would exceed the steer rate limit'),
    'steer_acceleration_exceeded': ('steer_acceleration_limit',
                                    'AGV(s) {legs} would exceed the steer acceleration limit'),
    'drive_torque_exceeded': ('drive_torque_limit',
                              'AGV(s) {legs} would exceed the drive torque limit'),
    'steer_torque_exceeded': ('steer_torque_limit',
                              'AGV(s) {legs} would exceed the steer torque limit'),
}


@dataclasses.dataclass(frozen=True)
class ChainOutputs:
    """Everything the controller publishes for one sample (world frame, SI units).

    Per-AGV vectors have shape (3, 3) (AGV, xyz), per-AGV scalars (3,).
    """

    q: FloatArray
    R: FloatArray
    top: FloatArray
    b: FloatArray
    b_dot: FloatArray
    b_ddot: FloatArray
    steer_angle: FloatArray
    steer_rate: FloatArray
    steer_acceleration: FloatArray
    drive_rate: FloatArray
    drive_acceleration: FloatArray
    drive_torque: FloatArray
    steer_torque: FloatArray
    force: FloatArray
    moment: FloatArray
    normal_force: FloatArray
    mu: FloatArray
    leg_angle: FloatArray
    elevation: FloatArray
    flags: ChainFlags
    workspace_problem: tuple[str, str] | None

    def all_finite(self) -> bool:
        """True when every published number is finite."""
        return all(bool(np.isfinite(getattr(self, f.name)).all())
                   for f in dataclasses.fields(self)
                   if f.name not in ('flags', 'workspace_problem'))

    def warning(self, config: SuiteConfig, fraction: float = 0.9) -> tuple[str, str] | None:
        """``(code, reason)`` when a margin is small (above ``fraction`` of a limit)."""
        max_mu = config.chain.limits.max_mu
        if float(np.max(self.mu)) > fraction * max_mu:
            return ('friction_margin',
                    f'required friction {float(np.max(self.mu)):.3f} near the limit {max_mu:g}')
        low = config.workspace.min_leg_angle
        if float(np.min(self.elevation)) < low + math.radians(2.0):
            return ('leg_angle_margin',
                    f'leg elevation {math.degrees(float(np.min(self.elevation))):.1f} deg near '
                    f'the minimum {math.degrees(low):.1f} deg')
        return None


def solve(stepper: ChainStepper, m: PlatformMotion, workspace: WorkspaceLimits) -> ChainOutputs:
    """Run the chain for one sample, check the workspace, flatten the result."""
    res = stepper.step(m.t, m.q, m.R, m.v, m.w, m.a, m.alpha, m.jerk, m.angular_jerk)
    ik, f, mo, tq = res.ik, res.forces, res.motion, res.torques
    assert ik.b_dot is not None and ik.b_ddot is not None
    ws = workspace_check(stepper.config.mechanism, ik, workspace)
    return ChainOutputs(
        q=np.asarray(m.q), R=np.asarray(m.R), top=ik.top, b=ik.b, b_dot=ik.b_dot,
        b_ddot=ik.b_ddot, steer_angle=mo.steer_angle, steer_rate=mo.steer_rate,
        steer_acceleration=mo.steer_acceleration, drive_rate=mo.drive_rate,
        drive_acceleration=mo.drive_acceleration, drive_torque=tq.drive_torque,
        steer_torque=tq.steer_torque, force=f.force_on_agv, moment=f.moment_on_agv,
        normal_force=f.normal_force, mu=f.mu, leg_angle=ik.gamma, elevation=ik.elevation,
        flags=res.flags, workspace_problem=_workspace_problem(ws, ik.elevation))


def _workspace_problem(ws: WorkspaceCheck, elevation: FloatArray) -> tuple[str, str] | None:
    low = np.asarray(ws.leg_angle_low) & ~np.asarray(ws.unreachable)
    if low.any():
        legs = ', '.join(str(i + 1) for i in np.flatnonzero(low))
        return ('leg_angle_limit',
                f'leg(s) {legs} would be at {math.degrees(float(np.nanmin(elevation))):.1f} deg '
                'elevation, below the minimum')
    close = np.asarray(ws.agv_distance_low) & ~np.asarray(ws.unreachable).any()
    if close.any():
        return 'agv_clearance', 'two AGVs would come closer than the minimum distance'
    return None


def assess(out: ChainOutputs, config: SuiteConfig) -> tuple[str, str] | None:
    """Why this sample must not be executed, as ``(code, reason)``; None when it is safe."""
    flags = out.flags
    for name, (code, text) in _FLAG_REASONS.items():
        value = np.asarray(getattr(flags, name))
        if value.any():
            legs = ', '.join(str(i + 1) for i in np.flatnonzero(np.atleast_1d(value)))
            mu = ', '.join(f'{v:.2f}' for v in out.mu[np.atleast_1d(value)]) \
                if value.ndim else ''
            return code, text.format(legs=legs, mu=mu, max_mu=config.chain.limits.max_mu)
    if out.workspace_problem is not None:
        return out.workspace_problem
    if not bool(flags.ok) or not out.all_finite():
        return 'non_finite_result', 'the chain gave a non-finite value for this command'
    return None
