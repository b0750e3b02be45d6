"""Inverse kinematics of the synchro-drive AGV (paper section 2.3, eqs 20-24).

Given the velocity b_dot and acceleration b_ddot (and optionally the jerk b_dddot) of the
AGV reference point b_i, find the wheel steer angle, drive rate and their derivatives.

Angle convention (REP 103)
--------------------------
``steer_angle`` is the wheel rolling direction measured counter-clockwise about +n3 from
n1, so that rolling forward moves the AGV along

    b_dot = wheel_radius * drive_rate * (cos steer_angle, sin steer_angle, 0).

The paper's steering angle (eq 20), psi = atan(b_dot_x / b_dot_y), is measured from n2
toward n1 (clockwise seen from above): ``psi = pi/2 - steer_angle`` and
``psi_dot = -steer_rate`` (:attr:`AgvMotion.psi`, :attr:`AgvMotion.psi_dot`). The paper
prints eq 22 as (b_ddot_y b_dot_x - b_dot_y b_ddot_x) / |b_dot|^2, which is the derivative
of the REP 103 ``steer_angle``, i.e. -d(psi)/dt of its own eq 20: the sign of eq 22 is
flipped relative to eq 20. The torques of :mod:`agvpm_agv.dynamics` are referred to
``steer_rate`` (about +n3), so the slip has no effect here.

Departures from the paper, and why
----------------------------------
* ``atan2`` instead of ``atan`` (eq 20), and the angle is kept continuous (no 2 pi jumps):
  the steer motor turns the shortest way.
* Below ``params.hold_speed`` the direction of motion is ill-defined (eq 22 divides by
  |b_dot|^2): the heading is held at its last value and steer_rate = steer_acceleration = 0.
  Before the first motion the heading of the first motion is taken (looking ahead along
  the trajectory), so that a trajectory starting at rest does not steer at t = 0.
* ``params.reverse_drive`` (default True): when the direction of motion turns by more than
  90 deg (a stop and reversal, or a jump between samples) the drive is reversed instead of
  steering the wheels round, i.e. the heading is continuous modulo pi and ``drive_rate``
  is signed (eq 21 with a sign). With False the paper's drive_rate >= 0 holds whenever the
  AGV moves.
* Eq 24 (backward difference) gives steer_acceleration only when no jerk is supplied; with
  b_dddot the exact derivative of eq 22 is used.

Below ``hold_speed`` the wheel cannot follow the lateral part of b_dot; ``drive_rate`` is
then the projection of b_dot on the held heading (eq 21 generalised:
``drive_rate = u . b_dot / r`` with u the rolling direction) and ``drive_acceleration``
``= u . b_ddot / r``. Above ``hold_speed`` these equal eqs 21 and 23 (up to the sign of a
reversed drive), because b_dot is parallel to u there.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .params import AgvParams

__all__ = ['AgvMotion', 'SteerTracker', 'agv_ik', 'first_motion_heading']

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclasses.dataclass(frozen=True)
class AgvMotion:
    """Wheel motion of synchro-drive AGVs, batch shape S (e.g. (N, 3) or (3,)).

    Attributes
    ----------
    steer_angle : ndarray, shape S
        Wheel rolling direction, CCW about +n3 from n1 (REP 103), continuous (not wrapped)
        [rad]. NaN only where no heading is known yet (no motion seen and no initial
        heading given).
    steer_rate : ndarray, shape S
        d steer_angle / dt, paper eq 22 [rad/s]; 0 while the heading is held.
    steer_acceleration : ndarray, shape S
        d^2 steer_angle / dt^2, analytic from the jerk or paper eq 24 [rad/s^2]; 0 while
        held.
    drive_rate : ndarray, shape S
        theta_dot, signed wheel spin rate (paper eq 21; negative when the drive is
        reversed) [rad/s].
    drive_acceleration : ndarray, shape S
        theta_ddot, paper eq 23 with the sign of ``drive_rate`` [rad/s^2].
    held : ndarray of bool, shape S
        True where |b_dot| < ``hold_speed`` and the heading is held.
    reversed : ndarray of bool, shape S
        True where the wheel heading points opposite to the (last) direction of motion,
        i.e. the drive is reversed.
    """

    steer_angle: FloatArray
    steer_rate: FloatArray
    steer_acceleration: FloatArray
    drive_rate: FloatArray
    drive_acceleration: FloatArray
    held: BoolArray
    reversed: BoolArray

    @property
    def psi(self) -> FloatArray:
        """Paper steering angle psi = pi/2 - steer_angle, from n2 toward n1 [rad], shape S."""
        return np.pi / 2.0 - self.steer_angle

    @property
    def psi_dot(self) -> FloatArray:
        """d psi / dt = -steer_rate [rad/s], shape S (the negative of the paper's eq 22)."""
        return -self.steer_rate

    @property
    def psi_ddot(self) -> FloatArray:
        """d^2 psi / dt^2 = -steer_acceleration [rad/s^2], shape S."""
        return -self.steer_acceleration

    @property
    def rolling_direction(self) -> FloatArray:
        """Unit vector u along which the wheels roll forward, world, shape S + (3,) [-]."""
        return _direction(self.steer_angle)

    @property
    def axle_direction(self) -> FloatArray:
        """Wheel axle unit vector e = n3 x u, world, shape S + (3,) [-].

        A positive ``drive_rate`` spins the wheels about +e.
        """
        return _direction(self.steer_angle + np.pi / 2.0)

    def __getitem__(self, index: Any) -> AgvMotion:
        """Index every field alike, e.g. ``motion[k]`` for one sample of a trajectory."""
        return AgvMotion(**{
            f.name: getattr(self, f.name)[index] for f in dataclasses.fields(self)
        })


def _direction(angle: FloatArray) -> FloatArray:
    angle = np.asarray(angle, dtype=np.float64)
    return np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=-1)


