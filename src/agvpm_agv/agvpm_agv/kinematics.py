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

Implementation
--------------
Along a trajectory the samples are processed in cache-sized chunks of time, on component
arrays of shape (AGVs, samples); the held heading, its branch and the previous steer rate
carry over from chunk to chunk as they do from sample to sample in a
:class:`SteerTracker`, and the branch steps are summed in the same order, so chunking
changes no bit. One sample (a tracker update, ``agv_ik`` without a time axis) is evaluated
on Python floats, where numpy's per-call overhead would dominate; it performs the same IEEE
operations in the same order and calls the same numpy functions for ``hypot``, ``arctan2``,
``cos`` and ``sin``, so its results are identical to the chunked ones. The hold test
``|b_dot| >= hold_speed`` is decided from ``b_dot_x^2 + b_dot_y^2`` where that is certain
and by ``np.hypot`` within a relative margin of 1e-12 of the threshold.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .params import AgvParams

__all__ = ['AgvMotion', 'SteerState', 'SteerTracker', 'agv_ik', 'first_motion_heading']

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# Samples per chunk along a trajectory: keeps the ~20 temporaries of a chunk of 3 AGVs
# (3 x 4096 doubles each) inside the L2 cache.
_CHUNK = 4096
# Up to this many AGVs, one sample is evaluated on Python floats (numpy's per-call overhead
# dominates for a few values); beyond, on arrays.
_FLOAT_AGVS = 16
# The hold test |b_dot| >= hold_speed is decided from vx^2 + vy^2 (relative rounding error
# below 3e-16) when that lies outside hold_speed^2 (1 -+ _HOLD_MARGIN), and by np.hypot
# otherwise, or always when hold_speed^2 would lose precision (outside this range [m/s]).
_HOLD_MARGIN = 1e-12
_HOLD_SHORTCUT_RANGE = (1e-140, 1e140)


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

    Notes
    -----
    From :func:`agv_ik` with a time axis the fields are transposed views of AGV-major
    storage (``steer_angle[:, i]`` is contiguous), not C-contiguous (N, *S) blocks; use
    ``np.ascontiguousarray`` where a C layout is needed.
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


@dataclasses.dataclass(frozen=True)
class _Constants:
    """What the evaluation needs from :class:`AgvParams`, read once per parameter set."""

    radius: float  # wheel radius [m]
    hold: float  # hold_speed [m/s]
    period: float  # pi with drive reversal, else 2 pi [rad]
    reverse: bool
    lo2: float  # |b_dot|^2 at or below: certainly held [m^2/s^2]
    hi2: float  # at or above: certainly moving; else (or NaN) np.hypot decides [m^2/s^2]


_LAST_CONSTANTS: tuple[AgvParams | None, _Constants | None] = (None, None)


def _constants(params: AgvParams) -> _Constants:
    """Constants of ``params``; the last parameter set is remembered (they are frozen)."""
    global _LAST_CONSTANTS
    last_params, last = _LAST_CONSTANTS
    if last_params is params and last is not None:
        return last
    hold = float(params.hold_speed)
    lo2 = hi2 = math.nan  # no comparison is true: always np.hypot
    if _HOLD_SHORTCUT_RANGE[0] < hold < _HOLD_SHORTCUT_RANGE[1]:
        hold2 = hold * hold
        lo2, hi2 = hold2 * (1.0 - _HOLD_MARGIN), hold2 * (1.0 + _HOLD_MARGIN)
    consts = _Constants(radius=float(params.wheel_radius), hold=hold, period=_period(params),
                        reverse=bool(params.reverse_drive), lo2=lo2, hi2=hi2)
    _LAST_CONSTANTS = (params, consts)
    return consts


@dataclasses.dataclass(frozen=True)
class _State:
    """Carry-over between samples, per AGV (batch shape ``shape`` flattened).

    Never changed after construction (each sample makes a new one), so that snapshots
    (:class:`SteerState`) may share it.
    """

    shape: tuple[int, ...]
    ref: list[float]  # filled raw angle of the last sample; NaN: unknown [rad]
    branch: list[float]  # integer multiple of the period added to ref [-]
    prev_rate: list[float]  # steer_rate of the last sample; NaN: none yet [rad/s]


