"""What the motion-base controller executes: command validation, soft stop and blending.

Pure numpy (no ROS). The controller node feeds every platform command and a periodic tick
to a :class:`Governor`; the governor decides which platform motion goes through the library
chain:

* ``TRACK`` -- the command itself, unchanged (the published setpoints then equal the
  library's result for that command exactly);
* ``BRAKE`` -- after a refused command, a command timeout or a stop request: the last
  executed platform motion, decelerated to rest at ``stop_deceleration`` [m/s^2] and
  ``stop_angular_deceleration`` [rad/s^2] along its own velocity (the platform keeps its
  path and comes to rest; a consistent platform motion means consistent AGV motions);
* ``HOLD`` -- at rest after braking, holding the last pose;
* ``BLEND`` -- back from HOLD/BRAKE into the command stream: a critically damped
  second-order filter (natural frequency ``blend_frequency``) pulls the executed motion onto
  the command, with the command's acceleration as feed-forward and the correction
  acceleration clipped, until pose and twist agree within tolerances; then ``TRACK``.
  There is no jump in pose or velocity at either switch.

All states are in the world frame: q [m], R platform_to_world, v = q_dot [m/s],
w = omega [rad/s], a = q_ddot [m/s^2], alpha = omega_dot [rad/s^2].
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np
from numpy.typing import NDArray

from agvpm_kinematics.rotation import matrix_to_rotvec, rotvec_to_matrix

FloatArray = NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class GovernorParams:
    """Limits of the controller's own motion decisions.

    Parameters
    ----------
    command_timeout : float
        Without a command for this long the base is brought to a soft stop [s].
    quaternion_tolerance : float
        A command quaternion whose norm differs from 1 by more is refused; within it the
        quaternion is normalised [1].
    stop_deceleration : float
        Linear deceleration of the platform mass centre in a soft stop [m/s^2].
    stop_angular_deceleration : float
        Angular deceleration of the platform in a soft stop [rad/s^2].
    blend_frequency : float
        Natural frequency of the critically damped blend back into the command [rad/s].
    blend_max_acceleration : float
        Largest correction acceleration of the blend, on top of the command's [m/s^2].
    blend_max_angular_acceleration : float
        Largest correction angular acceleration of the blend [rad/s^2].
    blend_position_tolerance : float
        The blend ends when the position error is below this [m] ...
    blend_rotation_tolerance : float
        ... the rotation error below this [rad] ...
    blend_velocity_tolerance : float
        ... and the linear [m/s] and angular [rad/s] velocity errors below this.
    max_step : float
        Largest time step the governor integrates in one go; longer gaps are split [s].
    """

    command_timeout: float = 0.25
    quaternion_tolerance: float = 1e-3
    stop_deceleration: float = 0.5
    stop_angular_deceleration: float = 2.0
    blend_frequency: float = 6.0
    blend_max_acceleration: float = 1.0
    blend_max_angular_acceleration: float = 4.0
    blend_position_tolerance: float = 2e-4
    blend_rotation_tolerance: float = 2e-4
    blend_velocity_tolerance: float = 2e-3
    max_step: float = 0.02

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

    def at_rest(self) -> PlatformMotion:
        """The same pose with zero velocity and acceleration."""
        z = np.zeros(3)
        return PlatformMotion(self.t, self.q, self.R, z, z, z, z, z, z)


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
        Every other vector of the command (twist, acceleration, jerk).
    quaternion_tolerance : float
        Allowed | |quat| - 1 |.
    """
    if not (np.isfinite(q).all() and np.isfinite(quat).all() and np.isfinite(vectors).all()):
        return 'non_finite', 'command holds a NaN or infinite value'
    norm = float(np.linalg.norm(quat))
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


def _clip_norm(x: FloatArray, limit: float) -> FloatArray:
    n = float(np.linalg.norm(x))
    return x * (limit / n) if n > limit else x


def _brake_vector(v: FloatArray, dec: float, dt: float) -> tuple[FloatArray, FloatArray]:
    """Velocity after braking for dt at deceleration dec, and the acceleration applied."""
    speed = float(np.linalg.norm(v))
    if speed <= dec * dt:
        return np.zeros(3), (-v / dt if dt > 0 else np.zeros(3))
    a = -dec * v / speed
    return v + a * dt, a