def _period(params: AgvParams) -> float:
    return math.pi if params.reverse_drive else 2.0 * math.pi


def _as_vectors(name: str, value: ArrayLike, shape: tuple[int, ...] | None) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] not in (2, 3):
        raise ValueError(f'{name} must have a last axis of size 3 (or 2), got {arr.shape}')
    if shape is not None and arr.shape[:-1] != shape:
        raise ValueError(f'{name} has shape {arr.shape}, expected {shape} + (3,)')
    return arr


@dataclasses.dataclass
class _State:
    """Carry-over between chunks of samples (all shape S)."""

    ref: FloatArray  # unwrapped-filled raw angle of the last sample; NaN: unknown [rad]
    branch: FloatArray  # integer multiple of the period added to ref [-]
    prev_rate: FloatArray  # steer_rate of the last sample; NaN: none yet [rad/s]


def _ik_core(
    params: AgvParams,
    b_dot: FloatArray,
    b_ddot: FloatArray,
    b_dddot: FloatArray | None,
    dt: float | None,
    state: _State,
) -> tuple[AgvMotion, _State]:
    """Eqs 20-24 for a chunk of samples, time on axis 0, shape (N, *S, 3); see agv_ik."""
    r = params.wheel_radius
    vx, vy = b_dot[..., 0], b_dot[..., 1]
    ax, ay = b_ddot[..., 0], b_ddot[..., 1]
    n = vx.shape[0]
    speed2 = vx * vx + vy * vy
    moving = np.hypot(vx, vy) >= params.hold_speed
    raw = np.arctan2(vy, vx)  # eq 20 with atan2, REP 103

    # Hold: forward-fill the direction of the last moving sample into held samples; before
    # the first motion use the carried reference, or (unknown) the first motion's heading.
    time = np.arange(n).reshape((n,) + (1,) * (raw.ndim - 1))
    last_moving = np.maximum.accumulate(np.where(moving, time, -1), axis=0)
    filled = np.take_along_axis(raw, np.maximum(last_moving, 0), axis=0)
    first = np.take_along_axis(raw, np.argmax(moving, axis=0)[None], axis=0)[0]
    lookahead = np.where(moving.any(axis=0), first, np.nan)
    ref = np.where(np.isnan(state.ref), lookahead, state.ref)
    filled = np.where(last_moving >= 0, filled, ref)

    # Continuity: add the multiple of the period (pi with drive reversal, else 2 pi) that
    # keeps each sample nearest to the previous one. Branch steps are whole numbers, so the
    # cumulative sum is exact and chunked (streamed) evaluation is bit-identical.
    period = _period(params)
    previous = np.concatenate([ref[None], filled[:-1]], axis=0)
    jump = (previous - filled) / period
    step = np.where(np.isfinite(jump), np.round(jump), 0.0)
    branch = state.branch + np.cumsum(step, axis=0)
    steer_angle = filled + branch * period
    known = np.isfinite(steer_angle)

    # Eq 22 in REP 103 form (it is d steer_angle/dt, see the module notes).
    with np.errstate(divide='ignore', invalid='ignore'):
        cross = vx * ay - vy * ax
        steer_rate = np.where(moving, cross / speed2, 0.0)
        if b_dddot is not None:
            # Exact derivative of eq 22: d/dt (c / s2) = c_dot / s2 - c s2_dot / s2^2.
            jx, jy = b_dddot[..., 0], b_dddot[..., 1]
            cross_dot = vx * jy - vy * jx
            speed2_dot = 2.0 * (vx * ax + vy * ay)
            steer_acc = cross_dot / speed2 - cross * speed2_dot / (speed2 * speed2)
        else:
            # Eq 24: backward difference; the first sample ever gets 0.
            previous_rate = np.concatenate([state.prev_rate[None], steer_rate[:-1]], axis=0)
            if dt is None:
                if n > 1 or np.any(np.isfinite(state.prev_rate)):
                    raise ValueError('dt is required for eq 24 when b_dddot is not given')
                steer_acc = np.zeros_like(steer_rate)
            else:
                steer_acc = (steer_rate - previous_rate) / dt
                steer_acc = np.where(np.isfinite(previous_rate), steer_acc, 0.0)
        steer_acc = np.where(moving, steer_acc, 0.0)

    # Eqs 21 and 23 signed: projections on the rolling direction u (exact above hold_speed,
    # where b_dot is parallel to u and u_dot = steer_rate * e is normal to b_dot).
    ux, uy = np.cos(steer_angle), np.sin(steer_angle)
    drive_rate = np.where(known, (ux * vx + uy * vy) / r, 0.0)
    drive_acc = np.where(known, (ux * ax + uy * ay) / r, 0.0)
    reversed_ = (np.mod(branch, 2.0) == 1.0) & known if params.reverse_drive else (
        np.zeros(branch.shape, dtype=bool))

    motion = AgvMotion(
        steer_angle=steer_angle,
        steer_rate=steer_rate,
        steer_acceleration=steer_acc,
        drive_rate=drive_rate,
        drive_acceleration=drive_acc,
        held=~moving,
        reversed=reversed_,
    )
    new_state = _State(ref=filled[-1], branch=branch[-1], prev_rate=steer_rate[-1])
    return motion, new_state


