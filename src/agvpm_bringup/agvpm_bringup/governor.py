"""What the motion-base controller executes: command validation, soft stop and blending.

Pure numpy (no ROS). The controller node feeds every platform command and a periodic tick
to a :class:`Governor`; the governor proposes the platform motion that goes through the
library chain, and commits it only when the controller reports it executed
(:meth:`Governor.accepted`), so a motion the chain refuses leaves no trace:

* ``TRACK`` -- the command itself, unchanged (the published setpoints then equal the
  library's result for that command exactly);
* ``BRAKE`` -- after a refused command, a command timeout or a stop request: the last
  executed platform motion, brought to rest with a jerk-limited deceleration
  (:func:`stop_substep`: the deceleration ramps up at ``stop_jerk`` to ``stop_deceleration``
  and back down to zero exactly as the velocity reaches zero), in three channels: the
  horizontal translation keeps its direction of travel, the vertical translation and the
  rotation (``stop_angular_jerk``, ``stop_angular_deceleration``) stop on their own. (One
  channel for all of the translation would keep the 3-D path, but carry a slow vertical
  motion as far as the fast horizontal one takes to stop, out of the workspace, which is
  narrow vertically and unbounded horizontally.) The acceleration is continuous, so the AGV
  setpoints have no acceleration step at the start or the end of a brake;
* ``HOLD`` -- at rest after braking, holding the last pose (also the start of a controller
  that finds the AGVs standing somewhere, at the pose measured from them:
  :meth:`Governor.start_at`);
* ``BLEND`` -- back from HOLD into the command stream (also the start when the first command
  is already moving): cascaded position -> velocity -> acceleration -> jerk loops pull the
  executed motion onto the command, with the command's velocity, acceleration and jerk as
  feed-forward. Linearised it is a critically damped third-order filter (triple pole at
  ``-blend_frequency``); the relative speed, the correction acceleration and the correction
  jerk are clipped (``blend_max_speed``, ``blend_max_acceleration``, ``blend_max_jerk`` and
  their angular twins), the relative speed in two channels as the brake's: horizontal and
  vertical (a large horizontal offset must not leave a small vertical one to shrink at a
  crawl while the command's own climb carries the platform out of reach).
  When pose, twist and acceleration agree with the command within
  tolerances the governor proposes the command itself (-> ``TRACK``); the controller takes
  it only if its AGV setpoints follow the last ones within the setpoint limits (see
  :class:`agvpm_bringup.safety.SetpointLimiter`), else it takes the blend sample
  (:meth:`Governor.fallback`) and the blend goes on. There is no jump in pose, velocity or
  acceleration at either switch.

Time: every proposed motion is later than the last executed one. ``TRACK`` and ``BLEND``
motions carry the command's time, ``BRAKE`` advances the last executed time by the
controller's tick; the resulting time base is the command stream's. ``HOLD`` advances it by
the tick only while the AGV setpoints are still settling, then by 1 us per held sample: at
rest nothing changes, and a new command stream (stamped a little before it is sent, or by
a slower clock) must not find the base's clock ahead of it.

All states are in the world frame: q [m], R platform_to_world, v = q_dot [m/s],
w = omega [rad/s], a = q_ddot [m/s^2], alpha = omega_dot [rad/s^2], jerk = q_dddot [m/s^3],
angular_jerk = omega_ddot [rad/s^3].
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np
from numpy.typing import NDArray

from agvpm_kinematics.rotation import matrix_to_rotvec, rotvec_to_matrix

FloatArray = NDArray[np.float64]

#: Largest magnitude of any number in a command (SI units); beyond it a command is refused
#: before any math (nothing of a 1 m mechanism is meaningful at 1e6 m, m/s, rad/s ...).
MAX_MAGNITUDE = 1e6
#: Largest integration step of the blend [s]: its fastest loop (3 blend_frequency, 18 /s
#: by default) moves by at most 0.2 of its error per step, and each step integrates its
#: constant jerk exactly.
BLEND_STEP = 0.01


@dataclasses.dataclass(frozen=True)
class GovernorParams:
    """Limits of the controller's own motion decisions (section ``controller``).

    Parameters
    ----------
    command_timeout : float
        Without a command for this long the base is brought to a soft stop; also the
        largest stamp step between two executed commands [s].
    quaternion_tolerance : float
        A command quaternion whose norm differs from 1 by more is refused; within it the
        quaternion is normalised [1].
    max_stamp_lead : float
        A command stamped more than this ahead of the controller's clock (ROS time) is
        refused: one stamp from the future would otherwise make every later command look
        old [s].
    stop_deceleration : float
        Linear deceleration of the platform mass centre in a soft stop [m/s^2].
    stop_angular_deceleration : float
        Angular deceleration of the platform in a soft stop [rad/s^2].
    stop_jerk : float
        Rate of change of the linear acceleration in a soft stop [m/s^3].
    stop_angular_jerk : float
        Rate of change of the angular acceleration in a soft stop [rad/s^3].
    blend_frequency : float
        Triple pole of the linearised blend back into the command [rad/s].
    blend_max_speed : float
        Largest velocity of the blend relative to the command's, in each of two channels:
        horizontal (as a vector) and vertical [m/s].
    blend_max_angular_speed : float
        Largest angular velocity of the blend relative to the command's [rad/s].
    blend_max_acceleration : float
        Largest correction acceleration of the blend, on top of the command's [m/s^2].
    blend_max_angular_acceleration : float
        Largest correction angular acceleration of the blend [rad/s^2].
    blend_max_jerk : float
        Largest correction jerk of the blend, on top of the command's [m/s^3].
    blend_max_angular_jerk : float
        Largest correction angular jerk of the blend [rad/s^3].
    blend_position_tolerance : float
        The blend ends when the position error is below this [m] ...
    blend_rotation_tolerance : float
        ... the rotation error below this [rad] ...
    blend_velocity_tolerance : float
        ... the linear [m/s] and angular [rad/s] velocity errors below this ...
    blend_acceleration_tolerance : float
        ... and the linear [m/s^2] and angular [rad/s^2] acceleration errors below this.
    max_step : float
        Integration step of the brake; longer intervals are split [s]. (The blend, whose
        loops are slower, integrates in steps of at most :data:`BLEND_STEP`.)
    max_agv_jerk : float
        Largest rate of change of an AGV's rolling acceleration in its setpoints,
        wheel_radius * d(drive_acceleration)/dt [m/s^3] (the final setpoint limiter of
        :mod:`agvpm_bringup.safety`; the other setpoint limits are those of ``agv_limits``).
    """

    command_timeout: float = 0.25
    quaternion_tolerance: float = 1e-3
    max_stamp_lead: float = 2.0
    stop_deceleration: float = 0.5
    stop_angular_deceleration: float = 2.0
    stop_jerk: float = 20.0
    stop_angular_jerk: float = 80.0
    blend_frequency: float = 6.0
    blend_max_speed: float = 0.2
    blend_max_angular_speed: float = 0.5
    blend_max_acceleration: float = 1.0
    blend_max_angular_acceleration: float = 4.0
    blend_max_jerk: float = 10.0
    blend_max_angular_jerk: float = 40.0
    blend_position_tolerance: float = 2e-4
    blend_rotation_tolerance: float = 2e-4
    blend_velocity_tolerance: float = 2e-3
    blend_acceleration_tolerance: float = 0.02
    max_step: float = 0.002
    max_agv_jerk: float = 100.0

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = float(getattr(self, field.name))
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'controller.{field.name} must be a finite number > 0, '
                                 f'got {getattr(self, field.name)!r}')
            object.__setattr__(self, field.name, value)

    @classmethod
    def from_dict(cls, values: dict[str, object]) -> GovernorParams:
        """Build from field name -> value; unknown names raise ``ValueError``."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f'unknown controller parameter(s) {unknown}; known: {sorted(known)}')
        return cls(**values)  # type: ignore[arg-type]


