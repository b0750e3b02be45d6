"""The hardware seam of the AGV driver and a simulated synchro-drive AGV behind it.

:class:`AgvHardware` is the interface the driver node talks to. A real AGV plugs in by
subclassing it (see its docstring): :meth:`~AgvHardware.command` sends the steer and
drive setpoints over the serial/CAN link, :meth:`~AgvHardware.update` services the link
once per control period and returns the latest encoder reading, :meth:`~AgvHardware.stop`
commands a controlled stop. :class:`SimulatedAgv` implements the same interface with pure
numpy, stepped with an explicit ``dt``, so that the whole system runs without hardware.

One hardware object serves a batch of AGVs of shape S (``()`` for one, ``(3,)`` for the
three AGVs of the mechanism); every command and state array has shape S.
"""

from __future__ import annotations

import abc
import dataclasses
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .dynamics import _coefficients, agv_inverse_dynamics, drive_inertia, steer_inertia
from .kinematics import AgvMotion
from .params import AgvLimits, AgvParams

__all__ = ['AgvHardware', 'AgvState', 'SimulatedAgv']

FloatArray = NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class AgvState:
    """Measured state of a batch of AGVs, shape S.

    Attributes
    ----------
    time : float
        Time of the reading on the hardware clock [s].
    x, y : ndarray, shape S
        Position of the AGV reference point b_i, world [m].
    steer_angle : ndarray, shape S
        Wheel heading, REP 103, continuous [rad].
    steer_rate : ndarray, shape S
        Steer rate about +n3 [rad/s].
    drive_angle : ndarray, shape S
        theta, accumulated wheel spin angle [rad].
    drive_rate : ndarray, shape S
        theta_dot, wheel spin rate [rad/s].
    drive_torque : ndarray, shape S
        Drive effort tau_theta at the wheel axles, positive along +drive_rate [N m].
    steer_torque : ndarray, shape S
        Steer effort tau_psi at the steering axes, positive about +n3 [N m].
    stopped : bool
        True while a :meth:`AgvHardware.stop` (or the command watchdog) is in force.
    """

    time: float
    x: FloatArray
    y: FloatArray
    steer_angle: FloatArray
    steer_rate: FloatArray
    drive_angle: FloatArray
    drive_rate: FloatArray
    drive_torque: FloatArray
    steer_torque: FloatArray
    stopped: bool

    @property
    def position(self) -> FloatArray:
        """b_i = (x, y, 0), world, shape S + (3,) [m]."""
        return np.stack([self.x, self.y, np.zeros_like(self.x)], axis=-1)


class AgvHardware(abc.ABC):
    """Interface between the AGV driver node and the AGV actuators (the driver seam).

    Implementations
    ---------------
    * :class:`SimulatedAgv` -- pure numpy model, advanced by :meth:`update`.
    * A real driver (serial, CAN, ...) subclasses this class, opens its port in
      ``__init__``, and implements:

      - :meth:`command`: encode the setpoints into the motor controllers' frames and queue
        them (non-blocking);
      - :meth:`update`: write the queued frames, read the latest encoder/current frames,
        run the command watchdog, and return an :class:`AgvState` (``dt`` is the control
        period, for the watchdog and for rate estimates; the motion itself happens in the
        hardware);
      - :meth:`read_state`: the last :class:`AgvState` without touching the bus;
      - :meth:`stop`: command both motors to decelerate to rest within their limits
        (the firmware's controlled-stop mode if there is one);
      - :meth:`close`: release the port.

      Angles and rates are in the REP 103 convention of :mod:`agvpm_agv.kinematics`;
      conversion to encoder counts and gear ratios belongs inside the driver.

    All arrays have the batch shape S of the AGVs served by this object.
    """

    @abc.abstractmethod
    def command(
        self,
        steer_angle: ArrayLike,
        steer_rate: ArrayLike = 0.0,
        drive_rate: ArrayLike = 0.0,
        *,
        steer_acceleration: ArrayLike = 0.0,
        drive_acceleration: ArrayLike = 0.0,
    ) -> None:
        """Set the setpoints (held until the next command); clears a stop.

        Parameters
        ----------
        steer_angle : array_like, shape S
            Wheel heading setpoint, REP 103 [rad]; NaN: keep the wheels where they are.
        steer_rate : array_like, shape S
            Steer rate feed-forward [rad/s].
        drive_rate : array_like, shape S
            Wheel spin rate setpoint theta_dot [rad/s].
        steer_acceleration, drive_acceleration : array_like, shape S
            Acceleration feed-forward [rad/s^2] for drives with torque feed-forward.
        """

    @abc.abstractmethod
    def update(self, dt: float) -> AgvState:
        """Service the hardware for one control period of ``dt`` [s]; return the state."""

    @abc.abstractmethod
    def read_state(self) -> AgvState:
        """Return the latest state (no I/O, no motion)."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Decelerate drive and steering to rest within the limits; latched until command."""

    def command_motion(self, motion: AgvMotion) -> None:
        """Send the output of :func:`agvpm_agv.agv_ik` or a :class:`SteerTracker` sample."""
        self.command(
            motion.steer_angle,
            motion.steer_rate,
            motion.drive_rate,
            steer_acceleration=motion.steer_acceleration,
            drive_acceleration=motion.drive_acceleration,
        )

    def close(self) -> None:  # noqa: B027 -- optional hook, nothing to release by default
        """Release the device (serial port, CAN socket); no-op by default."""