def _initial_state(initial_heading: ArrayLike | None, shape: tuple[int, ...]) -> _State:
    if initial_heading is None:
        ref = np.full(shape, np.nan)
    else:
        heading = np.asarray(initial_heading, dtype=np.float64)
        try:
            ref = np.array(np.broadcast_to(heading, shape), dtype=np.float64)
        except ValueError as exc:
            raise ValueError(
                f'initial_heading of shape {heading.shape} does not broadcast to the AGV '
                f'batch shape {shape}'
            ) from exc
    return _State(ref=ref, branch=np.zeros(shape), prev_rate=np.full(shape, np.nan))


def agv_ik(
    params: AgvParams,
    b_dot: ArrayLike,
    b_ddot: ArrayLike,
    b_dddot: ArrayLike | None = None,
    dt: float | None = None,
    initial_heading: ArrayLike | None = None,
    *,
    time_axis: bool | None = None,
) -> AgvMotion:
    """AGV inverse kinematics along a trajectory or at one sample (paper eqs 20-24).

    Parameters
    ----------
    params : AgvParams
        AGV parameters (``wheel_radius``, ``hold_speed``, ``reverse_drive``).
    b_dot : array_like, shape (N, *S, 3) or S + (3,)
        Velocity of the AGV reference points b_i, world [m/s]. With a time axis (the
        default when ``b_dot.ndim >= 3``, e.g. (N, 3, 3) for N samples of 3 legs) the
        samples are consecutive in time; otherwise (e.g. (3, 3)) one sample. The z
        component is ignored (the AGVs roll on z = 0).
    b_ddot : array_like, same shape as b_dot
        Acceleration of b_i, world [m/s^2].
    b_dddot : array_like, same shape as b_dot, optional
        Jerk of b_i, world [m/s^3]. Given: steer_acceleration is the exact derivative of
        eq 22. Omitted: eq 24 (needs ``dt`` for more than one sample).
    dt : float, optional
        Sample interval for eq 24 [s].
    initial_heading : array_like, broadcastable to S, optional
        Wheel heading before the first sample (REP 103, any branch) [rad]; held until the
        first motion, which then steers the shortest way (modulo pi with drive reversal).
        Omitted: the heading of the first motion along the trajectory
        (:func:`first_motion_heading`); NaN for AGVs that never move.
    time_axis : bool, optional
        Force (True) or forbid (False) reading axis 0 as time, e.g. ``True`` for a single
        AGV's trajectory of shape (N, 3).

    Returns
    -------
    AgvMotion
        Fields of shape (N, *S) with a time axis, S for one sample.

    Notes
    -----
    Identical, bit for bit, to feeding the samples one by one to a :class:`SteerTracker`
    built with the same ``initial_heading`` (or with ``first_motion_heading(...)`` when it
    is omitted; a tracker cannot look ahead). The heading is continuous and never jumps
    by 2 pi; see the module notes for the hold and drive-reversal rules.
    """
    b_dot_arr = _as_vectors('b_dot', b_dot, None)
    shape = b_dot_arr.shape[:-1]
    b_ddot_arr = _as_vectors('b_ddot', b_ddot, shape)
    b_dddot_arr = None if b_dddot is None else _as_vectors('b_dddot', b_dddot, shape)
    if time_axis is None:
        time_axis = b_dot_arr.ndim >= 3
    if not time_axis:
        b_dot_arr, b_ddot_arr = b_dot_arr[None], b_ddot_arr[None]
        b_dddot_arr = None if b_dddot_arr is None else b_dddot_arr[None]
    if b_dot_arr.ndim < 2 or b_dot_arr.shape[0] == 0:
        raise ValueError(f'a trajectory needs at least one sample, got {b_dot_arr.shape}')
    state = _initial_state(initial_heading, b_dot_arr.shape[1:-1])
    motion, _ = _ik_core(params, b_dot_arr, b_ddot_arr, b_dddot_arr, dt, state)
    return motion if time_axis else motion[0]


