r"""Platform inverse dynamics: leg forces from the platform motion (paper section 3.1).

Model
-----
The platform is a rigid body (mass m, inertia I about its mass centre, platform frame) carried
by three massless legs of fixed length. Each leg has a ball joint at one end and a revolute
joint at the other:

``ball_top`` (paper 2.1)
    ball at the platform (transmits a force only), revolute at the AGV with its axis
    ``x_leg`` horizontal and fixed in world.
``ball_bottom`` (paper 2.2)
    ball at the AGV (force only), revolute at the platform with its axis ``x_leg`` fixed in
    the platform frame.

Let ``f_i`` be the force leg i applies to the platform (world). A massless leg is in
equilibrium, so it applies ``-f_i`` to its AGV (eq 25: ``f_1 + f_2 = 0``), and the moments at
its two joints balance about either end: the revolute end carries the moment
``n = -r_i x f_i`` to its body (AGV for ``ball_top``, platform for ``ball_bottom``), where
``r_i`` is the leg vector from bottom to top. A revolute joint transmits no moment about its
axis (eq 26), so ``x_leg . (r_i x f_i) = 0``, i.e. ``f_i . y_leg = 0``: in both layouts the
leg force lies in the plane spanned by the leg axis ``z_leg`` and the joint axis ``x_leg``,

.. math:: f_i = a_i z_i + c_i x_i ,

with ``a_i`` the axial force (positive in compression) and ``c_i`` the transverse force along
the joint axis, which bends the leg and loads the revolute with ``-l_i c_i y_leg``.

The platform equations of motion in world, about its mass centre ``q`` (eq 27, 28 corrected):

.. math::

    \sum_i f_i + m g = m \ddot q, \qquad
    \sum_i (s_i \times f_i) = I_w \dot\omega + \omega \times I_w \omega,
    \quad I_w = R I R^T ,

where the lever ``s_i`` is the point of the leg's line of action relative to ``q``:
``s_i = p_abs_i`` for ``ball_top``; for ``ball_bottom`` the revolute moment
``-r_i x f_i`` is added to ``p_abs_i x f_i``, which makes ``s_i = p_abs_i - r_i = b_i - q``:
the whole leg-and-platform assembly is loaded only through the three balls on the AGVs.

Where the paper is wrong or vague, and what is done here
---------------------------------------------------------
* Eq 27 omits gravity; it is included (``PlatformParams.gravity``, world).
* Eq 28 writes the moment of the legs as ``-sum p_abs x f_2`` for both layouts. For
  ``ball_bottom`` the revolute at the platform also transmits ``r_i x f`` (f = force on the
  AGV), so eq 28 as printed is wrong for that layout: the lever is ``b_i - q``.
* Eq 28 equates a world-frame moment to ``R (I w_dot + w x I w)`` with body-frame rates; this
  is consistent, but here the rates are in world (contract), so the right-hand side is
  ``I_w w_dot + w x I_w w``.
* Eq 26 uses ``[r x R_i^T f]_x`` with the leg frame; the same condition is written here in
  world as ``f . y_leg = 0`` (equivalent, because ``r`` is along ``z_leg``).
* The paper's mu is ``|f_xy| / f_z`` with the sign of ``f_z`` unstated; here mu uses the
  normal force ``-f_z`` of the force on the AGV (positive when the leg pushes down), and a
  sample with normal force <= 0 is flagged as lift-off with ``mu = inf``.
* The claim of 4.1 that the two layouts behave identically under pure translation holds for
  the kinematics (same ``b``, ``r``, joint axes) but not for the forces: the levers differ
  (``p_abs`` vs ``b - q``), so whenever the transverse forces ``c_i`` are not zero the leg
  forces differ. Under pure translation both layouts share the same axial/transverse basis,
  and the difference of their moment equations is ``sum_i l_i c_i y_i``, which is zero only
  when ``c = 0``, e.g. static symmetric poses. See ``test_pure_translation_layouts_differ``.

Solution method (closed form, no matrix factorisation)
------------------------------------------------------
For leg i let j, k be the other two legs. Two lines are reciprocal to all four possible force
lines of legs j and k: ``E_i``, through the two levers ``s_j`` and ``s_k``, and ``M_i``, the
intersection of the force planes of legs j and k (planes through ``s`` with normal
``y_leg``). Taking moments of the platform wrench about ``E_i`` and about ``M_i`` eliminates
legs j and k and leaves a 2x2 system in ``(a_i, c_i)`` per leg. This is exact (the two lines
span the reciprocal complement of legs j, k whenever the 6x6 leg-force matrix is regular) and
cheap: cross products only. The same rows give ``J^-1`` in closed form, so the Frobenius-norm
condition number of the dimensionless 6x6 leg-force matrix ``J_n`` (columns: unit force lines
``[z_i; s_i x z_i / L]`` and ``[x_i; s_i x x_i / L]``, with ``L`` the RMS attachment radius of
the platform) is reported without an SVD.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvpm_dynamics.params import DynamicsLimits, PlatformParams

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

LAYOUTS = ('ball_top', 'ball_bottom')


class MechanismLike(Protocol):
    """What the dynamics needs of ``agvpm_kinematics.Mechanism``."""

    @property
    def layout(self) -> str: ...  # 'ball_top' or 'ball_bottom'

    @property
    def attach_platform(self) -> FloatArray: ...  # (3, 3) p^i, platform frame [m]


class LegGeometry(Protocol):
    """What the dynamics needs of ``agvpm_kinematics.PlatformIK`` (world frame, (S, 3, 3))."""

    @property
    def p_abs(self) -> FloatArray: ...

    @property
    def r(self) -> FloatArray: ...

    @property
    def x_leg(self) -> FloatArray: ...

    @property
    def y_leg(self) -> FloatArray: ...

    @property
    def z_leg(self) -> FloatArray: ...


@dataclass(frozen=True, eq=False)
class LegForces:
    """Joint loads of the three legs for a batch of shape S.

    Attributes
    ----------
    force_on_agv : ndarray, shape (S..., 3, 3)
        Force each leg applies to its AGV at ``b_i``, world [N] (``f_z < 0`` while pushing
        down).
    moment_on_agv : ndarray, shape (S..., 3, 3)
        Moment each leg applies to its AGV through the revolute (``ball_top``; zero for
        ``ball_bottom``), world [N m]; perpendicular to the joint axis.
    force_on_platform : ndarray, shape (S..., 3, 3)
        Force each leg applies to the platform at its top joint, world [N]
        (``= -force_on_agv``).
    moment_on_platform : ndarray, shape (S..., 3, 3)
        Moment each leg applies to the platform through the revolute (``ball_bottom``; zero
        for ``ball_top``), world [N m].
    axial_force : ndarray, shape (S..., 3)
        ``a_i``: component of ``force_on_platform`` along ``z_leg`` [N], positive in
        compression.
    transverse_force : ndarray, shape (S..., 3)
        ``c_i``: component of ``force_on_platform`` along the joint axis ``x_leg`` [N].
    normal_force : ndarray, shape (S..., 3)
        ``-force_on_agv_z`` [N].
    mu : ndarray, shape (S..., 3)
        Required friction ``|f_xy| / normal_force`` [-]; ``inf`` where ``normal_force <= 0``.
    condition : ndarray, shape (S...)
        Frobenius condition number of the dimensionless leg-force matrix [-]; ``inf`` at a
        force singularity or with unreachable legs.
    ill_conditioned : ndarray of bool, shape (S...)
        ``condition > limits.max_condition`` (or not finite).
    lift_off : ndarray of bool, shape (S..., 3)
        ``normal_force <= 0``: the leg would lift its AGV (or needs it to pull down).
    friction_exceeded : ndarray of bool, shape (S..., 3)
        ``mu > limits.max_mu`` (includes lift-off).
    valid : ndarray of bool, shape (S...)
        All forces finite (legs reachable, matrix regular).
    """

    force_on_agv: FloatArray
    moment_on_agv: FloatArray
    force_on_platform: FloatArray
    moment_on_platform: FloatArray
    axial_force: FloatArray
    transverse_force: FloatArray
    normal_force: FloatArray
    mu: FloatArray
    condition: FloatArray
    ill_conditioned: BoolArray
    lift_off: BoolArray
    friction_exceeded: BoolArray
    valid: BoolArray


# Vectors are handled as component tuples (x, y, z) of contiguous arrays shaped (n, 3 legs) or
# (n, 1): per-component arithmetic is several times faster than strided (..., 3) slices,
# np.cross or small-matrix einsum. Large batches are processed in chunks that stay in cache.
_Vec = tuple[FloatArray, FloatArray, FloatArray]
_CHUNK = 16384

# For leg i the other two legs, in cyclic order.
_J = np.array([1, 2, 0])
_K = np.array([2, 0, 1])


def _legs(a: FloatArray) -> _Vec:
    c = np.ascontiguousarray(np.moveaxis(a, -1, 0))
    return c[0], c[1], c[2]


def _cross(a: _Vec, b: _Vec) -> _Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a: _Vec, b: _Vec) -> FloatArray:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _take(a: _Vec, legs: NDArray[np.intp]) -> _Vec:
    return a[0][:, legs], a[1][:, legs], a[2][:, legs]


def _matvec(m: FloatArray, v: _Vec) -> _Vec:
    """``m v`` for m (n, 3, 3) or (3, 3) and v components (n,)."""
    return tuple(m[..., i, 0] * v[0] + m[..., i, 1] * v[1] + m[..., i, 2] * v[2]
                 for i in range(3))  # type: ignore[return-value]


def _tmatvec(m: FloatArray, v: _Vec) -> _Vec:
    """``m^T v`` for m (n, 3, 3) and v components (n,)."""
    return tuple(m[..., 0, i] * v[0] + m[..., 1, i] * v[1] + m[..., 2, i] * v[2]
                 for i in range(3))  # type: ignore[return-value]


def _wrench(
    params: PlatformParams, R: FloatArray, omega: FloatArray, omega_dot: FloatArray,
    q_ddot: FloatArray,
) -> tuple[_Vec, _Vec]:
    """Components (n,) of m (q_ddot - g) and I_w omega_dot + omega x I_w omega, world."""
    m, g = params.mass, params.gravity
    force = (m * (q_ddot[:, 0] - g[0]), m * (q_ddot[:, 1] - g[1]), m * (q_ddot[:, 2] - g[2]))
    # Euler's equation in the platform frame, then rotated to world:
    # R (I w_b_dot + w_b x I w_b) with w_b = R^T w, w_b_dot = R^T w_dot (R^T R_dot w = 0).
    w_b = _tmatvec(R, (omega[:, 0], omega[:, 1], omega[:, 2]))
    wd_b = _tmatvec(R, (omega_dot[:, 0], omega_dot[:, 1], omega_dot[:, 2]))
    inertia = params.inertia
    i_w, i_wd = _matvec(inertia, w_b), _matvec(inertia, wd_b)
    gyro = _cross(w_b, i_w)
    moment = _matvec(R, (i_wd[0] + gyro[0], i_wd[1] + gyro[1], i_wd[2] + gyro[2]))
    return force, moment


def platform_wrench(
    params: PlatformParams,
    R: ArrayLike,
    omega: ArrayLike,
    omega_dot: ArrayLike,
    q_ddot: ArrayLike,
) -> tuple[FloatArray, FloatArray]:
    """Resultant the legs must apply to the platform (Newton-Euler, eq 27-28 with gravity).

    Parameters
    ----------
    params : PlatformParams
        Mass [kg], inertia (platform frame) [kg m^2], gravity (world) [m/s^2].
    R : array_like, shape (S..., 3, 3)
        ``platform_to_world`` rotation.
    omega, omega_dot : array_like, shape (S..., 3)
        Platform angular velocity and acceleration, world [rad/s, rad/s^2].
    q_ddot : array_like, shape (S..., 3)
        Mass-centre acceleration, world [m/s^2].

    Returns
    -------
    force : ndarray, shape (S..., 3)
        ``m (q_ddot - g)``, world [N].
    moment : ndarray, shape (S..., 3)
        ``I_w omega_dot + omega x I_w omega`` about the mass centre, world [N m],
        ``I_w = R I R^T``.
    """
    arrays = [np.asarray(a, dtype=np.float64) for a in (R, omega, omega_dot, q_ddot)]
    batch = np.broadcast_shapes(arrays[0].shape[:-2], *(a.shape[:-1] for a in arrays[1:]))
    R_, omega_, omega_dot_, q_ddot_ = (
        np.broadcast_to(a, batch + a.shape[-2 if i == 0 else -1:]).reshape(
            (-1,) + a.shape[-2 if i == 0 else -1:])
        for i, a in enumerate(arrays)
    )
    force, moment = _wrench(params, R_, omega_, omega_dot_, q_ddot_)
    return (np.stack(force, axis=-1).reshape(batch + (3,)),
            np.stack(moment, axis=-1).reshape(batch + (3,)))


def characteristic_length(mech: MechanismLike) -> float:
    """Length ``L`` that makes moments comparable to forces: RMS attachment radius [m]."""
    p = np.asarray(mech.attach_platform, dtype=np.float64)
    length = float(np.sqrt(np.mean(np.sum(p * p, axis=-1))))
    return length if length > 0.0 else 1.0


def _solve_chunk(
    params: PlatformParams, ball_top: bool, length: float,
    p_abs: FloatArray, r: FloatArray, x_leg: FloatArray, y_leg: FloatArray,
    R: FloatArray, omega: FloatArray, omega_dot: FloatArray, q_ddot: FloatArray,
    out_force: FloatArray, out_force_agv: FloatArray, out_moment: FloatArray,
    out_axial: FloatArray, out_transverse: FloatArray, out_mu: FloatArray,
    out_condition: FloatArray,
) -> None:
    """Closed-form solution for n samples; writes into the ``out_*`` arrays."""
    force, moment = _wrench(params, R, omega, omega_dot, q_ddot)
    f_w = (force[0][:, None], force[1][:, None], force[2][:, None])
    h_w = (moment[0][:, None], moment[1][:, None], moment[2][:, None])
    rr = _legs(r)
    p = _legs(p_abs)
    s = p if ball_top else (p[0] - rr[0], p[1] - rr[1], p[2] - rr[2])
    y = _legs(y_leg)

    # Normal of the lever triangle; n . f_i is the moment of f_i about the edge s_j s_k.
    e1 = (s[0][:, 1:2] - s[0][:, 0:1], s[1][:, 1:2] - s[1][:, 0:1], s[2][:, 1:2] - s[2][:, 0:1])
    e2 = (s[0][:, 2:3] - s[0][:, 0:1], s[1][:, 2:3] - s[1][:, 0:1], s[2][:, 2:3] - s[2][:, 0:1])
    n = _cross(e1, e2)
    # Edge line E_i through s_j, s_k (Pluecker direction u_e, moment m_e); its moment of the
    # wrench is g_i = u_e . H + m_e . F.
    s_j, s_k = _take(s, _J), _take(s, _K)
    u_e = (s_k[0] - s_j[0], s_k[1] - s_j[1], s_k[2] - s_j[2])
    m_e = _cross(s_j, s_k)
    g = _dot(u_e, h_w) + _dot(m_e, f_w)
    # Line M_i where the force planes y_j . (p - s_j) = 0 and y_k . (p - s_k) = 0 meet:
    # direction u_m = y_j x y_k, moment m_m = h_k y_j - h_j y_k.
    h = _dot(y, s)
    h_j, h_k = h[:, _J], h[:, _K]
    y_j, y_k = _take(y, _J), _take(y, _K)
    u_m = _cross(y_j, y_k)
    m_m = (h_k * y_j[0] - h_j * y_k[0], h_k * y_j[1] - h_j * y_k[1],
           h_k * y_j[2] - h_j * y_k[2])
    k = _dot(u_m, h_w) + _dot(m_m, f_w)
    # Moment of a force f through s_i about M_i is v_i . f.
    u_x_s = _cross(u_m, s)
    v = (u_x_s[0] + m_m[0], u_x_s[1] + m_m[1], u_x_s[2] + m_m[2])
    # Rows n, v_i, y_i: n.f = g, v.f = k, y.f = 0 (eq 26) -> f = (g v x y + k y x n) / det.
    v_x_y = _cross(v, y)
    y_x_n = _cross(y, n)
    with np.errstate(divide='ignore', invalid='ignore'):
        inv_det = 1.0 / _dot(n, v_x_y)
        alpha, beta = g * inv_det, k * inv_det
        f = (alpha * v_x_y[0] + beta * y_x_n[0], alpha * v_x_y[1] + beta * y_x_n[1],
             alpha * v_x_y[2] + beta * y_x_n[2])

        # Frobenius condition of J_n: rows of J_n^-1 for leg i are (v x y) E + (y x n) M over
        # det, with the functionals E = (m_e, L u_e), M = (m_m, L u_m) acting on (F, H / L).
        l2 = length * length
        ee = _dot(m_e, m_e) + l2 * _dot(u_e, u_e)
        mm = _dot(m_m, m_m) + l2 * _dot(u_m, u_m)
        em = _dot(m_e, m_m) + l2 * _dot(u_e, u_m)
        inv_rows = (_dot(v_x_y, v_x_y) * ee + 2.0 * _dot(v_x_y, y_x_n) * em
                    + _dot(y_x_n, y_x_n) * mm) * (inv_det * inv_det)
        # Columns [b; s x b / L] for an orthonormal basis b of the force plane:
        # |s x z|^2 + |s x x|^2 = |s|^2 + (s . y)^2 for unit, orthogonal x, y, z.
        cols = 2.0 + (_dot(s, s) + h * h) / l2
        out_condition[:] = np.sqrt(np.sum(cols, axis=1) * np.sum(inv_rows, axis=1))

        out_axial[:] = _dot(f, rr) / np.sqrt(_dot(rr, rr))
    out_transverse[:] = _dot(f, _legs(x_leg))
    # The revolute end of the leg carries -r x f to its body.
    mom = _cross(rr, f)
    for c in range(3):
        out_force[:, :, c] = f[c]
        np.negative(f[c], out=out_force_agv[:, :, c])
        np.negative(mom[c], out=out_moment[:, :, c])
    # Required friction |f_xy| / normal, normal = f_z of the force on the platform.
    with np.errstate(divide='ignore', invalid='ignore'):
        out_mu[:] = np.sqrt(f[0] * f[0] + f[1] * f[1]) / f[2]
    out_mu[f[2] <= 0.0] = np.inf


def platform_inverse_dynamics(
    mech: MechanismLike,
    params: PlatformParams,
    ik: LegGeometry,
    R: ArrayLike,
    omega: ArrayLike,
    omega_dot: ArrayLike,
    q_ddot: ArrayLike,
    limits: DynamicsLimits | None = None,
) -> LegForces:
    """Leg forces and joint moments that produce a platform motion (paper 3.1, corrected).

    Massless legs; see the module docstring for the derivation and where it departs from the
    paper (gravity, the revolute moment of ``ball_bottom`` in eq 28, world-frame rates).

    Parameters
    ----------
    mech : Mechanism
        Geometry; ``layout`` selects which end carries the revolute, ``attach_platform``
        (3, 3) [m] sets the length scale of the condition number.
    params : PlatformParams
        Platform mass, inertia and gravity.
    ik : PlatformIK
        Position-level platform IK of the same batch: ``p_abs``, ``r``, ``x_leg``, ``y_leg``,
        each shape (S..., 3, 3), world [m] / unit vectors (``z_leg`` is not needed).
    R : array_like, shape (S..., 3, 3)
        ``platform_to_world`` rotation.
    omega, omega_dot : array_like, shape (S..., 3)
        Platform angular velocity [rad/s] and acceleration [rad/s^2], world.
    q_ddot : array_like, shape (S..., 3)
        Mass-centre acceleration, world [m/s^2].
    limits : DynamicsLimits, optional
        Flag thresholds (``max_mu``, ``max_condition``); default ``DynamicsLimits()``.

    Returns
    -------
    LegForces
        Batch shape S is the broadcast of the inputs' leading shapes.
    """
    limits = DynamicsLimits() if limits is None else limits
    if mech.layout not in LAYOUTS:
        raise ValueError(f'unknown layout {mech.layout!r}; expected one of {LAYOUTS}')
    ball_top = mech.layout == 'ball_top'
    legs = [np.asarray(a, dtype=np.float64) for a in (ik.p_abs, ik.r, ik.x_leg, ik.y_leg)]
    R_ = np.asarray(R, dtype=np.float64)
    vecs = [np.asarray(a, dtype=np.float64) for a in (omega, omega_dot, q_ddot)]
    batch = np.broadcast_shapes(*(a.shape[:-2] for a in legs), R_.shape[:-2],
                                *(a.shape[:-1] for a in vecs))
    n_samples = int(np.prod(batch, dtype=np.int64))
    p_abs, r, x_leg, y_leg = (np.broadcast_to(a, batch + (3, 3)).reshape(n_samples, 3, 3)
                              for a in legs)
    R_ = np.broadcast_to(R_, batch + (3, 3)).reshape(n_samples, 3, 3)
    omega_, omega_dot_, q_ddot_ = (np.broadcast_to(a, batch + (3,)).reshape(n_samples, 3)
                                   for a in vecs)
    length = characteristic_length(mech)

    force = np.empty((n_samples, 3, 3))
    force_agv = np.empty((n_samples, 3, 3))
    moment = np.empty((n_samples, 3, 3))
    axial = np.empty((n_samples, 3))
    transverse = np.empty((n_samples, 3))
    mu = np.empty((n_samples, 3))
    condition = np.empty(n_samples)
    for start in range(0, n_samples, _CHUNK):
        c = slice(start, min(start + _CHUNK, n_samples))
        _solve_chunk(params, ball_top, length, p_abs[c], r[c], x_leg[c], y_leg[c], R_[c],
                     omega_[c], omega_dot_[c], q_ddot_[c], force[c], force_agv[c], moment[c],
                     axial[c], transverse[c], mu[c], condition[c])

    condition[~np.isfinite(condition)] = np.inf
    zeros = np.zeros((n_samples, 3, 3))
    moment_on_agv, moment_on_platform = (moment, zeros) if ball_top else (zeros, moment)
    normal = np.ascontiguousarray(force[..., 2])
    lift_off = normal <= 0.0
    valid = np.isfinite(condition) & np.all(np.isfinite(axial) & np.isfinite(transverse), axis=-1)

    def shaped(a: NDArray[Any]) -> NDArray[Any]:
        return a.reshape(batch + a.shape[1:])

    return LegForces(
        force_on_agv=shaped(force_agv),
        moment_on_agv=shaped(moment_on_agv),
        force_on_platform=shaped(force),
        moment_on_platform=shaped(moment_on_platform),
        axial_force=shaped(axial),
        transverse_force=shaped(transverse),
        normal_force=shaped(normal),
        mu=shaped(mu),
        condition=shaped(condition),
        ill_conditioned=shaped(~(condition <= limits.max_condition)),
        lift_off=shaped(lift_off),
        friction_exceeded=shaped(mu > limits.max_mu),
        valid=shaped(valid),
    )