def _approach_rate(
    err: FloatArray, gain: float, acc: float, dt: float
) -> FloatArray:
    """Speed toward a target at distance err >= 0 that stops on it under |accel| <= acc.

    Linear, ``gain * err``, near the target (where its deceleration ``gain * speed`` stays
    within ``acc``), joined with matching value and slope (at ``err = acc / gain^2``) to the
    braking parabola ``sqrt(2 acc (err - acc / (2 gain^2)))``. The parabola is evaluated at
    the error left after this step at the current speed bound, so that the one-step lag of
    the discrete loop does not overshoot; never more than ``err / dt``.
    """
    knee = acc / gain**2
    # speed v with v^2 / (2 acc) + v dt / 2 = err - knee / 2: braking distance after a
    # trapezoidal step at v, so that the parabola is met without a lag
    far = acc * (np.sqrt((0.5 * dt) ** 2 + 2.0 * np.maximum(err - 0.5 * knee, 0.0) / acc)
                 - 0.5 * dt)
    return np.minimum(np.where(err <= knee, gain * err, far), err / dt)


def _approach_rate_one(err: float, gain: float, acc: float, dt: float) -> float:
    """:func:`_approach_rate` of one error on Python floats (same operations)."""
    knee = acc / gain**2
    if err <= knee:
        speed = gain * err
    else:
        speed = acc * (math.sqrt((0.5 * dt) ** 2 + 2.0 * max(err - 0.5 * knee, 0.0) / acc)
                       - 0.5 * dt)
    return min(speed, err / dt)


def _sign(x: float) -> float:
    return 1.0 if x > 0.0 else -1.0 if x < 0.0 else 0.0


def _clip(x: float, lo: float, hi: float) -> float:
    """np.clip of one float, min(max(x, lo), hi) (hi wins if lo > hi); NaN in, NaN out."""
    if math.isnan(x) or math.isnan(lo) or math.isnan(hi):
        return math.nan
    return min(max(x, lo), hi)


def _nan_to_num(x: float) -> float:
    """np.nan_to_num of one float."""
    if math.isnan(x):
        return 0.0
    if math.isinf(x):
        return math.copysign(_FLOAT_MAX, x)
    return x


_FLOAT_MAX = float(np.finfo(np.float64).max)


def _all_floats(*values: object) -> bool:
    return all(type(v) is float or type(v) is int for v in values)


