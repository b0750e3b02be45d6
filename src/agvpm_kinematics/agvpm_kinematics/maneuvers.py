"""Platform trajectories with analytic rates: the paper's maneuvers (section 4) and builders.

A segment moves the platform by a translation ``dq`` and a rotation ``rotvec`` (fixed axis in
the world frame) along a cycloidal profile: the acceleration is one period of a sine, so the
velocity and the acceleration are zero at both ends (paper 4.1: "sinusoidal acceleration").
With ``tau = (t - t0) / T`` and ``T = t1 - t0``::

    s      = tau - sin(2 pi tau) / (2 pi)
    s_dot  = (1 - cos(2 pi tau)) / T
    s_ddot = 2 pi sin(2 pi tau) / T^2
    s_dddot = 4 pi^2 cos(2 pi tau) / T^3        (steps from/to 0 at the ends)

    q(t) = q0 + s dq,   R(t) = exp(s [rotvec]x) R0,   omega = s_dot rotvec  (world frame).

All arrays are sampled at the given times; every derivative is analytic (no resampling).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .mechanism import Mechanism
from .rotation import rotvec_to_matrix

__all__ = [
    'Trajectory', 'sample_times', 'cycloidal_profile', 'segment', 'hold', 'compose',
    'height_for_leg_angle', 'paper_maneuver_1', 'paper_maneuver_2', 'PAPER_START_BETA',
]

#: Leg angle at the start of both paper maneuvers (section 4) [rad].
PAPER_START_BETA = math.radians(48.6)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Platform trajectory sampled at ``N`` times; all vectors in the world frame.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Sample times [s].
    q, q_dot, q_ddot, q_dddot : ndarray, shape (N, 3)
        Mass-centre position [m], velocity [m/s], acceleration [m/s^2], jerk [m/s^3].
    R : ndarray, shape (N, 3, 3)
        ``platform_to_world`` rotation.
    omega, omega_dot, omega_ddot : ndarray, shape (N, 3)
        Angular velocity [rad/s], acceleration [rad/s^2], jerk [rad/s^3].
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    q_dot: NDArray[np.float64]
    q_ddot: NDArray[np.float64]
    q_dddot: NDArray[np.float64]
    R: NDArray[np.float64]
    omega: NDArray[np.float64]
    omega_dot: NDArray[np.float64]
    omega_ddot: NDArray[np.float64]

    def __post_init__(self) -> None:
        n = np.shape(self.t)
        if len(n) != 1:
            raise ValueError(f'Trajectory.t must have shape (N,), got {n}')
        for name in ('q', 'q_dot', 'q_ddot', 'q_dddot', 'omega', 'omega_dot', 'omega_ddot'):
            if np.shape(getattr(self, name)) != n + (3,):
                raise ValueError(f'Trajectory.{name} must have shape {n + (3,)}, got '
                                 f'{np.shape(getattr(self, name))}')
        if np.shape(self.R) != n + (3, 3):
            raise ValueError(f'Trajectory.R must have shape {n + (3, 3)}, got {np.shape(self.R)}')

    def __len__(self) -> int:
        return int(self.t.shape[0])


def sample_times(rate_hz: float, duration: float) -> NDArray[np.float64]:
    """Sample times ``0, 1/rate, ..., duration`` (the end included when on the grid).

    Parameters
    ----------
    rate_hz : float
        Sample rate [Hz], > 0.
    duration : float
        Length of the trajectory [s], >= 0.

    Returns
    -------
    ndarray, shape (N,)
        ``t_k = k / rate_hz`` [s] (computed as a quotient, so ``t`` hits whole seconds
        exactly at integer rates).
    """
    if not rate_hz > 0.0 or not math.isfinite(rate_hz):
        raise ValueError(f'rate_hz must be finite and > 0, got {rate_hz}')
    if not duration >= 0.0 or not math.isfinite(duration):
        raise ValueError(f'duration must be finite and >= 0 [s], got {duration}')
    n = int(math.floor(duration * rate_hz + 1e-9)) + 1
    return np.arange(n, dtype=np.float64) / rate_hz


def cycloidal_profile(t: ArrayLike, t0: float, t1: float) -> tuple[NDArray[np.float64], ...]:
    """Normalised cycloidal motion profile from 0 (``t <= t0``) to 1 (``t >= t1``).

    Parameters
    ----------
    t : array_like, shape (N,)
        Times [s].
    t0, t1 : float
        Start and end of the motion [s], ``t1 > t0``.

    Returns
    -------
    s, s_dot, s_ddot, s_dddot : ndarray, shape (N,)
        Profile [-] and its derivatives [1/s, 1/s^2, 1/s^3]. The jerk is discontinuous at
        ``t0`` and ``t1``; it takes its interior value on the closed interval ``[t0, t1]``.
    """
    if not t1 > t0:
        raise ValueError(f'segment end t1 = {t1} must be after its start t0 = {t0}')
    t = np.asarray(t, dtype=np.float64)
    duration = t1 - t0
    tau = np.clip((t - t0) / duration, 0.0, 1.0)
    inside = (t >= t0) & (t <= t1)
    two_pi = 2.0 * math.pi
    sin_ = np.sin(two_pi * tau)
    cos_ = np.cos(two_pi * tau)
    s = tau - sin_ / two_pi
    s_dot = (1.0 - cos_) / duration
    s_ddot = two_pi * sin_ / duration ** 2
    s_dddot = np.where(inside, two_pi ** 2 * cos_ / duration ** 3, 0.0)
    return s, s_dot, s_ddot, s_dddot


def segment(t: ArrayLike, t0: float, t1: float, q0: ArrayLike, R0: ArrayLike, dq: ArrayLike,
            rotvec: ArrayLike) -> Trajectory:
    """General 6-dof move with a cycloidal profile (zero velocity/acceleration at both ends).

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times [s] (any rate, any spacing).
    t0, t1 : float
        Start and end of the motion [s]; the platform rests at the start pose before ``t0``
        and at the end pose after ``t1``.
    q0 : array_like, shape (3,)
        Start position of the mass centre, world frame [m].
    R0 : array_like, shape (3, 3)
        Start ``platform_to_world`` rotation.
    dq : array_like, shape (3,)
        Translation of the mass centre, world frame [m].
    rotvec : array_like, shape (3,)
        Rotation (axis times angle, fixed axis in the world frame) [rad]:
        ``R(t) = exp(s(t) [rotvec]x) R0``.

    Returns
    -------
    Trajectory
    """
    t_arr = np.asarray(t, dtype=np.float64)
    if t_arr.ndim != 1:
        raise ValueError(f't must have shape (N,), got {t_arr.shape}')
    q0_ = _vec3('q0', q0)
    dq_ = _vec3('dq', dq)
    phi = _vec3('rotvec', rotvec)
    R0_ = np.asarray(R0, dtype=np.float64)
    if R0_.shape != (3, 3):
        raise ValueError(f'R0 must have shape (3, 3), got {R0_.shape}')
    s, s1, s2, s3 = cycloidal_profile(t_arr, t0, t1)
    return Trajectory(
        t=t_arr, q=q0_ + s[:, None] * dq_, q_dot=s1[:, None] * dq_, q_ddot=s2[:, None] * dq_,
        q_dddot=s3[:, None] * dq_, R=rotvec_to_matrix(s[:, None] * phi) @ R0_,
        omega=s1[:, None] * phi, omega_dot=s2[:, None] * phi, omega_ddot=s3[:, None] * phi,
    )


def hold(t: ArrayLike, q: ArrayLike, R: ArrayLike) -> Trajectory:
    """Static pose at the given times (all rates zero).

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times [s].
    q : array_like, shape (3,)
        Mass-centre position, world frame [m].
    R : array_like, shape (3, 3)
        ``platform_to_world`` rotation.

    Returns
    -------
    Trajectory
    """
    t_arr = np.asarray(t, dtype=np.float64)
    if t_arr.ndim != 1:
        raise ValueError(f't must have shape (N,), got {t_arr.shape}')
    R_ = np.asarray(R, dtype=np.float64)
    if R_.shape != (3, 3):
        raise ValueError(f'R must have shape (3, 3), got {R_.shape}')
    n = t_arr.shape[0]
    zero = np.zeros((n, 3))
    return Trajectory(t=t_arr, q=np.tile(_vec3('q', q), (n, 1)), q_dot=zero, q_ddot=zero.copy(),
                      q_dddot=zero.copy(), R=np.tile(R_, (n, 1, 1)), omega=zero.copy(),
                      omega_dot=zero.copy(), omega_ddot=zero.copy())


def compose(outer: Trajectory, inner: Trajectory) -> Trajectory:
    """Superpose two trajectories sampled at the same times.

    ``q = q_outer + q_inner`` and ``R = R_outer @ R_inner``, with the rates of the product
    (world-frame angular velocities ``w_o``, ``w_i``; ``v = R_outer w_i``)::

        omega      = w_o + v
        omega_dot  = a_o + w_o x v + R_outer a_i
        omega_ddot = j_o + a_o x v + w_o x (w_o x v) + 2 w_o x (R_outer a_i) + R_outer j_i

    Build the inner moves with ``q0 = 0`` and ``R0 = I`` so that they act as offsets;
    segments with disjoint time windows then play one after the other.

    Parameters
    ----------
    outer, inner : Trajectory
        Same sample times.

    Returns
    -------
    Trajectory
    """
    if outer.t.shape != inner.t.shape or not np.array_equal(outer.t, inner.t):
        raise ValueError('compose: both trajectories must have the same sample times')
    Ro = outer.R
    wo, ao, jo = outer.omega, outer.omega_dot, outer.omega_ddot
    v = np.einsum('nij,nj->ni', Ro, inner.omega)
    ra = np.einsum('nij,nj->ni', Ro, inner.omega_dot)
    rj = np.einsum('nij,nj->ni', Ro, inner.omega_ddot)
    return Trajectory(
        t=outer.t, q=outer.q + inner.q, q_dot=outer.q_dot + inner.q_dot,
        q_ddot=outer.q_ddot + inner.q_ddot, q_dddot=outer.q_dddot + inner.q_dddot,
        R=Ro @ inner.R, omega=wo + v, omega_dot=ao + np.cross(wo, v) + ra,
        omega_ddot=(jo + np.cross(ao, v) + np.cross(wo, np.cross(wo, v))
                    + 2.0 * np.cross(wo, ra) + rj),
    )


def height_for_leg_angle(mech: Mechanism, beta: float = PAPER_START_BETA) -> float:
    """Mass-centre height of a level platform at which the legs have elevation ``beta``.

    Parameters
    ----------
    mech : Mechanism
        Geometry (either layout: at a level pose both give the same legs).
    beta : float
        Leg elevation above the floor [rad], in (0, pi/2].

    Returns
    -------
    float
        ``l_i sin(beta) - p^i_z`` [m], averaged over the legs (exact for every leg when
        the legs and attachment heights are equal, as in the paper).
    """
    if not 0.0 < beta <= math.pi / 2:
        raise ValueError(f'beta must be in (0, pi/2] [rad], got {beta}')
    return float(np.mean(mech.leg_length * math.sin(beta) - mech.attach_platform[:, 2]))


def _paper(mech: Mechanism, rate_hz: float, duration: float, dq: tuple[float, ...],
           rotvec: tuple[float, ...]) -> Trajectory:
    t = sample_times(rate_hz, duration)
    q0 = np.array([0.0, 0.0, height_for_leg_angle(mech)])
    return segment(t, 1.0, 3.0, q0, np.eye(3), dq, rotvec)


def paper_maneuver_1(mech: Mechanism, rate_hz: float = 1000.0,
                     duration: float = 4.0) -> Trajectory:
    """Paper maneuver 1 (section 4.1): pure translation by (1, 1, 0.04) m from t = 1 s to 3 s.

    Starts level at the origin of the floor plane at the height where the legs stand at
    48.6 deg; at the end (``z`` up 0.04 m) the ball_top leg angle is 71.8 deg.

    Parameters
    ----------
    mech : Mechanism
        Geometry (sets the start height).
    rate_hz : float
        Sample rate [Hz].
    duration : float
        Trajectory length [s] from t = 0 (a duration below 3 s ends mid-move).

    Returns
    -------
    Trajectory
    """
    return _paper(mech, rate_hz, duration, (1.0, 1.0, 0.04), (0.0, 0.0, 0.0))


def paper_maneuver_2(mech: Mechanism, rate_hz: float = 1000.0,
                     duration: float = 4.0) -> Trajectory:
    """Paper maneuver 2 (section 4.2): pure rotation by 0.4 rad (22.9 deg) about +n3, 1 s-3 s.

    Same start pose as :func:`paper_maneuver_1`; the height stays constant.

    Parameters
    ----------
    mech : Mechanism
        Geometry (sets the start height).
    rate_hz : float
        Sample rate [Hz].
    duration : float
        Trajectory length [s] from t = 0.

    Returns
    -------
    Trajectory
    """
    return _paper(mech, rate_hz, duration, (0.0, 0.0, 0.0), (0.0, 0.0, 0.4))


def _vec3(name: str, value: ArrayLike) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,):
        raise ValueError(f'{name} must have shape (3,), got {arr.shape}')
    return arr
