"""Inverse dynamics of the synchro-drive AGV (paper section 3.2, eqs 29-38).

Model
-----
Four rigid bodies per AGV: three wheels (j = 1..3) and the body (j = 4). The body keeps a
fixed orientation and moves with b_dot; every wheel centre, fixed to the body, moves with
b_dot too. One drive motor spins all wheels at theta_dot (``drive_rate``); one steer motor
turns all of them about vertical axes through the wheel centres at ``steer_rate``. The
generalised speeds are theta_vec_dot = (theta_dot, steer_rate).

With u = (cos steer_angle, sin steer_angle, 0) the rolling direction, k = n3 and
e = k x u the wheel axle, rolling without slip gives (eq 31, REP 103 form)::

    wheel j:  omega_j = e theta_dot + k steer_rate,   c_j_dot = r u theta_dot
    body:     omega_4 = 0,                            c_4_dot = r u theta_dot

so the twist map T (twists t_j = [omega_j; c_j_dot] stacked) has the columns
``[e; r u]*3 + [0; r u]`` for theta_dot and ``[k; 0]*3 + [0; 0]`` for steer_rate. The
paper's T carries ``-r f`` and psi_dot; its f is -u and its psi_dot is -steer_rate.

The joint torques follow from eq 38 with the external wrench w_ext = leg force at b_i
(plus gravity)::

    tau = T^T (M t_dot + W M t - w_ext)

(:func:`agv_inverse_dynamics_newton_euler`; :func:`newton_euler_joint_torques` is the part
that does not know the AGV type, so another drive swaps in its own T and M). Working it
out gives the closed form used by :func:`agv_inverse_dynamics`::

    tau_theta = 3 I_a theta_ddot + r m_tot (u . b_ddot) - r (u . f_leg)
    tau_psi   = 3 I_d steer_acceleration

with I_a, I_d the axial and diametral wheel inertias and m_tot = body + 3 wheels. The
gyroscopic terms of the wheels, -I_a theta_dot steer_rate u and
(I_d - I_a) theta_dot steer_rate u, are along u and cancel in the projections on e and k.

Sign conventions
----------------
* ``drive_torque`` tau_theta [N m] is the torque of the drive motor referred to the wheel
  axles (motor torque times gear ratio, summed over the three wheels), positive in the
  sense of +drive_rate, i.e. pushing the AGV along +u.
* ``steer_torque`` tau_psi [N m] is the steer motor torque referred to the steering axes,
  positive about +n3, i.e. driving +steer_rate. (The paper's psi runs the other way:
  its tau_psi is -steer_torque.)
* ``leg_force`` is the force the leg applies to its AGV at b_i, world [N]; f_z < 0 while
  the leg pushes down. A leg force along +u must be resisted by a negative drive torque:
  at rest the holding torque is ``-r u . f_leg`` (:func:`holding_torque`).

What does no work along T
-------------------------
Gravity and the vertical leg force act along n3, normal to every column of T; the moment
the leg may apply to the AGV body through the ``ball_top`` revolute joint is a
constraint load on a body whose orientation is fixed (omega_4 = 0 in T), as are the
wheel-ground contact forces (rolling without slip) and the steering bearings: T^T drops
all of them (eq 36). They matter for traction and tipping, not for the motor torques.
Rolling resistance, tyre scrub torque and motor friction are not modelled.

Where the AGV moves slower than ``hold_speed`` the heading is held (see
:mod:`agvpm_agv.kinematics`); T^T then keeps only the part of b_ddot along u, which is
what a synchro drive can produce.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .kinematics import AgvMotion
from .params import AgvParams

__all__ = [
    'AgvTorques',
    'agv_inverse_dynamics',
    'agv_inverse_dynamics_newton_euler',
    'drive_inertia',
    'holding_torque',
    'newton_euler_joint_torques',
    'steer_inertia',
    'synchro_drive_mass_matrix',
    'synchro_drive_twist_map',
]

FloatArray = NDArray[np.float64]

#: standard gravity, world [m/s^2]; does no work along T, kept for completeness of eq 38
GRAVITY = (0.0, 0.0, -9.81)


@dataclasses.dataclass(frozen=True)
class AgvTorques:
    """Motor torques of synchro-drive AGVs, batch shape S.

    Attributes
    ----------
    drive_torque : ndarray, shape S
        tau_theta, drive motor torque at the wheel axles, positive along +drive_rate [N m].
    steer_torque : ndarray, shape S
        tau_psi, steer motor torque at the steering axes, positive about +n3 (driving
        +steer_rate) [N m].
    """

    drive_torque: FloatArray
    steer_torque: FloatArray


def drive_inertia(params: AgvParams) -> float:
    """Inertia reflected to the drive axis, 3 I_a + r^2 m_tot [kg m^2].

    tau_theta = drive_inertia * theta_ddot - r u . f_leg for motion along u (straight or
    curved: the curvature term is normal to u).
    """
    r = params.wheel_radius
    return 3.0 * params.axial_inertia + r * r * params.total_mass


def steer_inertia(params: AgvParams) -> float:
    """Inertia reflected to the steer axis, 3 I_d [kg m^2] (tau_psi = 3 I_d d2 steer/dt2)."""
    return 3.0 * params.diametral_inertia


def _vector(name: str, value: ArrayLike, shape: tuple[int, ...]) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape[-1:] != (3,):
        raise ValueError(f'{name} must have a last axis of size 3, got {arr.shape}')
    if arr.shape[:-1] == shape:
        return arr
    try:
        return np.broadcast_to(arr, shape + (3,))
    except ValueError as exc:
        raise ValueError(
            f'{name} of shape {arr.shape} does not match the motion shape {shape}'
        ) from exc


# Up to this many AGVs (one sample of the controller) the torques are computed on Python
# floats, where numpy's per-call overhead would dominate; the same IEEE operations in the
# same order, with numpy's cos and sin, give the same results.
_FLOAT_AGVS = 16
# Elements (samples x AGVs) per chunk of the array form.
_CHUNK_ELEMENTS = 3 * 4096


_LAST_COEFFICIENTS: tuple[AgvParams | None, tuple[float, float, float, float]] = (
    None, (0.0, 0.0, 0.0, 0.0))


def _coefficients(params: AgvParams) -> tuple[float, float, float, float]:
    """3 I_a, r m_tot, r and 3 I_d of the closed form; the last parameter set is remembered
    (parameters are frozen)."""
    global _LAST_COEFFICIENTS
    last_params, last = _LAST_COEFFICIENTS
    if last_params is params:
        return last
    r = params.wheel_radius
    coefficients = (3.0 * params.axial_inertia, r * params.total_mass, r, steer_inertia(params))
    _LAST_COEFFICIENTS = (params, coefficients)
    return coefficients


def _drive_torque_one(ux: float, uy: float, drive_acc: float, a: Sequence[float],
                      f: Sequence[float], c_acc: float, c_mass: float, r: float) -> float:
    """The drive torque of one AGV (closed form of eq 38) from ``(ux, uy) = (cos, sin)`` of
    its steer angle, on floats and compiled: NaN where the acceleration ``a`` or the leg
    force ``f`` (3 components) is not finite in z (their marking of an unreachable leg)."""
    u_a = ux * a[0] + uy * a[1]
    if not math.isfinite(a[2]):
        u_a = math.nan
    u_f = ux * f[0] + uy * f[1]
    if not math.isfinite(f[2]):
        u_f = math.nan
    return c_acc * drive_acc + c_mass * u_a - r * u_f


def _torques_floats(angle: FloatArray, drive_acc: FloatArray, steer_acc: FloatArray,
                    a: FloatArray, f: FloatArray, c_acc: float, c_mass: float, r: float,
                    c_steer: float) -> AgvTorques:
    """The closed form of :func:`agv_inverse_dynamics` for a few AGVs on Python floats."""
    shape = angle.shape
    n = angle.size
    cos = np.cos(angle).ravel().tolist()
    sin = np.sin(angle).ravel().tolist()
    acc = a.reshape(n, 3).tolist()
    force = f.reshape(n, 3).tolist()
    out = [_drive_torque_one(ux, uy, dacc, ai, fi, c_acc, c_mass, r)
           for ux, uy, dacc, ai, fi in zip(cos, sin, drive_acc.ravel().tolist(), acc, force,
                                           strict=True)]
    out += [c_steer * x for x in steer_acc.ravel().tolist()]
    tau = np.array(out).reshape((2,) + shape)
    return AgvTorques(drive_torque=tau[0], steer_torque=tau[1])


def agv_inverse_dynamics(
    params: AgvParams, motion: AgvMotion, b_ddot: ArrayLike, leg_force: ArrayLike
) -> AgvTorques:
    """Drive and steer torques of synchro-drive AGVs, closed form of eq 38.

    Parameters
    ----------
    params : AgvParams
        Wheel radius, masses and inertias.
    motion : AgvMotion
        Wheel motion from :func:`agvpm_agv.agv_ik`, fields of shape S (e.g. (N, 3)).
    b_ddot : array_like, shape S + (3,)
        Acceleration of the AGV reference point b_i, world [m/s^2].
    leg_force : array_like, shape S + (3,)
        Force the leg applies to the AGV at b_i, world [N] (f_z < 0 pushing down).

    Returns
    -------
    AgvTorques
        Fields of shape S [N m]::

            tau_theta = 3 I_a theta_ddot + r m_tot (u . b_ddot) - r (u . leg_force)
            tau_psi   = 3 I_d steer_acceleration

    Notes
    -----
    Equals :func:`agv_inverse_dynamics_newton_euler` (the T^T form of eq 38). The vertical
    leg force, gravity and any leg moment do no work along T and do not appear. NaN where
    ``motion.steer_angle`` is NaN (heading unknown).
    """
    angle = np.asarray(motion.steer_angle, dtype=np.float64)
    shape = angle.shape
    a = _vector('b_ddot', b_ddot, shape)
    f = _vector('leg_force', leg_force, shape)
    c_acc, c_mass, r, c_steer = _coefficients(params)
    drive_acc = np.asarray(motion.drive_acceleration, dtype=np.float64)
    steer_acc = np.asarray(motion.steer_acceleration, dtype=np.float64)
    if angle.size <= _FLOAT_AGVS:
        return _torques_floats(angle, drive_acc, steer_acc, a, f, c_acc, c_mass, r, c_steer)
    tau_theta = np.empty_like(angle)  # the layout of the motion (AGV-major from agv_ik)
    # chunks along the leading (time) axis keep the temporaries in the cache
    step = max(1, _CHUNK_ELEMENTS // max(1, angle[:1].size))
    for i0 in range(0, shape[0], step):
        block = slice(i0, i0 + step)
        _drive_torque(angle[block], drive_acc[block], a[block], f[block], c_acc, c_mass, r,
                      tau_theta[block])
    tau_psi = c_steer * steer_acc
    return AgvTorques(drive_torque=tau_theta, steer_torque=tau_psi)


def _drive_torque(angle: FloatArray, drive_acc: FloatArray, a: FloatArray, f: FloatArray,
                  c_acc: float, c_mass: float, r: float, out: FloatArray) -> None:
    """tau_theta of the closed form on arrays, written into ``out``."""
    # u . x with u = (cos, sin, 0) the rolling direction; a non-finite z component makes
    # it NaN, as 0 * z does in the 3-vector dot product.
    cos, sin = np.cos(angle), np.sin(angle)
    u_a = cos * a[..., 0]
    u_f = cos * f[..., 0]
    np.multiply(sin, a[..., 1], out=cos)
    u_a += cos
    np.multiply(sin, f[..., 1], out=cos)
    u_f += cos
    for dot, z in ((u_a, a[..., 2]), (u_f, f[..., 2])):
        bad = ~np.isfinite(z)
        if bad.any():
            dot[bad] = np.nan
    np.multiply(c_acc, drive_acc, out=out)
    u_a *= c_mass
    out += u_a
    u_f *= r
    out -= u_f


def holding_torque(
    params: AgvParams, steer_angle: ArrayLike, leg_force: ArrayLike
) -> FloatArray:
    """Drive torque that keeps a stationary AGV in place against a leg force.

    Parameters
    ----------
    params : AgvParams
        Wheel radius.
    steer_angle : array_like, shape S
        Held wheel heading, REP 103 [rad].
    leg_force : array_like, shape S + (3,)
        Force the leg applies to the AGV at b_i, world [N].

    Returns
    -------
    ndarray, shape S
        tau_theta = -r u . leg_force [N m]. Only the horizontal component along the
        heading needs the motor; the component along the axle e is taken by the wheel-ground
        contact (friction) and the vertical one by the normal forces. This is why the paper
        (section 4.1) finds a non-zero drive torque for AGVs at rest.
    """
    angle = np.asarray(steer_angle, dtype=np.float64)
    f = _vector('leg_force', leg_force, angle.shape)
    u_dot_f = np.cos(angle) * f[..., 0] + np.sin(angle) * f[..., 1]
    return np.asarray(-params.wheel_radius * u_dot_f, dtype=np.float64)


# --- eq 38 in T^T form ------------------------------------------------------------------


def synchro_drive_twist_map(params: AgvParams, steer_angle: ArrayLike) -> FloatArray:
    """Twist map T of eq 31 for the synchro drive (REP 103 steer angle).

    Parameters
    ----------
    params : AgvParams
        Wheel radius.
    steer_angle : array_like, shape S
        Wheel heading, REP 103 [rad].

    Returns
    -------
    ndarray, shape S + (4, 6, 2)
        T[..., j, :, c]: twist [omega; c_dot] (world, [rad/s; m/s]) of body j (wheels 0-2,
        body 3) per unit of generalised speed c (0: drive_rate, 1: steer_rate).
    """
    angle = np.asarray(steer_angle, dtype=np.float64)
    r = params.wheel_radius
    cos, sin, zero = np.cos(angle), np.sin(angle), np.zeros_like(angle)
    e = np.stack([-sin, cos, zero], axis=-1)
    u = np.stack([cos, sin, zero], axis=-1)
    k = np.stack([zero, zero, zero + 1.0], axis=-1)
    t_mat = np.zeros(angle.shape + (4, 6, 2))
    t_mat[..., :3, 0:3, 0] = e[..., None, :]
    t_mat[..., :, 3:6, 0] = r * u[..., None, :]
    t_mat[..., :3, 0:3, 1] = k[..., None, :]
    return t_mat


def synchro_drive_mass_matrix(params: AgvParams, steer_angle: ArrayLike) -> FloatArray:
    """Mass matrices M_j of eq 29 for the four bodies, world frame.

    Parameters
    ----------
    params : AgvParams
        Masses and wheel inertias.
    steer_angle : array_like, shape S
        Wheel heading, REP 103 [rad] (orients the wheel inertia tensors).

    Returns
    -------
    ndarray, shape S + (4, 6, 6)
        ``blockdiag(I_j, m_j 1)``; wheel inertia ``I_a e e^T + I_d (1 - e e^T)`` (disc
        symmetric about its axle e). The body does not rotate; its rotational block is
        left zero (it never multiplies a non-zero angular velocity).
    """
    angle = np.asarray(steer_angle, dtype=np.float64)
    e = np.stack([-np.sin(angle), np.cos(angle), np.zeros_like(angle)], axis=-1)
    eet = e[..., :, None] * e[..., None, :]
    i_a, i_d = params.axial_inertia, params.diametral_inertia
    wheel_inertia = i_a * eet + i_d * (np.eye(3) - eet)
    m = np.zeros(angle.shape + (4, 6, 6))
    m[..., :3, 0:3, 0:3] = wheel_inertia[..., None, :, :]
    m[..., :3, 3:6, 3:6] = params.wheel_mass * np.eye(3)
    m[..., 3, 3:6, 3:6] = params.body_mass * np.eye(3)
    return m


def newton_euler_joint_torques(
    t_map: ArrayLike,
    mass: ArrayLike,
    twist: ArrayLike,
    twist_dot: ArrayLike,
    wrench_ext: ArrayLike,
) -> FloatArray:
    """Generalised actuator forces tau = T^T (M t_dot + W M t - w_ext) (eqs 30-38).

    Independent of the vehicle type: a different AGV provides its own T and M.

    Parameters
    ----------
    t_map : array_like, shape S + (B, 6, C)
        Twist map T (eq 31): twist of each of the B bodies per generalised speed.
    mass : array_like, shape S + (B, 6, 6)
        Mass matrices ``blockdiag(I_j, m_j 1)`` about the mass centres, world [kg m^2, kg].
    twist : array_like, shape S + (B, 6)
        t_j = [omega_j; c_j_dot], world [rad/s; m/s].
    twist_dot : array_like, shape S + (B, 6)
        d t_j / dt, world [rad/s^2; m/s^2].
    wrench_ext : array_like, shape S + (B, 6)
        External working wrench w^wc on each body, [moment about c_j; force], world
        [N m; N]. Constraint wrenches need not be given (eq 36).

    Returns
    -------
    ndarray, shape S + (C,)
        tau_mot (eq 38) in the units of the generalised speeds (N m for angles).
    """
    t_map = np.asarray(t_map, dtype=np.float64)
    mass = np.asarray(mass, dtype=np.float64)
    twist = np.asarray(twist, dtype=np.float64)
    twist_dot = np.asarray(twist_dot, dtype=np.float64)
    m_t = np.einsum('...ij,...j->...i', mass, twist)
    omega = twist[..., 0:3]
    w_m_t = np.concatenate([np.cross(omega, m_t[..., 0:3]), np.zeros_like(omega)], axis=-1)
    residual = np.einsum('...ij,...j->...i', mass, twist_dot) + w_m_t - wrench_ext
    return np.asarray(np.einsum('...bic,...bi->...c', t_map, residual), dtype=np.float64)


def agv_inverse_dynamics_newton_euler(
    params: AgvParams,
    motion: AgvMotion,
    b_ddot: ArrayLike,
    leg_force: ArrayLike,
    leg_moment: ArrayLike | None = None,
    gravity: ArrayLike = GRAVITY,
) -> AgvTorques:
    """Drive and steer torques from eq 38 in its T^T form, for checking and re-use.

    Parameters
    ----------
    params : AgvParams
        Wheel radius, masses and inertias.
    motion : AgvMotion
        Wheel motion, fields of shape S.
    b_ddot : array_like, shape S + (3,)
        Acceleration of b_i, world [m/s^2]; the translational twist rate of all four bodies.
    leg_force : array_like, shape S + (3,)
        Force the leg applies to the AGV body at b_i, world [N].
    leg_moment : array_like, shape S + (3,), optional
        Moment the leg applies to the AGV body (``ball_top`` revolute), world [N m].
        A constraint load on the fixed-orientation body: no effect along T.
    gravity : array_like, shape (3,)
        Gravitational acceleration, world [m/s^2]; normal to T, no effect.

    Returns
    -------
    AgvTorques
        Fields of shape S [N m]; equal to :func:`agv_inverse_dynamics`.
    """
    shape = np.shape(motion.steer_angle)
    a = _vector('b_ddot', b_ddot, shape)
    f = _vector('leg_force', leg_force, shape)
    n_leg = np.zeros(shape + (3,)) if leg_moment is None else _vector(
        'leg_moment', leg_moment, shape)
    g = np.asarray(gravity, dtype=np.float64)

    angle = np.asarray(motion.steer_angle, dtype=np.float64)
    theta_dot = np.asarray(motion.drive_rate, dtype=np.float64)
    steer_rate = np.asarray(motion.steer_rate, dtype=np.float64)
    t_map = synchro_drive_twist_map(params, angle)
    mass = synchro_drive_mass_matrix(params, angle)
    speeds = np.stack([theta_dot, steer_rate], axis=-1)
    twist = np.einsum('...bic,...c->...bi', t_map, speeds)

    # t_dot: wheel omega_dot = theta_ddot e + theta_dot e_dot + steer_acc k with
    # e_dot = steer_rate k x e = -steer_rate u; every body translates with b_ddot.
    u = motion.rolling_direction
    e = motion.axle_direction
    k = np.array([0.0, 0.0, 1.0])
    omega_dot = (
        motion.drive_acceleration[..., None] * e
        - (theta_dot * steer_rate)[..., None] * u
        + np.asarray(motion.steer_acceleration)[..., None] * k
    )
    twist_dot = np.zeros(shape + (4, 6))
    twist_dot[..., :3, 0:3] = omega_dot[..., None, :]
    twist_dot[..., :, 3:6] = a[..., None, :]

    masses = np.array([params.wheel_mass] * 3 + [params.body_mass])
    wrench = np.zeros(shape + (4, 6))
    wrench[..., :, 3:6] = masses[:, None] * g
    wrench[..., 3, 3:6] += f
    wrench[..., 3, 0:3] += n_leg
    tau = newton_euler_joint_torques(t_map, mass, twist, twist_dot, wrench)
    return AgvTorques(drive_torque=tau[..., 0], steer_torque=tau[..., 1])