class SimulatedAgv(AgvHardware):
    """Simulated synchro-drive AGVs: rate- and acceleration-limited actuators.

    Steering: position loop with feed-forward of the commanded steer rate,
    ``rate_des = steer_rate_cmd + sign(err) v(|err|)`` with v linear (``steer_gain``) near
    the target and a braking parabola farther out, so that the acceleration limit causes no
    overshoot (:func:`_approach_rate`),
    clipped to ``max_steer_rate`` and slewed at the steer acceleration limit; the error is
    wrapped to [-pi, pi) so the wheels turn the shortest way. Drive: velocity setpoint
    clipped to ``max_speed / r`` and slewed at ``max_acceleration / r``. Both accelerations
    are further limited by the torque limits through the inertias of
    :mod:`agvpm_agv.dynamics` (with the leg force of :meth:`set_leg_force`). The wheels
    roll without slip: the position integrates ``r drive_rate (cos, sin)(steer_angle)``
    (trapezoidal rule, exact for the piecewise-linear rates the limiter produces at a
    fixed heading). The efforts are :func:`agvpm_agv.agv_inverse_dynamics` of the
    simulated motion. The commanded accelerations are accepted and not used.

    Parameters
    ----------
    params : AgvParams
        AGV geometry and inertia.
    limits : AgvLimits
        Actuator limits.
    position : array_like, shape S + (2,)
        Initial (x, y) of b_i, world [m]; its leading shape is the batch shape S.
    steer_angle : array_like, broadcastable to S
        Initial wheel heading, REP 103 [rad].
    steer_rate, drive_rate : array_like, broadcastable to S
        Initial steer rate [rad/s] and wheel spin rate [rad/s] (default at rest); a
        :meth:`command` must follow before the first :meth:`update`, or the AGVs brake.
    steer_gain : float
        Proportional gain of the steer position loop near the target [1/s].
    command_timeout : float, optional
        Watchdog: without a command for longer than this [s], :meth:`stop` is applied.

    Notes
    -----
    The simulation starts stopped (holding) until the first :meth:`command`.
    """

    def __init__(
        self,
        params: AgvParams,
        limits: AgvLimits | None = None,
        position: ArrayLike = (0.0, 0.0),
        steer_angle: ArrayLike = 0.0,
        *,
        steer_rate: ArrayLike = 0.0,
        drive_rate: ArrayLike = 0.0,
        steer_gain: float = 50.0,
        command_timeout: float | None = None,
    ) -> None:
        self.params = params
        self.limits = AgvLimits() if limits is None else limits
        if not (math.isfinite(steer_gain) and steer_gain > 0.0):
            raise ValueError(f'steer_gain must be > 0, got {steer_gain!r}')
        if command_timeout is not None and not command_timeout > 0.0:
            raise ValueError(f'command_timeout must be > 0, got {command_timeout!r}')
        self.steer_gain = float(steer_gain)
        self.command_timeout = command_timeout
        xy = np.array(position, dtype=np.float64)
        if xy.shape[-1:] != (2,):
            raise ValueError(f'position must have a last axis of size 2, got {xy.shape}')
        self.shape: tuple[int, ...] = xy.shape[:-1]
        self._x = xy[..., 0].copy()
        self._y = xy[..., 1].copy()
        self._steer = self._batch('steer_angle', steer_angle)
        self._steer_rate = self._batch('steer_rate', steer_rate)
        self._drive_angle = np.zeros(self.shape)
        self._drive_rate = self._batch('drive_rate', drive_rate)
        self._leg_force = np.zeros(self.shape + (3,))
        self._scalar_force_finite = True  # the float path of update() applies (one AGV)
        self._time = 0.0
        self._last_command_time = 0.0
        self._stopped = True
        self._cmd_steer = np.full(self.shape, np.nan)
        self._cmd_steer_rate = np.zeros(self.shape)
        self._cmd_drive_rate = np.zeros(self.shape)
        zero = np.zeros(self.shape)
        self._state = self._make_state(zero, zero)

    def _batch(self, name: str, value: ArrayLike) -> FloatArray:
        arr = np.asarray(value, dtype=np.float64)
        try:
            return np.array(np.broadcast_to(arr, self.shape), dtype=np.float64)
        except ValueError as exc:
            raise ValueError(
                f'{name} of shape {arr.shape} does not broadcast to the AGV batch {self.shape}'
            ) from exc

    def set_leg_force(self, leg_force: ArrayLike) -> None:
        """Set the force each leg applies to its AGV at b_i, world, shape S + (3,) [N]."""
        force = np.asarray(leg_force, dtype=np.float64)
        self._leg_force = np.array(np.broadcast_to(force, self.shape + (3,)))
        self._scalar_force_finite = bool(np.isfinite(self._leg_force).all())

    def command(
        self,
        steer_angle: ArrayLike,
        steer_rate: ArrayLike = 0.0,
        drive_rate: ArrayLike = 0.0,
        *,
        steer_acceleration: ArrayLike = 0.0,
        drive_acceleration: ArrayLike = 0.0,
    ) -> None:
        """Set the setpoints, see :meth:`AgvHardware.command`."""
        if self.shape == () and _all_floats(steer_angle, steer_rate, drive_rate):
            # one AGV commanded with Python numbers (the driver node, every control tick):
            # the same values as the array form below, without its per-call overhead
            self._cmd_steer = np.array(float(steer_angle))  # type: ignore[arg-type]
            self._cmd_steer_rate = np.array(_nan_to_num(float(steer_rate)))  # type: ignore[arg-type]
            self._cmd_drive_rate = np.array(_nan_to_num(float(drive_rate)))  # type: ignore[arg-type]
            self._last_command_time = self._time
            self._stopped = False
            return
        self._cmd_steer = self._batch('steer_angle', steer_angle)
        self._cmd_steer_rate = np.nan_to_num(self._batch('steer_rate', steer_rate))
        self._cmd_drive_rate = np.nan_to_num(self._batch('drive_rate', drive_rate))
        self._last_command_time = self._time
        self._stopped = False

    def stop(self) -> None:
        """Brake drive and steer rates to zero at the limits; latched until command()."""
        self._stopped = True

    def read_state(self) -> AgvState:
        """Latest state."""
        return self._state

    def update(self, dt: float) -> AgvState:
        """Advance the simulation by ``dt`` [s] and return the new state."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt must be > 0, got {dt!r}')
        if (self.command_timeout is not None and not self._stopped
                and self._time + dt - self._last_command_time > self.command_timeout):
            self.stop()
        if self.shape == () and self._scalar_force_finite:
            return self._update_one(dt)
        lim, params = self.limits, self.params
        r = params.wheel_radius

        # Steering: hold (brake the rate to zero) when stopped or no angle is commanded.
        hold = np.isnan(self._cmd_steer) | self._stopped
        err = np.where(hold, 0.0, self._cmd_steer - self._steer)
        err = np.mod(err + np.pi, 2.0 * np.pi) - np.pi
        steer_acc_max = min(lim.max_steer_acceleration,
                            lim.max_steer_torque / steer_inertia(params))
        feedback = np.sign(err) * _approach_rate(np.abs(err), self.steer_gain,
                                                 steer_acc_max, dt)
        rate_des = np.where(hold, 0.0, self._cmd_steer_rate + feedback)
        rate_des = np.clip(rate_des, -lim.max_steer_rate, lim.max_steer_rate)
        steer_acc = np.clip((rate_des - self._steer_rate) / dt, -steer_acc_max, steer_acc_max)

        # Drive: velocity setpoint, acceleration limited by max_acceleration and by the
        # torque limit given the leg force (tau = J theta_ddot - r u . f).
        drive_des = 0.0 if self._stopped else self._cmd_drive_rate
        drive_des = np.clip(drive_des, -lim.max_speed / r, lim.max_speed / r)
        inertia = drive_inertia(params)
        u_dot_f = (np.cos(self._steer) * self._leg_force[..., 0]
                   + np.sin(self._steer) * self._leg_force[..., 1])
        bias = -r * u_dot_f
        torque_lo = (-lim.max_drive_torque - bias) / inertia
        torque_hi = (lim.max_drive_torque - bias) / inertia
        lo = np.maximum(-lim.max_acceleration / r, torque_lo)
        hi = np.minimum(lim.max_acceleration / r, torque_hi)
        infeasible = lo > hi  # the leg pushes harder than the motor holds: torque wins
        lo, hi = np.where(infeasible, torque_lo, lo), np.where(infeasible, torque_hi, hi)
        drive_acc = np.clip((drive_des - self._drive_rate) / dt, lo, hi)

        # Integrate (trapezoidal rule).
        steer_rate_new = self._steer_rate + steer_acc * dt
        drive_rate_new = self._drive_rate + drive_acc * dt
        steer_new = self._steer + 0.5 * (self._steer_rate + steer_rate_new) * dt
        speed_old, speed_new = r * self._drive_rate, r * drive_rate_new
        self._x = self._x + 0.5 * dt * (speed_old * np.cos(self._steer)
                                        + speed_new * np.cos(steer_new))
        self._y = self._y + 0.5 * dt * (speed_old * np.sin(self._steer)
                                        + speed_new * np.sin(steer_new))
        self._drive_angle = self._drive_angle + 0.5 * (self._drive_rate + drive_rate_new) * dt
        self._steer, self._steer_rate, self._drive_rate = steer_new, steer_rate_new, (
            drive_rate_new)
        self._time += dt
        self._state = self._make_state(steer_acc, drive_acc)
        return self._state

    def _update_one(self, dt: float) -> AgvState:
        """:meth:`update` of one AGV (shape ``()``) on Python floats: the same operations in
        the same order as the array form (a test holds them equal), at a tenth of the cost
        (the driver node runs it at its control rate)."""
        lim, params = self.limits, self.params
        r = params.wheel_radius
        steer, steer_rate = float(self._steer), float(self._steer_rate)
        drive_rate = float(self._drive_rate)
        cmd_steer = float(self._cmd_steer)

        hold = math.isnan(cmd_steer) or self._stopped
        err = 0.0 if hold else cmd_steer - steer
        err = (err + math.pi) % (2.0 * math.pi) - math.pi
        steer_acc_max = min(lim.max_steer_acceleration,
                            lim.max_steer_torque / steer_inertia(params))
        feedback = _sign(err) * _approach_rate_one(abs(err), self.steer_gain, steer_acc_max,
                                                   dt)
        rate_des = 0.0 if hold else float(self._cmd_steer_rate) + feedback
        rate_des = _clip(rate_des, -lim.max_steer_rate, lim.max_steer_rate)
        steer_acc = _clip((rate_des - steer_rate) / dt, -steer_acc_max, steer_acc_max)

        drive_des = 0.0 if self._stopped else float(self._cmd_drive_rate)
        drive_des = _clip(drive_des, -lim.max_speed / r, lim.max_speed / r)
        inertia = drive_inertia(params)
        force = self._leg_force
        fx, fy = float(force[0]), float(force[1])
        cos_s, sin_s = math.cos(steer), math.sin(steer)
        bias = -r * (cos_s * fx + sin_s * fy)
        torque_lo = (-lim.max_drive_torque - bias) / inertia
        torque_hi = (lim.max_drive_torque - bias) / inertia
        lo = max(-lim.max_acceleration / r, torque_lo)
        hi = min(lim.max_acceleration / r, torque_hi)
        if lo > hi:  # the leg pushes harder than the motor holds: torque wins
            lo, hi = torque_lo, torque_hi
        drive_acc = _clip((drive_des - drive_rate) / dt, lo, hi)

        steer_rate_new = steer_rate + steer_acc * dt
        drive_rate_new = drive_rate + drive_acc * dt
        steer_new = steer + 0.5 * (steer_rate + steer_rate_new) * dt
        speed_old, speed_new = r * drive_rate, r * drive_rate_new
        x = float(self._x) + 0.5 * dt * (speed_old * cos_s + speed_new * math.cos(steer_new))
        y = float(self._y) + 0.5 * dt * (speed_old * sin_s + speed_new * math.sin(steer_new))
        drive_angle = float(self._drive_angle) + 0.5 * (drive_rate + drive_rate_new) * dt
        self._x, self._y = np.array(x), np.array(y)
        self._drive_angle = np.array(drive_angle)
        self._steer, self._steer_rate = np.array(steer_new), np.array(steer_rate_new)
        self._drive_rate = np.array(drive_rate_new)
        self._time += dt

        # efforts: agv_inverse_dynamics of this motion, as in _make_state
        c_acc, c_mass, _, c_steer = _coefficients(params)
        cos_n, sin_n = math.cos(steer_new), math.sin(steer_new)
        w = drive_rate_new * steer_rate_new
        a0 = r * (drive_acc * cos_n + w * math.cos(steer_new + math.pi / 2.0))
        a1 = r * (drive_acc * sin_n + w * math.sin(steer_new + math.pi / 2.0))
        u_a = cos_n * a0 + sin_n * a1
        u_f = cos_n * fx + sin_n * fy
        if not math.isfinite(float(force[2])):
            u_f = math.nan
        self._state = AgvState(
            time=self._time, x=np.array(x), y=np.array(y), steer_angle=np.array(steer_new),
            steer_rate=np.array(steer_rate_new), drive_angle=np.array(drive_angle),
            drive_rate=np.array(drive_rate_new),
            drive_torque=np.array(c_acc * drive_acc + c_mass * u_a - r * u_f),
            steer_torque=np.array(c_steer * steer_acc), stopped=self._stopped)
        return self._state

    def _make_state(self, steer_acc: FloatArray, drive_acc: FloatArray) -> AgvState:
        r = self.params.wheel_radius
        held = np.zeros(self.shape, dtype=bool)
        motion = AgvMotion(
            steer_angle=self._steer.copy(),
            steer_rate=self._steer_rate.copy(),
            steer_acceleration=np.asarray(steer_acc, dtype=np.float64),
            drive_rate=self._drive_rate.copy(),
            drive_acceleration=np.asarray(drive_acc, dtype=np.float64),
            held=held,
            reversed=held,
        )
        # b_ddot of rolling without slip: r theta_ddot u + r theta_dot steer_rate e.
        b_ddot = r * (drive_acc[..., None] * motion.rolling_direction
                      + (self._drive_rate * self._steer_rate)[..., None]
                      * motion.axle_direction)
        torques = agv_inverse_dynamics(self.params, motion, b_ddot, self._leg_force)
        return AgvState(
            time=self._time,
            x=self._x.copy(),
            y=self._y.copy(),
            steer_angle=motion.steer_angle,
            steer_rate=motion.steer_rate,
            drive_angle=self._drive_angle.copy(),
            drive_rate=motion.drive_rate,
            drive_torque=np.asarray(torques.drive_torque, dtype=np.float64),
            steer_torque=np.asarray(torques.steer_torque, dtype=np.float64),
            stopped=self._stopped,
        )