_ZERO = np.zeros(3)
_ZERO.flags.writeable = False
_HORIZONTAL = np.array([1.0, 1.0, 0.0])
_VERTICAL = np.array([0.0, 0.0, 1.0])


@dataclasses.dataclass(frozen=True)
class PlatformMotion:
    """One sample of platform motion, world frame.

    Attributes
    ----------
    t : float
        Time [s] (command stamp time base).
    q : ndarray, shape (3,)
        Mass-centre position [m].
    R : ndarray, shape (3, 3)
        platform_to_world rotation.
    v, w : ndarray, shape (3,)
        q_dot [m/s] and omega [rad/s].
    a, alpha : ndarray, shape (3,)
        q_ddot [m/s^2] and omega_dot [rad/s^2].
    jerk, angular_jerk : ndarray, shape (3,) or None
        q_dddot [m/s^3] and omega_ddot [rad/s^3] when known.
    """

    t: float
    q: FloatArray
    R: FloatArray
    v: FloatArray
    w: FloatArray
    a: FloatArray
    alpha: FloatArray
    jerk: FloatArray | None = None
    angular_jerk: FloatArray | None = None

    def at_rest(self, t: float | None = None) -> PlatformMotion:
        """The same pose with zero rates, at time ``t`` [s] (default: the same time)."""
        return PlatformMotion(self.t if t is None else float(t), self.q, self.R, _ZERO, _ZERO,
                              _ZERO, _ZERO, _ZERO, _ZERO)

    def is_rest(self) -> bool:
        """True when every rate is exactly zero."""
        return not (self.v.any() or self.w.any() or self.a.any() or self.alpha.any()
                    or (self.jerk is not None and self.jerk.any())
                    or (self.angular_jerk is not None and self.angular_jerk.any()))