class Governor:
    """State machine choosing the executed platform motion (see module docstring)."""

    def __init__(self, params: GovernorParams) -> None:
        self.params = params
        self.mode = Mode.IDLE
        self.executed: PlatformMotion | None = None  # last motion sent to the chain
        self.stop_requested = False

    # -- commands -------------------------------------------------------------------------
    def on_command(self, cmd: PlatformMotion) -> PlatformMotion | None:
        """A valid command arrived; return the motion to execute now, or None to skip.

        None means: a stop is requested (the command is not executed), or the base is
        still braking to rest (the blend starts from rest, so the platform never reverses
        abruptly).
        """
        if self.stop_requested:
            return None
        if self.mode in (Mode.IDLE, Mode.TRACK):
            return cmd
        if self.mode == Mode.BRAKE:
            return None
        assert self.executed is not None
        if self.mode == Mode.HOLD:
            self.mode = Mode.BLEND
            self.executed = dataclasses.replace(self.executed.at_rest(), t=cmd.t)
            return self.executed
        return self._blend_to(cmd)

    def accepted(self, motion: PlatformMotion) -> None:
        """The chain executed ``motion`` (it passed every limit)."""
        self.executed = motion
        if self.mode == Mode.IDLE:
            self.mode = Mode.TRACK

    def refuse(self) -> None:
        """The last command (or the motion made from it) was refused: brake."""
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

    # -- braking --------------------------------------------------------------------------
    def brake_step(self, dt: float) -> PlatformMotion | None:
        """Advance the soft stop by ``dt`` [s]; the motion to execute, or None if not braking."""
        if self.mode != Mode.BRAKE or self.executed is None:
            return None
        m = self.executed
        v, a = _brake_vector(m.v, self.params.stop_deceleration, dt)
        w, alpha = _brake_vector(m.w, self.params.stop_angular_deceleration, dt)
        q = m.q + 0.5 * (m.v + v) * dt
        R = rotvec_to_matrix(0.5 * (m.w + w) * dt) @ m.R
        z = np.zeros(3)
        motion = PlatformMotion(m.t + dt, q, R, v, w, a, alpha, z, z)
        if not v.any() and not w.any():
            self.mode = Mode.HOLD
            motion = motion.at_rest()
        self.executed = motion
        return motion

    def freeze(self) -> PlatformMotion | None:
        """The braking path itself became infeasible: stop at the last executed pose."""
        if self.executed is None:
            return None
        self.mode = Mode.HOLD
        self.executed = self.executed.at_rest()
        return self.executed

    # -- blending -------------------------------------------------------------------------
    def _blend_to(self, cmd: PlatformMotion) -> PlatformMotion:
        p = self.params
        m = self.executed
        assert m is not None
        total = cmd.t - m.t
        if total <= 0.0:
            return m
        steps = max(1, math.ceil(total / p.max_step))
        dt = total / steps
        kp, kd = p.blend_frequency ** 2, 2.0 * p.blend_frequency
        q, R, v, w = m.q, m.R, m.v, m.w
        a = alpha = np.zeros(3)
        for k in range(steps):
            # the command extrapolated back to the start of this sub-step
            back = (k - steps) * dt
            e_q = cmd.q + cmd.v * back - q
            e_r = matrix_to_rotvec(rotvec_to_matrix(cmd.w * back) @ cmd.R @ R.T)
            a = cmd.a + _clip_norm(kp * e_q + kd * (cmd.v - v), p.blend_max_acceleration)
            alpha = cmd.alpha + _clip_norm(kp * e_r + kd * (cmd.w - w),
                                           p.blend_max_angular_acceleration)
            v_new, w_new = v + a * dt, w + alpha * dt
            q = q + 0.5 * (v + v_new) * dt
            R = rotvec_to_matrix(0.5 * (w + w_new) * dt) @ R
            v, w = v_new, w_new
        motion = PlatformMotion(cmd.t, q, R, v, w, a, alpha)
        if (np.linalg.norm(cmd.q - q) < p.blend_position_tolerance
                and np.linalg.norm(matrix_to_rotvec(cmd.R @ R.T)) < p.blend_rotation_tolerance
                and np.linalg.norm(cmd.v - v) < p.blend_velocity_tolerance
                and np.linalg.norm(cmd.w - w) < p.blend_velocity_tolerance):
            self.mode = Mode.TRACK
        return motion