def _initial_state(initial_heading: ArrayLike | None, shape: tuple[int, ...]) -> _State:
    size = math.prod(shape)
    if initial_heading is None:
        ref = [math.nan] * size
    else:
        heading = np.asarray(initial_heading, dtype=np.float64)
        try:
            if heading.shape == shape:
                ref = heading.ravel().tolist()
            elif heading.ndim == 0:
                ref = [float(heading)] * size
            else:
                ref = np.broadcast_to(heading, shape).ravel().tolist()
        except ValueError as exc:
            raise ValueError(
                f'initial_heading of shape {heading.shape} does not broadcast to the AGV '
                f'batch shape {shape}'
            ) from exc
    return _State(shape=shape, ref=ref, branch=[0.0] * size, prev_rate=[math.nan] * size)


def _check_dt(has_jerk: bool, dt: float | None, n: int, prev_rate: list[float]) -> None:
    if not has_jerk and dt is None and (n > 1 or any(map(math.isfinite, prev_rate))):
        raise ValueError('dt is required for eq 24 when b_dddot is not given')


# --------------------------------------------------------------------------- arrays
def _moving(k: _Constants, vx: FloatArray, vy: FloatArray, speed2: FloatArray) -> BoolArray:
    """``hypot(vx, vy) >= hold_speed``, from ``speed2 = vx^2 + vy^2`` where that is certain."""
    moving = speed2 >= k.hi2
    sure = speed2 <= k.lo2
    sure |= moving
    if sure.all():
        return moving
    return np.asarray(np.hypot(vx, vy) >= k.hold)