class Mode(enum.Enum):
    """What the governor executes (see module docstring)."""

    IDLE = 'idle'      # no command executed yet
    TRACK = 'track'
    BRAKE = 'brake'
    HOLD = 'hold'
    BLEND = 'blend'


def validate_command(
    stamp_ns: int,
    last_stamp_ns: int | None,
    q: FloatArray,
    quat: FloatArray,
    vectors: FloatArray,
    quaternion_tolerance: float,
) -> tuple[str, str] | None:
    """Check a command before any math; return ``(code, reason)`` or None when acceptable.

    Parameters
    ----------
    stamp_ns : int
        Command stamp [ns].
    last_stamp_ns : int or None
        Stamp of the previous accepted command [ns].
    q : ndarray, shape (3,)
        Position, world [m].
    quat : ndarray, shape (4,)
        Orientation (x, y, z, w).
    vectors : ndarray, shape (k, 3)
        Every other vector of the command (twist, acceleration, jerk), world, SI.
    quaternion_tolerance : float
        Allowed | |quat| - 1 |.

    Returns
    -------
    (str, str) or None
        Codes ``non_finite``, ``out_of_range`` (a magnitude above :data:`MAX_MAGNITUDE`),
        ``bad_quaternion``, ``stamp_not_increasing``.
    """
    # on Python floats: for one command numpy's per-call cost would dominate
    position = np.ravel(q).tolist()
    others = np.ravel(vectors).tolist()
    quat_f = np.ravel(quat).tolist()
    if not all(map(math.isfinite, position + others + quat_f)):
        return 'non_finite', 'command holds a NaN or infinite value'
    biggest = max(map(abs, position + others))
    if biggest > MAX_MAGNITUDE:
        return ('out_of_range',
                f'command holds the value {biggest:.3g}, beyond {MAX_MAGNITUDE:g} in magnitude')
    norm = math.sqrt(sum(x * x for x in quat_f))
    if abs(norm - 1.0) > quaternion_tolerance:
        return ('bad_quaternion',
                f'orientation quaternion has norm {norm:.6g}, not 1 '
                f'(tolerance {quaternion_tolerance:g})')
    if last_stamp_ns is not None and stamp_ns <= last_stamp_ns:
        what = 'repeats' if stamp_ns == last_stamp_ns else 'goes backwards from'
        return ('stamp_not_increasing',
                f'command stamp {stamp_ns * 1e-9:.6f} s {what} the last one '
                f'{last_stamp_ns * 1e-9:.6f} s')
    return None