def first_motion_heading(
    params: AgvParams, b_dot: ArrayLike, *, time_axis: bool | None = None
) -> FloatArray:
    """Direction of the first sample with |b_dot| >= hold_speed (eq 20, atan2, REP 103).

    Parameters
    ----------
    params : AgvParams
        AGV parameters (``hold_speed``).
    b_dot : array_like, shape (N, *S, 3)
        Velocity of b_i along a trajectory, world [m/s]; ``time_axis`` as for
        :func:`agv_ik`.
    time_axis : bool, optional
        As for :func:`agv_ik`.

    Returns
    -------
    ndarray, shape S
        Heading in (-pi, pi] [rad]; NaN where the AGV never moves. Seeds a
        :class:`SteerTracker` so that it reproduces ``agv_ik(..., initial_heading=None)``.
    """
    v = _as_vectors('b_dot', b_dot, None)
    if time_axis is None:
        time_axis = v.ndim >= 3
    if not time_axis:
        v = v[None]
    moving = np.hypot(v[..., 0], v[..., 1]) >= params.hold_speed
    raw = np.arctan2(v[..., 1], v[..., 0])
    first = np.take_along_axis(raw, np.argmax(moving, axis=0)[None], axis=0)[0]
    return np.asarray(np.where(moving.any(axis=0), first, np.nan), dtype=np.float64)