def _chunk(k: _Constants, vx: FloatArray, vy: FloatArray, ax: FloatArray, ay: FloatArray,
           jx: FloatArray | None, jy: FloatArray | None, dt: float | None,
           ref: FloatArray, branch0: FloatArray, prev_rate: FloatArray,
           out: tuple[Any, ...]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Eqs 20-24 for ``m`` AGVs over ``c`` consecutive samples, component arrays ``(m, c)``.

    ``ref``, ``branch0``, ``prev_rate`` (m,) are the state after the previous sample; ``out``
    holds the seven ``(m, c)`` result arrays in :class:`AgvMotion` field order, written in
    place. Returns the state after the last sample. For ``dt`` None (eq 24 without ``dt``)
    the caller has checked that ``c == 1`` and no previous rate is finite.
    """
    angle, rate, acc, drive, drive_acc, held, rev = out
    m, c = vx.shape
    period = k.period
    tmp = np.empty((m, c))
    speed2 = vx * vx
    np.multiply(vy, vy, out=tmp)
    speed2 += tmp
    moving = _moving(k, vx, vy, speed2)
    if not moving.any():
        return _chunk_held(k, vx, vy, ax, ay, ref, branch0, out)
    np.logical_not(moving, out=held)
    any_held = bool(held.any())

    # Eq 20 with atan2. g = [previous, filled]: the raw angle forward-filled over held
    # samples, the carried reference before the first motion.
    g = np.empty((m, c + 1))
    raw = g[:, 1:]
    np.arctan2(vy, vx, out=raw)
    unknown = np.isnan(ref)
    if unknown.any():  # no heading yet: that of the first motion (looking ahead)
        rows = np.arange(m)
        first = np.argmax(moving, axis=1)
        lookahead = np.where(moving[rows, first], raw[rows, first], np.nan)
        ref = np.where(unknown, lookahead, ref)
    g[:, 0] = ref
    if any_held:
        index = np.empty((m, c + 1), dtype=np.intp)
        index[:, 0] = 0
        np.multiply(moving, np.arange(1, c + 1), out=index[:, 1:])
        np.maximum.accumulate(index, axis=1, out=index)  # last moving sample, 0: none
        index += (np.arange(m) * (c + 1))[:, None]
        g = np.take(g, index)
    filled = g[:, 1:]

    # Continuity: the multiple of the period that keeps each sample nearest to the previous
    # one. Steps are whole numbers; the carried branch is added to the first step and the
    # running sum continues it, so any chunking adds in the same order as one sample at a
    # time.
    branch = np.subtract(g[:, :-1], filled)
    np.abs(branch, out=tmp)
    if tmp.max() < 0.5 * period:  # the usual case: no |jump| reaches half a period (or NaN)
        branch[...] = branch0[:, None]
    else:
        branch /= period
        finite = np.isfinite(branch)
        np.rint(branch, out=branch)
        if not finite.all():
            branch[~finite] = 0.0
        branch[:, 0] += branch0
        np.add.accumulate(branch, axis=1, out=branch)
    np.multiply(branch, period, out=tmp)
    np.add(filled, tmp, out=angle)

    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        # Eq 22 in REP 103 form (d steer_angle / dt, see the module notes).
        cross = vx * ay
        np.multiply(vy, ax, out=tmp)
        cross -= tmp
        np.divide(cross, speed2, out=rate)
        if any_held:
            rate[held] = 0.0
        if jx is not None and jy is not None:
            # Exact derivative of eq 22: d/dt (c / s2) = c_dot / s2 - c s2_dot / s2^2.
            cross_dot = vx * jy
            np.multiply(vy, jx, out=tmp)
            cross_dot -= tmp
            cross_dot /= speed2
            speed2_dot = vx * ax
            np.multiply(vy, ay, out=tmp)
            speed2_dot += tmp
            speed2_dot *= 2.0
            speed2_dot *= cross
            np.multiply(speed2, speed2, out=tmp)
            speed2_dot /= tmp
            np.subtract(cross_dot, speed2_dot, out=acc)
            if any_held:
                acc[held] = 0.0
        elif dt is None:
            acc[...] = 0.0
        else:
            # Eq 24: backward difference; 0 where there is no finite previous rate.
            np.subtract(rate[:, 1:], rate[:, :-1], out=acc[:, 1:])
            np.subtract(rate[:, 0], prev_rate, out=acc[:, 0])
            acc /= dt
            if np.isfinite(rate).all():  # the usual case: only held samples and the start
                if any_held:
                    acc[held] = 0.0
                acc[~np.isfinite(prev_rate), 0] = 0.0
            else:
                zero = np.empty((m, c), dtype=bool)
                # (not out=zero[:, 0]: numpy 2.4's SIMD isfinite skips elements of a
                # strided out)
                zero[:, 0] = np.isfinite(prev_rate)
                np.isfinite(rate[:, :-1], out=zero[:, 1:])
                np.logical_not(zero, out=zero)
                zero |= held
                acc[zero] = 0.0

    # Eqs 21 and 23 signed: projections on the rolling direction u.
    u = np.cos(angle)
    np.multiply(u, vx, out=drive)
    np.multiply(u, ax, out=drive_acc)
    np.sin(angle, out=u)
    np.multiply(u, vy, out=tmp)
    drive += tmp
    np.multiply(u, ay, out=tmp)
    drive_acc += tmp
    drive /= k.radius
    drive_acc /= k.radius
    known = np.isfinite(angle)
    all_known = bool(known.all())
    if not all_known:
        unknown = ~known
        drive[unknown] = 0.0
        drive_acc[unknown] = 0.0
    if k.reverse and branch.any():
        # mod(branch, 2) == 1 for the whole numbers branch holds, without np.mod (slow)
        np.multiply(branch, 0.5, out=tmp)
        np.not_equal(tmp, np.rint(tmp), out=rev)
        if not all_known:
            rev &= known
    else:
        rev[...] = False
    return g[:, -1].copy(), branch[:, -1].copy(), rate[:, -1].copy()


def _chunk_held(k: _Constants, vx: FloatArray, vy: FloatArray, ax: FloatArray,
                ay: FloatArray, ref: FloatArray, branch0: FloatArray,
                out: tuple[Any, ...]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`_chunk` where no AGV moves: each heading is held at ``ref + branch0 period``,
    so the rates are 0 and cos, sin are evaluated once per AGV."""
    angle, rate, acc, drive, drive_acc, held, rev = out
    heading = ref + branch0 * k.period
    angle[...] = heading[:, None]
    rate[...] = 0.0
    acc[...] = 0.0
    held[...] = True
    cos, sin = np.cos(heading)[:, None], np.sin(heading)[:, None]
    np.multiply(cos, vx, out=drive)
    np.multiply(cos, ax, out=drive_acc)
    tmp = sin * vy
    drive += tmp
    np.multiply(sin, ay, out=tmp)
    drive_acc += tmp
    drive /= k.radius
    drive_acc /= k.radius
    known = np.isfinite(heading)
    if not known.all():
        drive[~known] = 0.0
        drive_acc[~known] = 0.0
    if k.reverse:
        half = branch0 * 0.5
        rev[...] = ((half != np.rint(half)) & known)[:, None]
    else:
        rev[...] = False
    return ref.copy(), branch0.copy(), np.zeros(len(ref))


def _time_major(x: FloatArray, i0: int, i1: int, comp: int, buf: FloatArray) -> FloatArray:
    """Component ``comp`` of samples i0:i1 of ``x`` (N, m, d) as an (m, c) array whose rows
    are contiguous in time: a view when the storage is already so, else a copy in ``buf``."""
    view = x[i0:i1, :, comp].T
    if view.strides[1] == view.itemsize:
        return view
    out = buf[:, :i1 - i0]
    np.copyto(out, view)
    return out


def _first_motion(k: _Constants, v: FloatArray, pending: BoolArray) -> FloatArray:
    """Eq 20 at the first sample with |b_dot| >= hold_speed, for the AGVs in ``pending``.

    ``v`` has shape (N, m, d); returns shape (m,), NaN where not pending or never moving.
    Stops reading at the last AGV's first motion.
    """
    n, m = v.shape[:2]
    heading = np.full(m, np.nan)
    pending = pending.copy()
    for i0 in range(0, n, _CHUNK):
        if not pending.any():
            break
        rows = np.flatnonzero(pending)
        vx = v[i0:i0 + _CHUNK, rows, 0].T
        vy = v[i0:i0 + _CHUNK, rows, 1].T
        moving = _moving(k, vx, vy, vx * vx + vy * vy)
        found = moving.any(axis=1)
        if found.any():
            first = np.argmax(moving[found], axis=1)
            heading[rows[found]] = np.arctan2(vy[found, first], vx[found, first])
            pending[rows[found]] = False
    return heading


def _trajectory(k: _Constants, v: FloatArray, a: FloatArray, j: FloatArray | None,
                dt: float | None, ref: FloatArray) -> list[Any]:
    """Eqs 20-24 along a trajectory, inputs (N, m, d), chunk by chunk in time.

    Returns the seven :class:`AgvMotion` fields as (m, N) arrays (AGV-major).
    """
    n, m = v.shape[:2]
    fields: list[Any] = [np.empty((m, n)) for _ in range(5)]
    fields += [np.empty((m, n), dtype=bool) for _ in range(2)]
    comps = [(v, 0), (v, 1), (a, 0), (a, 1)]
    if j is not None:
        comps += [(j, 0), (j, 1)]
    buf = np.empty((len(comps), m, min(n, _CHUNK)))
    branch = np.zeros(m)
    prev_rate = np.full(m, np.nan)
    for i0 in range(0, n, _CHUNK):
        i1 = min(i0 + _CHUNK, n)
        cols = [_time_major(x, i0, i1, comp, buf[q]) for q, (x, comp) in enumerate(comps)]
        jx, jy = (cols[4], cols[5]) if j is not None else (None, None)
        out = tuple(f[:, i0:i1] for f in fields)
        ref, branch, prev_rate = _chunk(k, cols[0], cols[1], cols[2], cols[3], jx, jy, dt,
                                        ref, branch, prev_rate, out)
    return fields


def _per_agv(x: FloatArray) -> FloatArray:
    """(N, *S, d) -> (N, m, d), a view where the layout allows."""
    return x.reshape(x.shape[0], -1, x.shape[-1])


# --------------------------------------------------------------------------- one sample
def _sample(k: _Constants, v: FloatArray, a: FloatArray, j: FloatArray | None,
            dt: float | None, state: _State) -> tuple[AgvMotion, _State]:
    """One sample of every AGV; ``v``, ``a``, ``j`` of shape ``state.shape + (d,)``."""
    _check_dt(j is not None, dt, 1, state.prev_rate)
    m = len(state.ref)
    v2 = v if v.ndim == 2 else v.reshape(m, v.shape[-1])
    a2 = a if a.ndim == 2 else a.reshape(m, a.shape[-1])
    j2 = j if j is None or j.ndim == 2 else j.reshape(m, j.shape[-1])
    if m <= _FLOAT_AGVS:
        try:
            return _sample_floats(k, v2, a2, j2, dt, state)
        except ZeroDivisionError:  # numpy returns inf or NaN there: let it
            pass
    return _sample_arrays(k, v2, a2, j2, dt, state)


def _motion(values: list[float], flags: list[bool], shape: tuple[int, ...]) -> AgvMotion:
    f = np.array(values).reshape((5,) + shape)
    b = np.array(flags, dtype=bool).reshape((2,) + shape)
    return AgvMotion(steer_angle=f[0], steer_rate=f[1], steer_acceleration=f[2],
                     drive_rate=f[3], drive_acceleration=f[4], held=b[0], reversed=b[1])


def _rint_float(x: float) -> float:
    return float(round(x))   # round half to even, as np.rint


def _steer_one(vx: float, vy: float, ax: float, ay: float, jx: float, jy: float,
               has_jerk: bool, has_dt: bool, dt: float, raw: float, filled: float, b: float,
               prev_rate: float, period: float, lo2: float, hi2: float, hold: float,
               hypot: Callable[[float, float], float], rint: Callable[[float], float]
               ) -> tuple[float, float, float, float, float, bool]:
    """One AGV's steer angle, rate and acceleration (:func:`_chunk` on scalars).

    ``raw``: ``atan2(vy, vx)`` (taken by the caller, numpy's); ``filled``, ``b``,
    ``prev_rate``: the AGV's state; ``dt`` read only if ``has_dt``. Returns ``(angle, rate, acc,
    filled, b, held)``. The same code runs on Python floats and compiled.
    """
    speed2 = vx * vx + vy * vy
    if speed2 >= hi2:
        moving = True
    elif speed2 <= lo2:
        moving = False
    else:
        moving = hypot(vx, vy) >= hold
    if moving:
        previous = filled
        filled = raw
        if previous != previous:  # NaN: no heading yet, take this motion's
            previous = filled
        jump = (previous - filled) / period
        # a step rint(jump) of (+-) 0 leaves b as it is (b is never -0.0)
        if not -0.5 < jump < 0.5 and math.isfinite(jump):
            b = b + rint(jump)
        cross = vx * ay - vy * ax
        rate = cross / speed2
        if has_jerk:
            acc = ((vx * jy - vy * jx) / speed2
                   - cross * ((vx * ax + vy * ay) * 2.0) / (speed2 * speed2))
        elif has_dt and math.isfinite(prev_rate):
            acc = (rate - prev_rate) / dt
        else:
            acc = 0.0
    else:  # held: filled = previous = ref, a zero (or, unknown, a NaN) jump: no step
        rate = acc = 0.0
    return filled + b * period, rate, acc, filled, b, not moving


def _drive_one(angle: float, ux: float, uy: float, vx: float, vy: float, ax: float,
               ay: float, b: float, radius: float, reverse: bool
               ) -> tuple[float, float, bool]:
    """One AGV's drive rate, drive acceleration and reversal from its steer angle and
    ``(ux, uy) = (cos, sin)(angle)`` (numpy's, taken by the caller). Floats and compiled."""
    if math.isfinite(angle):
        return (ux * vx + uy * vy) / radius, (ux * ax + uy * ay) / radius, \
            reverse and b % 2.0 == 1.0
    return 0.0, 0.0, False


def _sample_floats(k: _Constants, v_arr: FloatArray, a_arr: FloatArray,
                   j_arr: FloatArray | None, dt: float | None,
                   state: _State) -> tuple[AgvMotion, _State]:
    """:func:`_chunk` for one sample on Python floats: the same IEEE operations in the same
    order, with numpy's ``hypot``, ``arctan2``, ``cos`` and ``sin``, hence the same results.

    Raises ZeroDivisionError where a division by zero would give numpy's inf or NaN.
    """
    v = v_arr.tolist()
    a = a_arr.tolist()
    has_jerk = j_arr is not None
    jerk = j_arr.tolist() if j_arr is not None else [(0.0, 0.0)] * len(v)
    period, lo2, hi2, hold = k.period, k.lo2, k.hi2, k.hold
    has_dt, dt_f = dt is not None, 0.0 if dt is None else dt
    raw = np.arctan2(v_arr[:, 1], v_arr[:, 0]).tolist()
    angle, rate, acc, ref, branch, held = [], [], [], [], [], []
    for vi, ai, ji, raw_i, filled, b, prev_rate in zip(
            v, a, jerk, raw, state.ref, state.branch, state.prev_rate, strict=True):
        res = _steer_one(vi[0], vi[1], ai[0], ai[1], ji[0], ji[1], has_jerk, has_dt, dt_f, raw_i,
                         filled, b, prev_rate, period, lo2, hi2, hold, np.hypot, _rint_float)
        angle.append(res[0])
        rate.append(res[1])
        acc.append(res[2])
        ref.append(res[3])
        branch.append(res[4])
        held.append(res[5])
    ang = np.array(angle)
    cos, sin = np.cos(ang).tolist(), np.sin(ang).tolist()
    drive, drive_acc, rev = [], [], []
    radius, reverse = k.radius, k.reverse
    for vi, ai, angle_i, ux, uy, b in zip(v, a, angle, cos, sin, branch, strict=True):
        d, d_acc, r = _drive_one(angle_i, ux, uy, vi[0], vi[1], ai[0], ai[1], b, radius,
                                 reverse)
        drive.append(d)
        drive_acc.append(d_acc)
        rev.append(r)
    motion = _motion(angle + rate + acc + drive + drive_acc, held + rev, state.shape)
    return motion, _State(shape=state.shape, ref=ref, branch=branch, prev_rate=rate)


def _sample_arrays(k: _Constants, v: FloatArray, a: FloatArray, j: FloatArray | None,
                   dt: float | None, state: _State) -> tuple[AgvMotion, _State]:
    """:func:`_chunk` on one sample of many AGVs (arrays of shape (m, 1))."""
    m = len(state.ref)
    f = np.empty((5, m, 1))
    b = np.empty((2, m, 1), dtype=bool)
    jx, jy = (None, None) if j is None else (j[:, 0:1], j[:, 1:2])
    ref, branch, prev_rate = _chunk(
        k, v[:, 0:1], v[:, 1:2], a[:, 0:1], a[:, 1:2], jx, jy, dt,
        np.array(state.ref, dtype=np.float64), np.array(state.branch, dtype=np.float64),
        np.array(state.prev_rate, dtype=np.float64), (*f, *b))
    shape = state.shape
    f = f.reshape((5,) + shape)
    b = b.reshape((2,) + shape)
    motion = AgvMotion(steer_angle=f[0], steer_rate=f[1], steer_acceleration=f[2],
                       drive_rate=f[3], drive_acceleration=f[4], held=b[0], reversed=b[1])
    return motion, _State(shape=shape, ref=ref.tolist(), branch=branch.tolist(),
                          prev_rate=prev_rate.tolist())


# --------------------------------------------------------------------------- public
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
    k = _constants(params)
    dt = None if dt is None else float(dt)
    if not time_axis:
        motion, _ = _sample(k, b_dot_arr, b_ddot_arr, b_dddot_arr, dt,
                            _initial_state(initial_heading, shape))
        return motion
    if b_dot_arr.ndim < 2 or b_dot_arr.shape[0] == 0:
        raise ValueError(f'a trajectory needs at least one sample, got {b_dot_arr.shape}')
    n, batch = shape[0], shape[1:]
    state = _initial_state(initial_heading, batch)
    _check_dt(b_dddot_arr is not None, dt, n, state.prev_rate)
    v = _per_agv(b_dot_arr)
    ref = np.array(state.ref, dtype=np.float64)
    unknown = np.isnan(ref)
    if unknown.any():
        ref = np.where(unknown, _first_motion(k, v, unknown), ref)
    fields = _trajectory(k, v, _per_agv(b_ddot_arr),
                         None if b_dddot_arr is None else _per_agv(b_dddot_arr), dt, ref)
    views = [np.moveaxis(f.reshape(batch + (n,)), -1, 0) for f in fields]
    return AgvMotion(*views)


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
    batch = v.shape[1:-1]
    per_agv = _per_agv(v)
    heading = _first_motion(_constants(params), per_agv, np.ones(per_agv.shape[1], dtype=bool))
    return np.asarray(heading.reshape(batch), dtype=np.float64)


class SteerState:
    """Snapshot of the streaming state of a :class:`SteerTracker` (:meth:`SteerTracker.state`).

    Immutable and opaque: it shares no mutable data with the tracker, so it stays valid
    while the tracker goes on, and one snapshot may be restored any number of times.
    Taking and restoring one costs well under a microsecond (no copy of arrays).
    """

    __slots__ = ('_initial', '_sample')

    def __init__(self, initial: FloatArray | None, sample: _State | None) -> None:
        self._initial = initial
        self._sample = sample

    def __repr__(self) -> str:
        sample = self._sample
        if sample is None:
            return f'SteerState(initial={self._initial!r})'
        return (f'SteerState(ref={list(sample.ref)}, branch={list(sample.branch)}, '
                f'prev_rate={list(sample.prev_rate)})')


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
        initial = None
        if initial_heading is not None:
            initial = np.array(initial_heading, dtype=np.float64)
            initial.flags.writeable = False  # shared by snapshots
        self._initial = initial
        self._state: _State | None = None

    def state(self) -> SteerState:
        """Snapshot of the streaming state (held heading, branch, previous steer rate).

        Returns
        -------
        SteerState
            Immutable; :meth:`restore` puts this tracker (or another one with the same
            ``params``) back into exactly this state, e.g. to undo a trial :meth:`update`.
        """
        return SteerState(self._initial, self._state)

    def restore(self, state: SteerState) -> None:
        """Return to a state taken by :meth:`state`; later updates continue from there.

        Parameters
        ----------
        state : SteerState
            A snapshot of this tracker, or of one with the same ``params``.
        """
        if not isinstance(state, SteerState):
            raise TypeError(f'expected a SteerState, got {type(state).__name__}')
        self._initial = state._initial
        self._state = state._sample

    @property
    def heading(self) -> FloatArray | None:
        """Current (held) wheel heading, REP 103, shape S [rad]; NaN where unknown.

        ``None`` before the first update without an initial heading.
        """
        state = self._state
        if state is None:
            return None if self._initial is None else self._initial.copy()
        period = _period(self.params)
        heading = [r + b * period for r, b in zip(state.ref, state.branch, strict=True)]
        out = np.array(heading).reshape(state.shape)
        return out if out.ndim else out[()]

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
        j = None if b_dddot is None else _as_vectors('b_dddot', b_dddot, shape)
        state = self._state
        if state is None:
            state = self._state = _initial_state(self._initial, shape)
        elif state.shape != shape:
            raise ValueError(
                f'b_dot batch shape {shape} differs from earlier samples '
                f'{state.shape}; call reset() first'
            )
        motion, self._state = _sample(_constants(self.params), v, a, j,
                                      None if dt is None else float(dt), state)
        return motion