def _norm(x: FloatArray) -> float:
    return math.sqrt(float(x @ x))


def _clip_norm(x: FloatArray, limit: float) -> FloatArray:
    n = _norm(x)
    return x * (limit / n) if n > limit else x


def _clip_channels(x: FloatArray, limit: float) -> FloatArray:
    """``x`` (world frame) clipped to ``limit`` in two channels, as the brake's: the
    horizontal part as a vector, the vertical on its own. (One clip for all three would let
    a large horizontal offset take the whole budget, and a small vertical one would then
    shrink at a crawl while the command's own vertical motion carries the platform out of
    the workspace, which is narrow vertically and unbounded horizontally.) Used for the
    blend's relative speed; its correction acceleration and jerk stay clipped as vectors
    (once the speed is saturated they are small, and the AGV limits are on their norm)."""
    h = math.hypot(float(x[0]), float(x[1]))
    z = float(x[2])
    if h <= limit and abs(z) <= limit:
        return x
    k = limit / h if h > limit else 1.0
    return np.array([x[0] * k, x[1] * k, max(-limit, min(limit, z))])


def stop_substep(v: FloatArray, a: FloatArray, deceleration: float, jerk: float, h: float
                 ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """One step of the jerk-limited stop of one channel (translation or rotation).

    Along the velocity direction u the deceleration d = -a.u follows
    ``min(deceleration, sqrt(2 jerk |v|))`` at a rate of at most ``jerk``: it ramps up,
    holds, and from the switching curve ``|v| = d^2 / (2 jerk)`` on (met exactly within a
    step) ramps down linearly so that speed and acceleration reach zero together; the last
    ramp's jerk is ``d^2 / (2 |v|)``, which is ``jerk`` -- unless the channel starts already
    decelerating harder than that so close to rest, when the jerk limit would reverse it:
    it then stops without reversing, with that larger jerk. An acceleration across u is
    ramped out at ``jerk``. A channel at rest with an acceleration starts along that
    acceleration. Below ``|v| <= jerk h^2`` and ``|a| <= jerk h`` it snaps to rest (a step
    no larger than one jerk-limited step).

    Parameters
    ----------
    v, a : ndarray, shape (3,)
        Velocity [m/s or rad/s] and acceleration [m/s^2 or rad/s^2], world.
    deceleration : float
        Largest deceleration along the path [m/s^2 or rad/s^2].
    jerk : float
        Largest rate of change of the acceleration [m/s^3 or rad/s^3].
    h : float
        Step [s].

    Returns
    -------
    displacement, v_new, a_new, j : ndarray, shape (3,)
        Displacement over the step [m] (or rotation vector [rad], exact for a fixed
        direction), velocity and acceleration at its end, and the jerk applied at its end.
    """
    s = _norm(v)
    na = _norm(a)
    if s <= jerk * h * h and na <= jerk * h:
        return v * (0.5 * h), _ZERO, _ZERO, _ZERO
    u = v / s if s > 0.0 else a / na
    a_par = float(a @ u)
    a_perp = a - a_par * u
    n_perp = _norm(a_perp)
    d = -a_par  # current deceleration along u
    ds, s_new, a_par_new, j_par, finish = _along(s, d, deceleration, jerk, h)
    j_perp = -a_perp * min(jerk / n_perp, 1.0 / h) if n_perp > 0.0 else _ZERO
    displacement = u * ds + 0.5 * a_perp * h * h + j_perp * (h ** 3 / 6.0)
    v_new = u * s_new + a_perp * h + 0.5 * j_perp * h * h
    a_new = u * a_par_new + a_perp + j_perp * h
    if finish and n_perp <= jerk * h:
        v_new, a_new, j_perp = v_new * 0.0, a_new * 0.0, _ZERO
    return displacement, v_new, a_new, u * j_par + j_perp


def _first_root(qa: float, qb: float, qc: float) -> float:
    """Smallest root >= 0 of qa x^2 + qb x + qc (numerically stable; -1 when none)."""
    if abs(qa) <= 1e-12 * abs(qb):
        return -qc / qb if qb != 0.0 else -1.0
    disc = qb * qb - 4.0 * qa * qc
    if disc < 0.0:
        return -1.0
    q = -0.5 * (qb + math.copysign(math.sqrt(disc), qb))
    roots = [r for r in (q / qa, qc / q if q != 0.0 else -1.0) if r >= 0.0]
    return min(roots, default=-1.0)


def _ramp_out(s: float, d: float, h: float) -> tuple[float, float, float, float, bool]:
    """The final ramp from speed s > 0 and deceleration d > 0 to rest (jerk d^2 / (2 s)):
    (distance, speed, along-acceleration, jerk) after h, and whether rest is reached."""
    j = d * d / (2.0 * s)
    ramp = 2.0 * s / d
    if ramp <= h:
        return d * ramp * ramp / 6.0, 0.0, 0.0, 0.0, True
    return (s * h - 0.5 * d * h * h + j * h ** 3 / 6.0, s - d * h + 0.5 * j * h * h,
            -d + j * h, j, False)


def _along(s: float, d: float, deceleration: float, jerk: float, h: float
           ) -> tuple[float, float, float, float, bool]:
    """The stop along the direction of travel over h (see :func:`stop_substep`).

    Returns distance, speed, along-acceleration and jerk at the end, and whether at rest.
    """
    if d > 0.0 and s > 0.0 and s <= d * d / (2.0 * jerk):
        return _ramp_out(s, d, h)
    target = min(deceleration, math.sqrt(2.0 * jerk * s))
    j = min(jerk, max(-jerk, (d - target) / h))  # d moves toward the target
    rate = -j  # d(d)/dt over this step
    if d > 0.0 or rate > 0.0:
        # meet the switching curve s = d^2 / (2 jerk) within this step exactly, then ramp
        # out: s - d tau - rate tau^2 / 2 = (d + rate tau)^2 / (2 jerk)
        tau = _first_root(rate * (jerk + rate) / (2.0 * jerk), d * (jerk + rate) / jerk,
                          d * d / (2.0 * jerk) - s)
        if 0.0 <= tau < h:
            s_mid = s - d * tau - 0.5 * rate * tau * tau
            d_mid = d + rate * tau
            if s_mid > 0.0 and d_mid > 0.0:
                dist, s_end, a_end, j_end, rest = _ramp_out(s_mid, d_mid, h - tau)
                return (s * tau - 0.5 * d * tau * tau - rate * tau ** 3 / 6.0 + dist, s_end,
                        a_end, j_end, rest)
    return (s * h - 0.5 * d * h * h + j * h ** 3 / 6.0, s - d * h + 0.5 * j * h * h,
            -d + j * h, j, False)


class Governor:
    """State machine choosing the executed platform motion (see module docstring).

    Protocol: :meth:`on_command`, :meth:`brake_step`, :meth:`hold_step` and :meth:`freeze`
    propose a motion (or None); the controller runs it through the chain and calls
    :meth:`accepted` when it executed it, or :meth:`refuse` when it did not.
    """

    def __init__(self, params: GovernorParams) -> None:
        self.params = params
        self.mode = Mode.IDLE
        self.executed: PlatformMotion | None = None  # last motion sent to the chain
        self.stop_requested = False
        self._proposed: PlatformMotion | None = None
        self._next_mode = Mode.IDLE
        self._blend_sample: PlatformMotion | None = None

    def _propose(self, motion: PlatformMotion, mode: Mode) -> PlatformMotion:
        self._proposed, self._next_mode = motion, mode
        return motion

    def start_at(self, q: FloatArray, R: FloatArray, t: float) -> None:
        """Start HOLDing at rest at a measured pose, before any command was executed.

        For a controller started while the AGVs already stand somewhere (a restart): the
        pose is the forward kinematics of their measured positions (see
        :meth:`agvpm_bringup.safety.Supervisor.odometry`). The governor is then as after a
        soft stop there: the next command later than ``t`` starts a BLEND from this pose.

        Parameters
        ----------
        q : ndarray, shape (3,)
            Platform mass centre, world [m].
        R : ndarray, shape (3, 3)
            platform_to_world rotation.
        t : float
            Time of the held pose, command time base [s]: earlier than the next command.

        Raises
        ------
        RuntimeError
            When a motion was executed already (the governor knows the pose itself).
        """
        if self.mode != Mode.IDLE:
            raise RuntimeError(f'start_at: the governor is in mode {self.mode.value}, '
                               'not idle')
        self.executed = PlatformMotion(float(t), np.array(q, dtype=float),
                                       np.array(R, dtype=float), _ZERO, _ZERO, _ZERO, _ZERO,
                                       _ZERO, _ZERO)
        self.mode = Mode.HOLD
        self._proposed = self._blend_sample = None

    # -- commands -------------------------------------------------------------------------
    def gap_problem(self, cmd: PlatformMotion) -> tuple[str, str] | None:
        """``('stamp_gap', reason)`` when a tracked stream skips more than command_timeout.

        A stamp step that long says the stream is discontinuous (its motion in between is
        unknown); the base brakes and blends back into it.
        """
        if self.mode in (Mode.TRACK, Mode.BLEND) and self.executed is not None:
            gap = cmd.t - self.executed.t
            if gap > self.params.command_timeout:
                return ('stamp_gap', f'command stamp {gap:.3f} s after the last executed one '
                        f'(more than {self.params.command_timeout:g} s)')
        return None

    def stale(self, cmd: PlatformMotion) -> bool:
        """True when ``cmd`` is not later than the executed motion (it is skipped)."""
        return self.executed is not None and cmd.t <= self.executed.t

    def on_command(self, cmd: PlatformMotion) -> PlatformMotion | None:
        """A valid command arrived; propose the motion to execute now, or None to skip.

        None means: a stop is requested (the command is not executed), the base is still
        braking to rest (the blend starts from rest, so the platform never reverses
        abruptly), or the command is not later than the executed motion.
        """
        p = self.params
        if self.stop_requested or self.mode == Mode.BRAKE:
            return None
        if self.mode == Mode.IDLE:
            settled = (_norm(cmd.v) <= p.blend_velocity_tolerance
                       and _norm(cmd.w) <= p.blend_velocity_tolerance
                       and _norm(cmd.a) <= p.blend_acceleration_tolerance
                       and _norm(cmd.alpha) <= p.blend_acceleration_tolerance)
            if settled:
                return self._propose(cmd, Mode.TRACK)
            # the stream is already moving: start at rest on its pose and blend into it
            return self._propose(cmd.at_rest(), Mode.BLEND)
        assert self.executed is not None
        if cmd.t <= self.executed.t:
            return None
        if self.mode == Mode.TRACK:
            return self._propose(cmd, Mode.TRACK)
        if self.mode == Mode.HOLD:
            return self._propose(self.executed.at_rest(cmd.t), Mode.BLEND)
        motion, converged = self._blend_to(cmd)
        self._blend_sample = motion
        if converged:
            return self._propose(cmd, Mode.TRACK)
        return self._propose(motion, Mode.BLEND)

    def fallback(self) -> PlatformMotion | None:
        """The blend sample instead of a proposed switch to TRACK (see module docstring)."""
        if self.mode != Mode.BLEND or self._blend_sample is None:
            return None
        return self._propose(self._blend_sample, Mode.BLEND)

    def accepted(self, motion: PlatformMotion) -> None:
        """The chain executed ``motion`` (it passed every limit)."""
        self.executed = motion
        if motion is self._proposed:
            self.mode = self._next_mode
        self._proposed = self._blend_sample = None

    def discard(self) -> None:
        """Forget the proposed motion (not executed, no mode change)."""
        self._proposed = self._blend_sample = None

    def refuse(self) -> None:
        """The last command (or the motion made from it) was refused: brake."""
        self._proposed = self._blend_sample = None
        if self.mode in (Mode.TRACK, Mode.BLEND):
            self.mode = Mode.BRAKE

    def request_stop(self) -> None:
        """Soft stop requested: brake and ignore commands until :meth:`resume`."""
        self.stop_requested = True
        self.refuse()

    def resume(self) -> None:
        """Accept commands again; the next one starts a blend from where the base is."""
        self.stop_requested = False

    def timeout(self) -> None:
        """No command for ``command_timeout``: brake."""
        self.refuse()

    # -- braking and holding --------------------------------------------------------------
    def brake_step(self, dt: float) -> PlatformMotion | None:
        """Propose the soft stop advanced by ``dt`` [s]; None if not braking."""
        if self.mode != Mode.BRAKE or self.executed is None:
            return None
        p = self.params
        m = self.executed
        steps = max(1, math.ceil(dt / p.max_step - 1e-9))
        h = dt / steps
        q, R, w, alpha = m.q, m.R, m.w, m.alpha
        v_h, a_h = m.v * _HORIZONTAL, m.a * _HORIZONTAL
        v_z, a_z = m.v * _VERTICAL, m.a * _VERTICAL
        j_h = j_z = angular_jerk = _ZERO
        for _ in range(steps):
            dq_h, v_h, a_h, j_h = stop_substep(v_h, a_h, p.stop_deceleration, p.stop_jerk, h)
            dq_z, v_z, a_z, j_z = stop_substep(v_z, a_z, p.stop_deceleration, p.stop_jerk, h)
            dphi, w, alpha, angular_jerk = stop_substep(
                w, alpha, p.stop_angular_deceleration, p.stop_angular_jerk, h)
            q = q + dq_h + dq_z
            if dphi.any():
                R = rotvec_to_matrix(dphi) @ R
        motion = PlatformMotion(m.t + dt, q, R, v_h + v_z, w, a_h + a_z, alpha, j_h + j_z,
                                angular_jerk)
        if motion.is_rest():
            return self._propose(motion.at_rest(), Mode.HOLD)
        return self._propose(motion, Mode.BRAKE)

    #: time step of a held sample once the AGVs are at rest [s]
    HOLD_STEP = 1e-6

    def hold_step(self, dt: float, settled: bool = False) -> PlatformMotion | None:
        """Propose the held pose ``dt`` [s] later, or :attr:`HOLD_STEP` later when ``settled``
        (the AGV setpoints are at rest); None if not holding."""
        if self.mode != Mode.HOLD or self.executed is None:
            return None
        step = self.HOLD_STEP if settled else dt
        return self._propose(self.executed.at_rest(self.executed.t + step), Mode.HOLD)

    def freeze(self, t: float) -> PlatformMotion | None:
        """The braking path itself became infeasible: propose rest at the last executed
        pose at time ``t`` [s] (the AGV setpoint limiter then brings the AGVs to rest)."""
        if self.executed is None:
            return None
        return self._propose(self.executed.at_rest(max(t, self.executed.t)), Mode.HOLD)

    # -- blending -------------------------------------------------------------------------
    def _blend_to(self, cmd: PlatformMotion) -> tuple[PlatformMotion, bool]:
        """Integrate the blend from the executed motion to ``cmd.t``; (motion, converged)."""
        p = self.params
        m = self.executed
        assert m is not None
        total = cmd.t - m.t
        steps = max(1, math.ceil(total / min(BLEND_STEP, 0.6 / p.blend_frequency) - 1e-9))
        h = total / steps
        wb = p.blend_frequency
        k_pos, k_vel, k_acc = wb / 3.0, wb, 3.0 * wb  # triple pole at -wb (see docstring)
        j_c = _ZERO if cmd.jerk is None else cmd.jerk
        jw_c = _ZERO if cmd.angular_jerk is None else cmd.angular_jerk
        q, R, v, w, a, alpha = m.q, m.R, m.v, m.w, m.a, m.alpha
        jerk = angular_jerk = _ZERO
        # no rotation anywhere: skip the rotation algebra (the costly part of a step)
        still = not (w.any() or alpha.any() or cmd.w.any() or cmd.alpha.any()
                     or jw_c.any()) and np.array_equal(R, cmd.R)
        for k in range(steps):
            # the command extrapolated (back) to the start of this sub-step
            back = max((k - steps) * h, -p.command_timeout)
            q_c = cmd.q + back * (cmd.v + back * (0.5 * cmd.a + back * j_c / 6.0))
            v_c = cmd.v + back * (cmd.a + 0.5 * back * j_c)
            a_c = cmd.a + back * j_c
            # position -> velocity -> acceleration -> jerk, each correction clipped
            v_d = v_c + _clip_channels(k_pos * (q_c - q), p.blend_max_speed)
            a_d = a_c + _clip_norm(k_vel * (v_d - v), p.blend_max_acceleration)
            jerk = j_c + _clip_norm(k_acc * (a_d - a), p.blend_max_jerk)
            q = q + h * (v + h * (0.5 * a + h * jerk / 6.0))
            if still:
                v = v + h * (a + 0.5 * h * jerk)
                a = a + h * jerk
                continue
            R_c = rotvec_to_matrix(back * (cmd.w + 0.5 * back * cmd.alpha)) @ cmd.R
            w_c = cmd.w + back * cmd.alpha
            alpha_c = cmd.alpha + back * jw_c
            e_r = matrix_to_rotvec(R_c @ R.T)
            w_d = w_c + _clip_norm(k_pos * e_r, p.blend_max_angular_speed)
            alpha_d = alpha_c + _clip_norm(k_vel * (w_d - w), p.blend_max_angular_acceleration)
            angular_jerk = jw_c + _clip_norm(k_acc * (alpha_d - alpha),
                                             p.blend_max_angular_jerk)
            R = rotvec_to_matrix(h * (w + h * (0.5 * alpha + h * angular_jerk / 6.0))) @ R
            v = v + h * (a + 0.5 * h * jerk)
            w = w + h * (alpha + 0.5 * h * angular_jerk)
            a = a + h * jerk
            alpha = alpha + h * angular_jerk
        motion = PlatformMotion(cmd.t, q, R, v, w, a, alpha, jerk, angular_jerk)
        converged = (_norm(cmd.q - q) < p.blend_position_tolerance
                     and (still or _norm(matrix_to_rotvec(cmd.R @ R.T))
                          < p.blend_rotation_tolerance)
                     and _norm(cmd.v - v) < p.blend_velocity_tolerance
                     and _norm(cmd.w - w) < p.blend_velocity_tolerance
                     and _norm(cmd.a - a) < p.blend_acceleration_tolerance
                     and _norm(cmd.alpha - alpha) < p.blend_acceleration_tolerance)
        return motion, converged