class SteerTracker:
    """Streaming AGV inverse kinematics: one sample per :meth:`update` (eqs 20-24).

    Holds the state that makes the heading continuous: the held heading, its branch and
    the previous steer rate (for eq 24). Feeding a trajectory sample by sample gives
    exactly what :func:`agv_ik` gives for the whole trajectory with the same
    ``initial_heading``.

    Parameters
    ----------
    params : AgvParams
        AGV parameters.
    initial_heading : array_like, broadcastable to the batch shape S, optional
        Current wheel heading (REP 103) [rad], e.g. read from the hardware. Omitted: unknown
        until the first motion; until then ``steer_angle`` is NaN ("leave the wheels where
        they are"), and the first motion is taken as it comes (no look-ahead is possible).

    Examples
    --------
    >>> tracker = SteerTracker(AgvParams(), initial_heading=0.0)
    >>> m = tracker.update([[0.1, 0.0, 0.0]] * 3, [[0.0, 0.0, 0.0]] * 3, dt=1e-3)
    >>> m.steer_angle.shape
    (3,)
    """

    def __init__(self, params: AgvParams, initial_heading: ArrayLike | None = None) -> None:
        self.params = params
        self.reset(initial_heading)

    def reset(self, initial_heading: ArrayLike | None = None) -> None:
        """Forget the history; optionally set the current wheel heading [rad]."""
        self._initial = None if initial_heading is None else np.asarray(
            initial_heading, dtype=np.float64)
        self._state: _State | None = None

    @property
    def heading(self) -> FloatArray | None:
        """Current (held) wheel heading, REP 103, shape S [rad]; NaN where unknown.

        ``None`` before the first update without an initial heading.
        """
        if self._state is None:
            return None if self._initial is None else self._initial.copy()
        return self._state.ref + self._state.branch * _period(self.params)

    def update(
        self,
        b_dot: ArrayLike,
        b_ddot: ArrayLike,
        b_dddot: ArrayLike | None = None,
        dt: float | None = None,
    ) -> AgvMotion:
        """Advance by one sample.

        Parameters
        ----------
        b_dot : array_like, shape S + (3,)
            Velocity of b_i, world [m/s]; S is fixed by the first call.
        b_ddot : array_like, shape S + (3,)
            Acceleration of b_i, world [m/s^2].
        b_dddot : array_like, shape S + (3,), optional
            Jerk of b_i, world [m/s^3]; omitted: eq 24 with ``dt``.
        dt : float, optional
            Time since the previous sample [s]; required by eq 24 after the first sample.

        Returns
        -------
        AgvMotion
            Fields of shape S.
        """
        v = _as_vectors('b_dot', b_dot, None)
        shape = v.shape[:-1]
        a = _as_vectors('b_ddot', b_ddot, shape)
        j = None if b_dddot is None else _as_vectors('b_dddot', b_dddot, shape)[None]
        if self._state is None:
            self._state = _initial_state(self._initial, shape)
        elif self._state.ref.shape != shape:
            raise ValueError(
                f'b_dot batch shape {shape} differs from earlier samples '
                f'{self._state.ref.shape}; call reset() first'
            )
        motion, self._state = _ik_core(self.params, v[None], a[None], j, dt, self._state)
        return motion[0]
