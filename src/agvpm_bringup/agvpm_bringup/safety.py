"""One executed sample of the chain, whether it is safe to execute, and the final limiter.

:func:`solve` runs the library chain for one :class:`~agvpm_bringup.governor.PlatformMotion`
and flattens the result into :class:`ChainOutputs` (per-AGV arrays, batch of one).
A sample is tried on a copy of the streaming chain (:meth:`ChainStepper.copy
<agvpm_dynamics.chain.ChainStepper.copy>`), so that a refused sample leaves no trace in the
steer history of the real one.
:func:`assess` says why a sample must not be executed (the first violated limit, as a code
and a sentence), :meth:`ChainOutputs.warning` when a margin is small.

:class:`SetpointLimiter` is the last stage before the AGV setpoints are published. It keeps,
per AGV, the last published wheel state and checks the next sample against
:class:`SetpointLimits` (:meth:`SetpointLimiter.problem`): steer rate and its change within
the steer rate and acceleration limits, heading change reachable from the last heading and
steer rate under the steer acceleration limit, drive (wheel) acceleration and its change
within the acceleration limit and the jerk limit, drive rate change reachable under the jerk
limit, AGV position change consistent with the two velocities. A sample that passes is
published unchanged (TRACK mode: bit-identical to the library); in TRACK mode a sample that
does not is refused (code ``setpoint_jump``), in the governor's own modes (brake, hold,
blend) it is replaced by the nearest reachable wheel motion (:meth:`SetpointLimiter.limit`):
the heading follows the library's at the steer limits, the drive rate follows the
projection of the library's b_dot on that heading at the acceleration and jerk limits. The
setpoint's position stays the library's b_i (the platform's plan); the AGV driver's position
feedback closes the gap left by a limited sample.

:class:`Supervisor` makes every decision of the controller node from arrays (validation,
governor, chain on a copy, limits, limiter, status), so that the node only converts
messages and publishes.

One exception, in TRACK mode only: when the last published setpoint was at rest
(``|b_dot| < agv.hold_speed``, heading held), the heading of the next one may differ from
it by any angle, and its drive rate need only start from rest -- the AGV starts from rest in
a direction its wheels do not point to yet and steers in place first (the library's held
heading at the first motion). A streaming controller cannot know that direction earlier
without delaying the command stream, and TRACK mode is the library's output unchanged.

A controller started while the AGVs already stand somewhere (a restart after a crash: the
drivers stopped on their setpoint watchdog) starts from where they are, not from the first
command: when every driver reports fresh odometry at rest before the first command,
:meth:`Supervisor.command` takes the platform pose from the forward kinematics of the
measured AGV positions (:func:`measured_pose`), HOLDs there (:meth:`Governor.start_at`,
limiter seeded with the measured wheel state, :meth:`SetpointLimiter.start_at`) and blends
into the command. Whatever the start, the first setpoint must lie within
:data:`START_TOLERANCE` of every AGV position measured (code ``start_position``). Without
any odometry (a fresh start: the simulated drivers home at their first setpoint) the base
starts as before, at the first command's pose.

Pure numpy.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from agvpm_agv import AgvMotion, agv_inverse_dynamics
from agvpm_bringup.config import SuiteConfig
from agvpm_bringup.governor import Governor, Mode, PlatformMotion, validate_command
from agvpm_dynamics.chain import ChainFlags, ChainStepper
from agvpm_kinematics import (Mechanism, WorkspaceLimits, forward_kinematics,
                              height_for_leg_angle, platform_ik, workspace_check)
from agvpm_kinematics.rotation import matrix_to_rotvec, normalize_quat, rotvec_to_matrix
from agvpm_kinematics.workspace import WorkspaceCheck

FloatArray = NDArray[np.float64]

#: chain flag -> (status code, sentence), in the order of precedence, except that the
#: workspace limits come right after ``unreachable`` (see :func:`assess`)
_FLAG_REASONS: dict[str, tuple[str, str]] = {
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
        isfinite = math.isfinite   # on floats: ~100 numbers, 19 arrays, one command
        return all(all(map(isfinite, np.asarray(getattr(self, name)).ravel().tolist()))
                   for name in _ARRAY_FIELDS)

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


#: the array fields of :class:`ChainOutputs` (everything published)
_ARRAY_FIELDS = tuple(f.name for f in dataclasses.fields(ChainOutputs)
                      if f.name not in ('flags', 'workspace_problem'))


def solve(stepper: ChainStepper, m: PlatformMotion, workspace: WorkspaceLimits) -> ChainOutputs:
    """Run the chain for one sample (advancing ``stepper``), check the workspace, flatten."""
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


def _legs(value: NDArray[np.bool_]) -> str:
    return ', '.join(str(i + 1) for i in np.flatnonzero(np.atleast_1d(value)))


#: Largest distance [m] of an AGV's first setpoint from its measured (odometry) position
#: when the base starts. At a restart the first setpoint is the inverse kinematics of the
#: forward kinematics of the measured positions (equal to them within ~1e-9 m); what is
#: left is the drift of an AGV at rest (below ``agv.hold_speed``, 1 mm/s) over the odometry
#: age (at most the controller's ``driver_timeout``, 0.5 s) and the driver's hold error
#: (sub-millimetre): 10 mm bounds all of it with a margin, and is well below what a
#: leg's geometry tolerates uncoordinated.
START_TOLERANCE = 0.01
#: Largest mismatch [m] of the measured AGV positions with the inverse kinematics of the
#: pose found from them (fixed leg lengths, legs in their planes, the inverse kinematics'
#: assembly mode): a larger one means the positions are not those of the mechanism.
START_CONSISTENCY = 1e-6
#: Yaw angles tried as initial guesses of :func:`measured_pose` [rad] (the mechanism has
#: several assembly modes; Newton converges to the one nearest the guess).
_START_YAWS = np.radians(np.arange(0.0, 360.0, 30.0))


def measured_pose(mech: Mechanism, b: FloatArray
                  ) -> tuple[FloatArray, FloatArray, float] | tuple[str, str]:
    """The platform pose at measured AGV positions (forward kinematics), or why not.

    ``agvpm_kinematics.forward_kinematics`` from a level platform at the start height
    (``height_for_leg_angle``, the paper's start elevation) above the centroid of the AGVs,
    at the yaws of ``_START_YAWS`` (one batch); a solution counts only if its inverse
    kinematics gives the measured positions back within :data:`START_CONSISTENCY` (the same
    assembly mode as the controller's, every leg reachable). Of those, the one with the
    smallest rotation from level and unyawed.

    Parameters
    ----------
    mech : Mechanism
        Geometry.
    b : ndarray, shape (3, 3)
        Measured AGV reference points, world [m] (z is set to 0: the AGVs roll on z = 0).

    Returns
    -------
    (q, R, mismatch) or (code, reason)
        q (3,) world [m], R (3, 3) platform_to_world, mismatch [m]; or ``('start_pose',
        reason)`` when FK does not converge or no solution reproduces the positions.
    """
    b = np.array(b, dtype=float)
    b[:, 2] = 0.0
    n = len(_START_YAWS)
    q0 = np.array([b[:, 0].mean(), b[:, 1].mean(), height_for_leg_angle(mech)])
    R0 = rotvec_to_matrix(np.stack([np.zeros(n), np.zeros(n), _START_YAWS], axis=-1))
    fk = forward_kinematics(mech, np.broadcast_to(b, (n, 3, 3)), np.broadcast_to(q0, (n, 3)),
                            R0, tol=1e-10)
    if not fk.converged.any():
        return ('start_pose', 'the forward kinematics of the AGV positions does not converge '
                f'(residual {float(np.nanmin(fk.residual)):.3g} m): they are inconsistent '
                'with the fixed leg lengths')
    ik = platform_ik(mech, fk.q, fk.R)
    mismatch = np.max(np.linalg.norm(ik.b - b, axis=-1), axis=-1)
    good = fk.converged & ik.reachable.all(axis=-1) & (mismatch <= START_CONSISTENCY)
    if not good.any():
        worst = float(np.nanmin(np.where(fk.converged, mismatch, np.nan)))
        return ('start_pose', 'no platform pose of the mechanism puts the AGVs at their '
                f'measured positions (closest off by {worst:.3g} m)')
    angle = np.linalg.norm(matrix_to_rotvec(fk.R), axis=-1)
    k = int(np.argmin(np.where(good, angle, np.inf)))
    return fk.q[k], fk.R[k], float(mismatch[k])


#: the flags of the platform and its legs (the rest are AGV actuator limits)
PLATFORM_FLAGS = ('ill_conditioned', 'lift_off', 'friction_exceeded')


def assess(out: ChainOutputs, config: SuiteConfig, actuators: bool = True
           ) -> tuple[str, str] | None:
    """Why this sample must not be executed, as ``(code, reason)``; None when it is safe.

    Precedence: geometry before dynamics -- ``unreachable``, then the workspace limits
    (``leg_angle_limit``, ``agv_clearance``), then the chain's other flags in the order of
    ``_FLAG_REASONS`` (``ill_conditioned``, ``lift_off``, ``friction_limit``, the AGV limits),
    then ``non_finite_result``. (Below the minimum leg angle the friction limit is usually
    exceeded too; the leg angle is the cause.)

    ``actuators`` False leaves out the AGV actuator limits (speed, acceleration, steer rate
    and acceleration, torques): for the governor's own motions (brake, hold, blend), whose
    setpoints the :class:`SetpointLimiter` keeps within the AGV limits, a refusal would only
    make the motion harsher.
    """
    flags = out.flags
    if out.workspace_problem is None and bool(flags.ok) and out.all_finite():
        return None  # the common case, at once: no flag at all
    unreachable = np.asarray(flags.unreachable)
    if unreachable.any():
        return ('unreachable',
                f'the platform pose is out of reach of leg(s) {_legs(unreachable)}')
    if out.workspace_problem is not None:
        return out.workspace_problem
    for name, (code, text) in _FLAG_REASONS.items():
        if name == 'unreachable' or (not actuators and name not in PLATFORM_FLAGS):
            continue
        value = np.asarray(getattr(flags, name))
        if value.any():
            mu = ', '.join(f'{v:.2f}' for v in out.mu[np.atleast_1d(value)]) \
                if value.ndim else ''
            return code, text.format(legs=_legs(value), mu=mu,
                                     max_mu=config.chain.limits.max_mu)
    if not out.all_finite() or (actuators and not bool(flags.ok)):
        return 'non_finite_result', 'the chain gave a non-finite value for this command'
    return None


def check_command(config: SuiteConfig, m: PlatformMotion,
                  heading: FloatArray | None) -> tuple[str, str] | None:
    """:func:`assess` of a command on its own (a fresh chain seeded with ``heading``).

    While the governor blends, the executed motion is not the command; the command must
    still be one the base could execute, or the blend would steer toward it.
    """
    return assess(solve(config.chain_stepper(heading), m, config.workspace), config)


# -- the final setpoint limiter ---------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class SetpointLimits:
    """Limits of the published AGV setpoint stream, one set for every AGV.

    Parameters
    ----------
    max_steer_rate : float
        ``agv_limits.max_steer_rate`` [rad/s].
    max_steer_acceleration : float
        ``agv_limits.max_steer_acceleration`` [rad/s^2]: bounds the change of steer rate
        between setpoints and the heading change.
    max_drive_rate : float
        ``agv_limits.max_speed / agv.wheel_radius`` [rad/s].
    max_drive_acceleration : float
        ``agv_limits.max_acceleration / agv.wheel_radius`` [rad/s^2]: bounds the drive
        acceleration and the change of drive rate.
    max_drive_jerk : float
        ``controller.max_agv_jerk / agv.wheel_radius`` [rad/s^3]: bounds the change of drive
        acceleration between setpoints.
    max_acceleration : float
        ``agv_limits.max_acceleration`` [m/s^2]: bounds the AGV position change beyond the
        velocities' (TRACK check).
    rest_speed : float
        ``agv.hold_speed`` [m/s]: a setpoint slower than this is at rest.
    wheel_radius : float
        ``agv.wheel_radius`` [m].
    """

    max_steer_rate: float
    max_steer_acceleration: float
    max_drive_rate: float
    max_drive_acceleration: float
    max_drive_jerk: float
    max_acceleration: float
    rest_speed: float
    wheel_radius: float

    @classmethod
    def from_config(cls, config: SuiteConfig) -> SetpointLimits:
        """The limits of a suite configuration (see the parameters)."""
        lim, agv = config.chain.agv_limits, config.chain.agv
        r = agv.wheel_radius
        return cls(max_steer_rate=lim.max_steer_rate,
                   max_steer_acceleration=lim.max_steer_acceleration,
                   max_drive_rate=lim.max_speed / r,
                   max_drive_acceleration=lim.max_acceleration / r,
                   max_drive_jerk=config.governor.max_agv_jerk / r,
                   max_acceleration=lim.max_acceleration, rest_speed=agv.hold_speed,
                   wheel_radius=r)


@dataclasses.dataclass(frozen=True)
class WheelState:
    """The last published setpoint of the three AGVs (shapes (3,) and (3, 3), world, SI).

    Attributes
    ----------
    stamp_ns : int
        Stamp of the setpoint (command time base) [ns].
    steer_angle, steer_rate : ndarray, shape (3,)
        REP 103 heading [rad] and its rate [rad/s].
    drive_rate, drive_acceleration : ndarray, shape (3,)
        theta_dot [rad/s], theta_ddot [rad/s^2].
    b, b_dot : ndarray, shape (3, 3)
        AGV reference point [m] and its velocity [m/s].
    """

    stamp_ns: int
    steer_angle: FloatArray
    steer_rate: FloatArray
    drive_rate: FloatArray
    drive_acceleration: FloatArray
    b: FloatArray
    b_dot: FloatArray

    @classmethod
    def of(cls, out: ChainOutputs, stamp_ns: int) -> WheelState:
        """The wheel state of a sample published with stamp ``stamp_ns`` [ns]."""
        return cls(int(stamp_ns), out.steer_angle, out.steer_rate, out.drive_rate,
                   out.drive_acceleration, out.b, out.b_dot)


def reach_bound(limit: float, dt: float, change: FloatArray) -> FloatArray:
    """Largest deviation of an integral from the trapezoid rule under a bounded derivative.

    A signal x with |x_dot| <= ``limit`` that goes from x0 to x1 = x0 + ``change`` in ``dt``
    has an integral within ``(x0 + x1) dt / 2 +- (limit^2 dt^2 - change^2) / (4 limit)``
    (bang-bang); negative when ``|change| > limit dt`` (unreachable).

    Parameters
    ----------
    limit : float
        Bound of the derivative of x.
    dt : float
        Interval [s].
    change : ndarray
        x1 - x0.
    """
    return (limit * limit * dt * dt - change * change) / (4.0 * limit)


def _approach(err: FloatArray, limit: float, dt: float) -> FloatArray:
    """Rate toward a target at distance |err| that stops on it under |rate_dot| <= limit.

    The braking parabola evaluated with the one-step lag of the sampled loop
    (``v^2 / (2 limit) + v dt / 2 = |err|``), and never more than |err| / dt; signed as err.
    """
    e = np.abs(err)
    rate = limit * (np.sqrt(0.25 * dt * dt + 2.0 * e / limit) - 0.5 * dt)
    return np.sign(err) * np.minimum(rate, e / dt)


#: the checks of :meth:`SetpointLimiter.problem`, in their order of precedence
_LIMITER_CHECKS = ('steer rate', 'steer rate change', 'heading change', 'drive rate',
                   'drive acceleration', 'drive acceleration change', 'drive rate change',
                   'position change')


class SetpointLimiter:
    """The final per-AGV stage of the setpoint stream (see the module docstring).

    Parameters
    ----------
    limits : SetpointLimits
        Setpoint limits.
    agv : agvpm_agv.AgvParams
        For the torques of a limited sample (``agvpm_agv.agv_inverse_dynamics``).
    """

    #: relative and absolute slack of the checks (rounding of the library's own values)
    SLACK = 1e-9

    def __init__(self, limits: SetpointLimits, agv: object) -> None:
        self.limits = limits
        self.agv = agv
        self.state: WheelState | None = None

    def problem(self, out: ChainOutputs, stamp_ns: int, presteer: bool = True
                ) -> tuple[str, str] | None:
        """``('setpoint_jump', reason)`` when ``out``, to be published with stamp
        ``stamp_ns`` [ns], cannot follow the last setpoint.

        ``presteer``: allow any heading change after a setpoint at rest (TRACK mode, see the
        module docstring). The first setpoint ever must be at rest (steer and drive rates
        below the limits' single step from rest). Intervals are those of the published
        stamps (integer ns), exactly.
        """
        lim = self.limits
        prev = self.state
        eps = self.SLACK
        if prev is None:
            moving = (np.abs(out.drive_rate) * lim.wheel_radius > lim.rest_speed) | (
                np.abs(out.steer_rate) > eps)
            if moving.any():
                return ('setpoint_jump',
                        f'AGV(s) {_legs(moving)}: the first setpoint is not at rest')
            return None
        dt = (int(stamp_ns) - prev.stamp_ns) * 1e-9
        if not dt > 0.0:
            return ('setpoint_jump', f'setpoint stamp {stamp_ns * 1e-9:.9f} s not after the '
                    f'last {prev.stamp_ns * 1e-9:.9f} s')
        # per AGV on Python floats (IEEE doubles, the same operations in the same order as
        # array code would do them: about 6 us instead of 35 us of small-array numpy calls)
        a_s, j_d = lim.max_steer_acceleration, lim.max_drive_jerk
        r, rest = lim.wheel_radius, lim.rest_speed
        max_sr, max_dr = lim.max_steer_rate, lim.max_drive_rate
        max_da, max_pos = lim.max_drive_acceleration, 0.25 * lim.max_acceleration * dt * dt
        start_speed = (rest + lim.max_acceleration * dt) * (1 + eps)
        a_s_dt, j_d_dt = a_s * dt * (1 + eps) + eps, j_d * dt * (1 + eps) + eps
        rb_s, rb_d = a_s * a_s * dt * dt, j_d * j_d * dt * dt
        bad: list[list[int]] = [[] for _ in _LIMITER_CHECKS]
        for i, (sa, sr, dr, da, b, bd, psa, psr, pdr, pda, pb, pbd) in enumerate(zip(
                out.steer_angle.tolist(), out.steer_rate.tolist(), out.drive_rate.tolist(),
                out.drive_acceleration.tolist(), out.b.tolist(), out.b_dot.tolist(),
                prev.steer_angle.tolist(), prev.steer_rate.tolist(), prev.drive_rate.tolist(),
                prev.drive_acceleration.tolist(), prev.b.tolist(), prev.b_dot.tolist(),
                strict=True),
                start=1):
            d_rate, d_acc = sr - psr, da - pda
            heading_off = sa - psa - 0.5 * dt * (sr + psr)
            drive_off = dr - pdr - 0.5 * dt * (da + pda)
            heading_bad = abs(heading_off) > (rb_s - d_rate * d_rate) / (4.0 * a_s) + eps * (
                1 + abs(sa))
            drive_bad = abs(drive_off) > (rb_d - d_acc * d_acc) / (4.0 * j_d) + eps * (
                1 + abs(dr))
            if presteer and abs(pdr) * r < rest and psr == 0.0:
                # after a setpoint at rest the heading may step; the drive rate, the
                # projection of a velocity below the hold speed on the heading left behind,
                # then only has to start from rest
                heading_bad = False
                drive_bad = drive_bad and not abs(dr) * r <= start_speed
            off_x = b[0] - pb[0] - 0.5 * dt * (bd[0] + pbd[0])
            off_y = b[1] - pb[1] - 0.5 * dt * (bd[1] + pbd[1])
            for k, violated in enumerate((
                    abs(sr) > max_sr * (1 + eps) + eps, abs(d_rate) > a_s_dt, heading_bad,
                    abs(dr) > max_dr * (1 + eps) + eps, abs(da) > max_da * (1 + eps) + eps,
                    abs(d_acc) > j_d_dt, drive_bad,
                    math.sqrt(off_x * off_x + off_y * off_y) > max_pos + eps)):
                if violated:
                    bad[k].append(i)
        for what, agvs in zip(_LIMITER_CHECKS, bad, strict=True):
            if agvs:
                return ('setpoint_jump',
                        f'AGV(s) {", ".join(map(str, agvs))}: the {what} from the last '
                        f'setpoint {dt * 1e3:.1f} ms before exceeds the AGV limits')
        return None

    def limit(self, out: ChainOutputs, stamp_ns: int) -> tuple[ChainOutputs, bool]:
        """The sample to publish with stamp ``stamp_ns`` [ns] for ``out``, and whether it is
        ``out`` unchanged.

        ``out`` itself when :meth:`problem` (without the presteer exception) finds nothing,
        else the nearest wheel motion within the limits (see the module docstring). Call
        :meth:`commit` with what is published.
        """
        prev = self.state
        if prev is None or self.problem(out, stamp_ns, presteer=False) is None:
            return out, True
        lim = self.limits
        dt = (int(stamp_ns) - prev.stamp_ns) * 1e-9
        if not dt > 0.0:
            return out, False
        r = lim.wheel_radius
        a_s = lim.max_steer_acceleration
        # steer: second order, rate and acceleration limited, toward the library's heading
        rate_goal = np.clip(out.steer_rate + _approach(out.steer_angle - prev.steer_angle,
                                                       a_s, dt),
                            -lim.max_steer_rate, lim.max_steer_rate)
        steer_rate = prev.steer_rate + np.clip(rate_goal - prev.steer_rate, -a_s * dt, a_s * dt)
        steer_acc = (steer_rate - prev.steer_rate) / dt
        steer = prev.steer_angle + 0.5 * dt * (prev.steer_rate + steer_rate)
        # drive: third order, toward the projection of b_dot on the published heading
        u = np.stack([np.cos(steer), np.sin(steer), np.zeros(3)], axis=-1)
        e = np.stack([-np.sin(steer), np.cos(steer), np.zeros(3)], axis=-1)
        v_ref = np.clip(np.einsum('ij,ij->i', u, out.b_dot) / r,
                        -lim.max_drive_rate, lim.max_drive_rate)
        a_ref = np.clip(np.einsum('ij,ij->i', u, out.b_ddot) / r,
                        -lim.max_drive_acceleration, lim.max_drive_acceleration)
        j_d, a_d = lim.max_drive_jerk, lim.max_drive_acceleration
        rel = prev.drive_acceleration - a_ref
        # velocity error left once the relative acceleration is ramped out at the jerk limit
        sigma = v_ref - prev.drive_rate - 0.5 * rel * np.abs(rel) / j_d
        acc_goal = np.clip(a_ref + _approach(sigma, j_d, dt), -a_d, a_d)
        drive_acc = prev.drive_acceleration + np.clip(acc_goal - prev.drive_acceleration,
                                                      -j_d * dt, j_d * dt)
        drive_rate = prev.drive_rate + 0.5 * dt * (prev.drive_acceleration + drive_acc)
        b_dot = r * drive_rate[:, None] * u
        b_ddot = r * (drive_acc[:, None] * u + (drive_rate * steer_rate)[:, None] * e)
        motion = AgvMotion(steer_angle=steer, steer_rate=steer_rate,
                           steer_acceleration=steer_acc, drive_rate=drive_rate,
                           drive_acceleration=drive_acc, held=np.zeros(3, dtype=bool),
                           reversed=np.zeros(3, dtype=bool))
        torques = agv_inverse_dynamics(self.agv, motion, b_ddot, out.force)  # type: ignore[arg-type]
        limited = dataclasses.replace(
            out, b_dot=b_dot, b_ddot=b_ddot, steer_angle=steer, steer_rate=steer_rate,
            steer_acceleration=steer_acc, drive_rate=drive_rate, drive_acceleration=drive_acc,
            drive_torque=torques.drive_torque, steer_torque=torques.steer_torque)
        return limited, False

    def commit(self, out: ChainOutputs, stamp_ns: int) -> None:
        """``out`` was published with stamp ``stamp_ns`` [ns]."""
        self.state = WheelState.of(out, stamp_ns)

    def start_at(self, b: FloatArray, steer_angle: FloatArray, stamp_ns: int) -> None:
        """Seed the last setpoint with a measured wheel state at rest.

        Parameters
        ----------
        b : ndarray, shape (3, 3)
            AGV positions (odometry), world [m].
        steer_angle : ndarray, shape (3,)
            Wheel headings (joint states), REP 103 [rad].
        stamp_ns : int
            Stamp of the seeded state, command time base [ns].
        """
        zero = np.zeros(3)
        self.state = WheelState(int(stamp_ns), np.array(steer_angle, dtype=float), zero, zero,
                                zero, np.array(b, dtype=float), np.zeros((3, 3)))

    @property
    def at_rest(self) -> bool:
        """True when the last published setpoint is at rest (or none was published)."""
        s = self.state
        if s is None:
            return True
        return bool(np.all(s.drive_rate == 0.0) and np.all(s.steer_rate == 0.0)
                    and np.all(s.drive_acceleration == 0.0))


# -- the controller's decisions, without ROS --------------------------------------------------

class State(enum.IntEnum):
    """Controller state; the values are those of ``agvpm_msgs/MotionBaseStatus``."""

    OK = 0
    LIMITED = 1
    REJECTED = 2
    STOPPED = 3
    FAULT = 4


class SetpointMode(enum.IntEnum):
    """Setpoint mode; the values are those of ``agvpm_msgs/AgvSetpoint.MODE_*``."""

    TRACK = 0
    HOLD = 1
    STOP = 2


@dataclasses.dataclass(frozen=True)
class Outcome:
    """What the controller publishes after one input.

    Attributes
    ----------
    sample : ChainOutputs or None
        Setpoints, torques and leg loads to publish (None: none).
    t : float
        Time of the sample, command time base [s].
    stamp_ns : int
        Its stamp [ns]: the command's for a sample made for the command just received
        (``from_command``), else ``round(t * 1e9)``. The limiter worked on these.
    from_command : bool
        The sample was made for the command just received.
    mode : SetpointMode
        Mode of the setpoints.
    status : bool
        Publish ``/platform/status`` now.
    """

    sample: ChainOutputs | None = None
    t: float = 0.0
    stamp_ns: int = 0
    from_command: bool = False
    mode: SetpointMode = SetpointMode.HOLD
    status: bool = False


_NOTHING = Outcome()
_STATUS = Outcome(status=True)


class Supervisor:
    """The controller node's decisions: validation, chain, limits, governor, limiter, status.

    The node feeds it messages as arrays and publishes the :class:`Outcome`; everything here
    is pure and deterministic given the inputs (wall-clock times are passed in).

    Parameters
    ----------
    config : SuiteConfig
        The suite configuration.
    tick_rate : float
        Rate of :meth:`tick` [Hz].

    Attributes
    ----------
    heading_seed : ndarray, shape (3,)
        Wheel headings (REP 103) [rad] assumed before the first command; the node sets it
        from the drivers' joint states. Read when the chain is made (first command).
    odometry_timeout : float
        Odometry older than this does not count as a measurement of where an AGV is [s]
        (the node sets it to its ``driver_timeout``).
    started : bool
        A setpoint was published (the base started).
    state, code, reason
        Current status (:class:`State`, machine code, sentence).
    received, rejected : int
        Commands received and refused since the start.
    last_stamp_ns : int or None
        Stamp of the last command that was not refused [ns]; the next must be later.
    """

    def __init__(self, config: SuiteConfig, tick_rate: float = 100.0) -> None:
        self.config = config
        self.tick_rate = float(tick_rate)
        self.governor = Governor(config.governor)
        self.limiter = SetpointLimiter(SetpointLimits.from_config(config), config.chain.agv)
        self.stepper: ChainStepper | None = None
        self.heading_seed: FloatArray = np.zeros(3)
        self.odometry_timeout = 0.5
        self.odom_b = np.zeros((3, 3))  # last measured AGV positions, world [m]
        self.odom_speed = np.zeros(3)  # and speeds [m/s]
        self.odom_wall = np.full(3, -np.inf)  # their arrival, monotonic wall time [s]
        self.heading_wall = np.full(3, -np.inf)  # arrival of the joint states [s]
        self.started = False
        self.state = State.OK
        self.code = ''
        self.reason = 'waiting for the first command'
        self.received = 0
        self.rejected = 0
        self.last_stamp_ns: int | None = None
        self.last_stamp_wall = -math.inf
        self.last_outputs: ChainOutputs | None = None
        self.last_command_wall = -math.inf
        self.last_tick_wall: float | None = None
        self.hold_ticks = 0
        self.log: list[tuple[str, str]] = []  # (level, text) for the node to log; drained

    # -- status -----------------------------------------------------------------------------
    def _set(self, state: State, code: str, reason: str) -> None:
        self.state, self.code, self.reason = state, code, reason

    def _refuse(self, code: str, reason: str) -> Outcome:
        self.rejected += 1
        if self.code != code:
            self.log.append(('warn', f'command refused ({code}): {reason}'))
        if not self.started:
            self._unstart()  # nothing published: the next command decides the start again
        self.governor.refuse()
        self._set(State.REJECTED, code, reason)
        return _STATUS

    def malformed(self, reason: str) -> Outcome:
        """A command message that could not be read: counted and refused (soft stop); it
        does not count as a command for the command timeout."""
        self.received += 1
        return self._refuse('malformed', reason)

    def internal_error(self, exc: BaseException) -> Outcome:
        """An unexpected error while handling an input: refuse (soft stop)."""
        return self._refuse('internal_error', repr(exc))

    def chain(self) -> ChainStepper:
        """The streaming chain, made at first use from :attr:`heading_seed`."""
        if self.stepper is None:
            self.stepper = self.config.chain_stepper(np.array(self.heading_seed, dtype=float))
        return self.stepper

    # -- the start --------------------------------------------------------------------------
    def _unstart(self) -> None:
        """Back to the state before any start decision (keeps a stop request)."""
        stop = self.governor.stop_requested
        self.governor = Governor(self.config.governor)
        self.governor.stop_requested = stop
        self.limiter.state = None
        self.stepper = None

    def _start(self, t: float, wall: float) -> tuple[str, str] | None:
        """Decide where the base starts, at the first command (time ``t`` [s], arrival at
        monotonic ``wall`` [s]); ``(code, reason)`` when it cannot start.

        No fresh odometry at all: as before (the first command's pose; a fresh start, the
        drivers home at their first setpoint -- or odometry not received yet, which the
        controller cannot tell apart: see the README's limits). Every AGV fresh (odometry and
        joint states) and at rest: HOLD at the pose measured from them
        (:func:`measured_pose`), the limiter seeded with the measured wheel state, one tick
        before ``t``. Otherwise refused:
        ``start_unknown`` (some AGVs measured, others not), ``start_moving``,
        ``start_pose`` (forward kinematics failed or inconsistent positions) or the code of
        the measured pose's own problem (:func:`assess` at rest there).
        """
        self._unstart()
        fresh = wall - self.odom_wall <= self.odometry_timeout
        if self.governor.stop_requested:
            return None  # the command is not executed, nothing starts
        if not fresh.any():
            return None
        fresh &= wall - self.heading_wall <= self.odometry_timeout
        if not fresh.all():
            return ('start_unknown', 'fresh odometry and joint states from AGV(s) '
                    f'{_legs(fresh) or "none"}, AGV(s) {_legs(~fresh)} not: where the base '
                    'stands is unknown')
        moving = self.odom_speed >= self.config.chain.agv.hold_speed
        if moving.any():
            return ('start_moving', f'AGV(s) {_legs(moving)} still moving '
                    f'({float(np.max(self.odom_speed)):.3f} m/s): waiting for them to stop')
        found = measured_pose(self.config.chain.mechanism, self.odom_b)
        if len(found) == 2:
            return found
        q, R, mismatch = found
        t0 = t - 1.0 / self.tick_rate
        self.governor.start_at(q, R, t0)
        rest = self.governor.executed
        assert rest is not None
        problem = check_command(self.config, rest, self.chain().heading)
        if problem is not None:
            self._unstart()
            return problem[0], f'the base stands at a pose that fails: {problem[1]}'
        b = self.odom_b.copy()
        b[:, 2] = 0.0
        self.limiter.start_at(b, self.heading_seed, round(t0 * 1e9))
        self.log.append(('info', 'starting from the measured pose: q = ('
                         + ', '.join(f'{v:.4f}' for v in q) + f') m, rotation '
                         f'{math.degrees(float(np.linalg.norm(matrix_to_rotvec(R)))):.2f} '
                         f'deg (AGVs matched within {mismatch:.1e} m)'))
        return None

    def _start_problem(self, out: ChainOutputs) -> tuple[str, str] | None:
        """The first setpoint ``out`` asks an AGV with fresh odometry to be more than
        :data:`START_TOLERANCE` from where it is: ``('start_position', reason)``."""
        fresh = self.last_command_wall - self.odom_wall <= self.odometry_timeout
        if not fresh.any():
            return None
        gap = np.where(fresh, np.linalg.norm((out.b - self.odom_b)[:, :2], axis=-1), 0.0)
        far = gap > START_TOLERANCE
        if far.any():
            return ('start_position', f'the first setpoint of AGV(s) {_legs(far)} is '
                    f'{float(np.max(gap)):.3f} m from its measured position (more than '
                    f'{START_TOLERANCE:g} m)')
        return None

    # -- inputs -----------------------------------------------------------------------------
    def odometry(self, k: int, position: FloatArray, velocity: FloatArray, wall: float) -> None:
        """Odometry of AGV ``k`` (0..2) arrived at monotonic wall time ``wall`` [s].

        Parameters
        ----------
        k : int
            AGV index (0-based).
        position : ndarray, shape (3,)
            Its reference point, world [m].
        velocity : ndarray, shape (3,)
            Its velocity, world [m/s] (the horizontal part counts).
        wall : float
            Arrival time [s].
        """
        p, v = np.asarray(position, dtype=float), np.asarray(velocity, dtype=float)
        if np.isfinite(p).all() and np.isfinite(v).all():
            self.odom_b[k] = p
            self.odom_speed[k] = math.hypot(float(v[0]), float(v[1]))
            self.odom_wall[k] = wall

    def joint_state(self, k: int, steer_angle: float, wall: float) -> None:
        """Wheel heading of AGV ``k`` (0..2), REP 103 [rad], arrived at ``wall`` [s]: seeds
        :attr:`heading_seed` (a non-finite value is ignored)."""
        if math.isfinite(steer_angle):
            self.heading_seed[k] = float(steer_angle)
            self.heading_wall[k] = wall


    def command(self, stamp_ns: int, q: FloatArray, quat: FloatArray, vectors: FloatArray,
                motion: Callable[[FloatArray], PlatformMotion], wall: float,
                clock_ns: int | None = None) -> Outcome:
        """A platform command (or pose) arrived at wall time ``wall`` [s].

        Parameters
        ----------
        stamp_ns : int
            Its stamp [ns].
        q, quat, vectors
            Its raw content, see :func:`agvpm_bringup.governor.validate_command`.
        motion : callable
            Unit quaternion (4,) -> the command as a :class:`PlatformMotion` (called only
            for a valid command).
        wall : float
            Monotonic wall time of the arrival [s] (command timeout).
        clock_ns : int, optional
            The controller's clock (ROS time) at the arrival [ns]; a stamp more than
            ``controller.max_stamp_lead`` ahead of it is refused (``stamp_in_future``).
        """
        self.received += 1
        self.last_command_wall = wall
        problem = validate_command(stamp_ns, self.last_stamp_ns, q, quat, vectors,
                                   self.config.governor.quaternion_tolerance)
        gov = self.config.governor
        if problem is None and clock_ns is not None and \
                stamp_ns > clock_ns + gov.max_stamp_lead * 1e9:
            problem = ('stamp_in_future',
                       f'command stamp {(stamp_ns - clock_ns) * 1e-9:.3f} s ahead of the '
                       f'controller clock (more than {gov.max_stamp_lead:g} s)')
        silence = wall - self.last_stamp_wall
        if problem is None and self.last_stamp_ns is not None and \
                silence < gov.command_timeout:
            # a live stream's clock may not run ahead of the wall clock by more than the
            # timeout (a stamp jump; otherwise it would become the reference of the stamp
            # check); after a silence a stream may start again with any offset
            ahead = (stamp_ns - self.last_stamp_ns) * 1e-9 - silence
            if ahead > gov.command_timeout:
                problem = ('stamp_gap',
                           f'command stamp {(stamp_ns - self.last_stamp_ns) * 1e-9:.3f} s '
                           f'after the last accepted one, {ahead:.3f} s more than the time '
                           f'elapsed (limit {gov.command_timeout:g} s)')
        if problem is not None:
            return self._refuse(*problem)
        rejected = self.rejected
        outcome = self._execute(motion(normalize_quat(quat)), stamp_ns)
        if self.rejected == rejected:
            # a refused command's stamp does not count: one far-future stamp must not make
            # every later command of the stream "not increasing"
            self.last_stamp_ns = stamp_ns
            self.last_stamp_wall = wall
        return outcome

    def _execute(self, cmd: PlatformMotion, stamp_ns: int) -> Outcome:
        if not self.started:
            problem = self._start(cmd.t, self.last_command_wall)
            if problem is not None:
                return self._refuse(*problem)
        gov = self.governor
        problem = gov.gap_problem(cmd)
        if problem is not None:
            return self._refuse(*problem)
        motion = gov.on_command(cmd)
        last = self.limiter.state
        if motion is not None and last is not None and stamp_ns <= last.stamp_ns:
            gov.discard()  # not after the last setpoint published (a held one): skipped
            motion = None
        if motion is None:
            # stop requested, still braking, or older than the executed motion: the
            # command is noted but not executed
            if gov.stop_requested:
                self._set(State.STOPPED, 'stop_requested',
                          'stop requested: commands are ignored until /platform/resume')
            elif gov.mode == Mode.HOLD and (gov.stale(cmd) or last is not None
                                             and stamp_ns <= last.stamp_ns):
                assert gov.executed is not None
                self._set(State.STOPPED if self.state == State.STOPPED else State.LIMITED,
                          'stale_command',
                          f'holding: commands stamped before the held motion '
                          f'({gov.executed.t:.3f} s) are skipped')
            return _STATUS
        track = motion is cmd  # else a blend (or the rest sample that starts one)
        if not track:
            problem = check_command(self.config, cmd, self.chain().heading)
            if problem is not None:
                return self._refuse(*problem)
        trial = self.chain().copy()
        out = solve(trial, motion, self.config.workspace)
        problem = assess(out, self.config, actuators=track)
        if problem is None and track:
            problem = self.limiter.problem(out, stamp_ns)
            if problem is not None and gov.mode == Mode.BLEND:
                # the converged blend's switch to TRACK would make the setpoints jump: the
                # blend goes on
                motion = gov.fallback()
                assert motion is not None
                track = False
                trial = self.chain().copy()
                out = solve(trial, motion, self.config.workspace)
                problem = assess(out, self.config, actuators=False)
        if problem is not None:
            return self._refuse(*problem)
        published, _ = (out, True) if track else self.limiter.limit(out, stamp_ns)
        if published is not out and not published.all_finite():  # (assess checked out)
            return self._refuse('non_finite_result', 'a limited setpoint was not finite')
        if not self.started:
            problem = self._start_problem(published)
            if problem is not None:
                return self._refuse(*problem)
        self.stepper = trial
        gov.accepted(motion)
        self._published(published, stamp_ns)
        if gov.mode == Mode.BLEND:
            self._set(State.LIMITED, 'blending', 'blending back into the command stream')
        else:
            warn = out.warning(self.config)
            self._set(State.OK, '', '') if warn is None else self._set(State.LIMITED, *warn)
        return Outcome(published, motion.t, stamp_ns, True, SetpointMode.TRACK, True)

    def _published(self, out: ChainOutputs, stamp_ns: int) -> None:
        self.limiter.commit(out, stamp_ns)
        self.last_outputs = out
        self.started = True

    def stop(self) -> None:
        """``/platform/stop``: soft stop, commands ignored until :meth:`resume`."""
        self.governor.request_stop()
        self._set(State.STOPPED, 'stop_requested',
                  'stop requested: soft stop, commands ignored until /platform/resume')

    def resume(self) -> None:
        """``/platform/resume``: the next command starts a blend from where the base is."""
        self.governor.resume()
        if self.state == State.STOPPED:
            self._set(State.STOPPED, 'resume_requested',
                      'resumed: the next command starts a blend from where the base is')

    def tick(self, wall: float) -> Outcome:
        """The periodic tick at monotonic wall time ``wall`` [s]: timeout, brake, hold."""
        p = self.config.governor
        period = 1.0 / self.tick_rate
        elapsed = period if self.last_tick_wall is None else wall - self.last_tick_wall
        self.last_tick_wall = wall
        # A tick that runs late (the process was starved) may find commands still queued
        # behind it: it does not judge the silence; the next, timely tick does.
        late = elapsed > max(3.0 * period, 0.5 * p.command_timeout)
        dt = min(elapsed, 0.1)  # the governor's time step [s]
        if not dt > 0.0:
            return _NOTHING
        gov = self.governor
        if (gov.mode in (Mode.TRACK, Mode.BLEND) and not late
                and wall - self.last_command_wall > p.command_timeout):
            gov.timeout()
            self._set(State.STOPPED, 'command_timeout',
                      f'no command for {p.command_timeout:g} s: soft stop')
            self.log.append(('warn', 'command timeout: soft stop'))
        if gov.mode == Mode.BRAKE:
            motion = gov.brake_step(dt)
        elif gov.mode == Mode.HOLD:
            motion = gov.hold_step(dt, settled=self.limiter.at_rest)
            self.hold_ticks += 1
            if (motion is not None and self.limiter.at_rest
                    and self.hold_ticks % max(1, round(self.tick_rate / 10.0)) != 0):
                gov.accepted(motion)  # at rest: keep the time, publish at 10 Hz only
                return _NOTHING
        else:
            return _NOTHING
        if motion is None:
            return _NOTHING
        trial = self.chain().copy()
        out = solve(trial, motion, self.config.workspace)
        if assess(out, self.config, actuators=False) is not None:
            frozen = gov.freeze(motion.t)
            if frozen is None:
                return _NOTHING
            motion = frozen
            trial = self.chain().copy()
            out = solve(trial, motion, self.config.workspace)
            problem = assess(out, self.config, actuators=False)
            if problem is not None:
                # still the least bad thing to command: rest at a pose executed before
                self.log.append(('error', f'holding at a pose that now fails: {problem[1]}'))
        stamp_ns = round(motion.t * 1e9)
        if self.limiter.state is not None and stamp_ns <= self.limiter.state.stamp_ns:
            return _NOTHING  # less than 1 ns after the last setpoint: nothing to publish
        published, _ = self.limiter.limit(out, stamp_ns)
        if not published.all_finite():
            self.log.append(('error', 'internal: non-finite hold/brake sample withheld'))
            return _NOTHING
        self.stepper = trial
        gov.accepted(motion)
        self._published(published, stamp_ns)
        mode = SetpointMode.STOP if self.state == State.STOPPED else SetpointMode.HOLD
        return Outcome(published, motion.t, stamp_ns, False, mode, True)
