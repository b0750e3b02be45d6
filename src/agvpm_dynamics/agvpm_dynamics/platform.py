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
  the kinematics (same ``b``, ``r``, joint axes) but not for the forces. Both layouts share
  the force basis ``(z_i, x_i)``, but their moment equations differ by
  ``sum_i r_i x f_i = sum_i l_i c_i y_i``: as soon as the platform accelerates, the legs
  carry transverse forces ``c_i`` and the two layouts need different leg forces. In paper
  maneuver 1 they differ by up to 1.6 N (43 % of the largest component; e.g. the vertical
  load of a ball_bottom AGV swings between 1.0 and 3.8 N, ball_top's between 2.60 and 2.63 N),
  and MuJoCo agrees with each layout's own result. At rest (``c = 0``) they coincide. See
  ``test_pure_translation_same_kinematics_different_forces`` and ``test_mujoco.py``.

Solution method (closed form, no matrix factorisation)
------------------------------------------------------
For leg i let j, k be the other two legs. Two lines are reciprocal to every possible force of
legs j and k: ``E_i`` through their levers ``s_j`` and ``s_k``, and ``M_i`` where their force
planes (through ``s`` with normal ``y_leg``) intersect. Taking moments of the platform wrench
about ``E_i`` and about ``M_i`` eliminates legs j and k and leaves, with eq 26, three linear
equations for ``f_i`` alone: ``n . f_i = g_i``, ``v_i . f_i = k_i``, ``y_i . f_i = 0``
(``n`` the normal of the lever triangle, ``v_i`` the moment arm about ``M_i``), solved by
cross products. This is exact: ``E_i`` and ``M_i`` span the wrenches reciprocal to legs j, k
whenever the 6x6 leg-force matrix is regular. The same rows give ``J^-1`` in closed form, so
the Frobenius-norm condition number of the dimensionless 6x6 leg-force matrix ``J_n``
(columns: unit force lines ``[z_i; s_i x z_i / L]`` and ``[x_i; s_i x x_i / L]``, ``L`` the
RMS attachment radius of the platform) is reported without an SVD. It is infinite at a force
singularity.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvpm_kinematics import compiled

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

    Notes
    -----
    For batches the per-leg arrays are views on component-major storage
    (``force_on_agv[..., i, 0]`` is contiguous over the samples), not C-contiguous blocks;
    use ``np.ascontiguousarray`` where a C layout is needed; they share one memory block,
    which lives as long as any of them does. The unused revolute moment is a zero array
    (``moment_on_platform`` for ``ball_top``, ``moment_on_agv`` otherwise).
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


# --------------------------------------------------------------------------- component algebra
# Written once on components so that the same code runs on numpy arrays of samples (batches,
# processed in cache-sized chunks), on Python floats (one sample, where numpy's per-call
# overhead would dominate) and compiled by numba for large batches (see
# agvpm_kinematics.compiled: tuples only, no lists). Legs are separate variables; a vector is
# a tuple of 3 components. The results of all three are identical bit for bit.
Vec = Sequence[Any]
_CHUNK = 4096
_DEFAULT_LIMITS = DynamicsLimits()
_INF = math.inf


def _cross(a: Vec, b: Vec) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a: Vec, b: Vec) -> Any:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _sub(a: Vec, b: Vec) -> Vec:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _mat_vec(m: Sequence[Any], v: Vec) -> Vec:
    """``M v`` for M given row-major as 9 components."""
    return (m[0] * v[0] + m[1] * v[1] + m[2] * v[2], m[3] * v[0] + m[4] * v[1] + m[5] * v[2],
            m[6] * v[0] + m[7] * v[1] + m[8] * v[2])


def _mat_t_vec(m: Sequence[Any], v: Vec) -> Vec:
    """``M^T v`` for M given row-major as 9 components."""
    return (m[0] * v[0] + m[3] * v[1] + m[6] * v[2], m[1] * v[0] + m[4] * v[1] + m[7] * v[2],
            m[2] * v[0] + m[5] * v[1] + m[8] * v[2])


def _recip_float(x: float) -> float:
    return 1.0 / x if x != 0.0 else (_INF if x == x else math.nan)


def _sqrt_float(x: float) -> float:
    return math.sqrt(x) if x >= 0.0 else math.nan


def _recip_plain(x: Any) -> Any:
    # Arrays only, inside np.errstate(divide='ignore', invalid='ignore'): 1 / 0 -> inf.
    return 1.0 / x


def _wrench_core(mass: float, gravity: Vec, inertia: Sequence[float], R: Sequence[Any],
                 w: Vec, wd: Vec, qdd: Vec) -> tuple[Vec, Vec]:
    """``m (q_ddot - g)`` and ``I_w w_dot + w x I_w w`` (world) from components."""
    force = (mass * (qdd[0] - gravity[0]), mass * (qdd[1] - gravity[1]),
             mass * (qdd[2] - gravity[2]))
    # Euler's equation in the platform frame, rotated to world: with w_b = R^T w,
    # R (I w_b_dot + w_b x I w_b), and w_b_dot = R^T w_dot since R^T R_dot w = w_b x w_b = 0.
    w_b = _mat_t_vec(R, w)
    wd_b = _mat_t_vec(R, wd)
    i_w = _mat_vec(inertia, w_b)
    i_wd = _mat_vec(inertia, wd_b)
    gyro = _cross(w_b, i_w)
    moment = _mat_vec(R, (i_wd[0] + gyro[0], i_wd[1] + gyro[1], i_wd[2] + gyro[2]))
    return force, moment


def _legs_core(s: Sequence[Vec], y: Sequence[Vec], force: Vec, moment: Vec, l2: float,
               recip: Callable[[Any], Any], sqrt: Callable[[Any], Any]
               ) -> tuple[tuple[Vec, Vec, Vec], Any]:
    """Closed-form leg forces on the platform and the condition number (module docstring).

    ``s``: levers (3 legs), ``y``: force-plane normals ``y_leg``; ``force``, ``moment``: the
    wrench the legs must apply about the mass centre; ``l2``: squared length scale.
    Written out on components, with tuples only (no lists): the same code runs on floats, on
    arrays and compiled (:mod:`agvpm_kinematics.compiled`).
    """
    s0, s1, s2 = s[0], s[1], s[2]
    y0, y1, y2 = y[0], y[1], y[2]
    # n . f_i is the moment of f_i about the edge line s_j s_k (the same normal for every i).
    e1x, e1y, e1z = s1[0] - s0[0], s1[1] - s0[1], s1[2] - s0[2]
    e2x, e2y, e2z = s2[0] - s0[0], s2[1] - s0[1], s2[2] - s0[2]
    n = (e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x)
    h0 = y0[0] * s0[0] + y0[1] * s0[1] + y0[2] * s0[2]
    h1 = y1[0] * s1[0] + y1[1] * s1[1] + y1[2] * s1[2]
    h2 = y2[0] * s2[0] + y2[1] * s2[1] + y2[2] * s2[2]
    f0, rows0, cols0 = _one_leg(s0, s1, s2, y0, y1, y2, h0, h1, h2, n, force, moment, l2, recip)
    f1, rows1, cols1 = _one_leg(s1, s2, s0, y1, y2, y0, h1, h2, h0, n, force, moment, l2, recip)
    f2, rows2, cols2 = _one_leg(s2, s0, s1, y2, y0, y1, h2, h0, h1, n, force, moment, l2, recip)
    return (f0, f1, f2), sqrt((cols0 + cols1 + cols2) * (rows0 + rows1 + rows2))


def _one_leg(si: Vec, sj: Vec, sk: Vec, yi: Vec, yj: Vec, yk: Vec, hi: Any, hj: Any, hk: Any,
             n: Vec, force: Vec, moment: Vec, l2: float, recip: Callable[[Any], Any]
             ) -> tuple[Vec, Any, Any]:
    """Force of leg i (the others j, k) and its terms of the condition number."""
    fx, fy, fz = force
    hx, hy, hz = moment
    nx, ny, nz = n
    six, siy, siz = si
    sjx, sjy, sjz = sj
    skx, sky, skz = sk
    yix, yiy, yiz = yi
    yjx, yjy, yjz = yj
    ykx, yky, ykz = yk
    # Edge line E_i through s_j, s_k: Pluecker direction u_e and moment m_e. The moment
    # of the wrench about a line (u, m) is u . H + m . F.
    uex, uey, uez = skx - sjx, sky - sjy, skz - sjz
    mex = sjy * skz - sjz * sky
    mey = sjz * skx - sjx * skz
    mez = sjx * sky - sjy * skx
    g = uex * hx + uey * hy + uez * hz + (mex * fx + mey * fy + mez * fz)
    # Line M_i where the force planes y_j . (p - s_j) = 0 and y_k . (p - s_k) = 0 meet:
    # direction y_j x y_k, moment h_k y_j - h_j y_k.
    umx = yjy * ykz - yjz * yky
    umy = yjz * ykx - yjx * ykz
    umz = yjx * yky - yjy * ykx
    mmx, mmy, mmz = hk * yjx - hj * ykx, hk * yjy - hj * yky, hk * yjz - hj * ykz
    kk = umx * hx + umy * hy + umz * hz + (mmx * fx + mmy * fy + mmz * fz)
    # The moment of a force f through s_i about M_i is v . f, v = u_m x s_i + m_m.
    vx = umy * siz - umz * siy + mmx
    vy = umz * six - umx * siz + mmy
    vz = umx * siy - umy * six + mmz
    # n . f = g, v . f = kk, y . f = 0 (eq 26)  ->  f = (g v x y + kk y x n) / det.
    wx, wy, wz = vy * yiz - vz * yiy, vz * yix - vx * yiz, vx * yiy - vy * yix    # v x y
    tx, ty, tz = yiy * nz - yiz * ny, yiz * nx - yix * nz, yix * ny - yiy * nx    # y x n
    inv_det = recip(nx * wx + ny * wy + nz * wz)
    a, b = g * inv_det, kk * inv_det
    # Frobenius norms of J_n and J_n^-1 (moments divided by L): the rows of J_n^-1 for
    # leg i are (v x y) E + (y x n) M over det, with E = (m_e, L u_e), M = (m_m, L u_m)
    # acting on (F, H / L); the columns [b; s x b / L] for an orthonormal basis b of the
    # force plane sum to 2 + (|s|^2 + (s . y)^2) / L^2.
    ee = mex * mex + mey * mey + mez * mez + l2 * (uex * uex + uey * uey + uez * uez)
    mm = mmx * mmx + mmy * mmy + mmz * mmz + l2 * (umx * umx + umy * umy + umz * umz)
    em = mex * mmx + mey * mmy + mez * mmz + l2 * (uex * umx + uey * umy + uez * umz)
    rows = ((wx * wx + wy * wy + wz * wz) * ee + 2.0 * (wx * tx + wy * ty + wz * tz) * em
            + (tx * tx + ty * ty + tz * tz) * mm) * (inv_det * inv_det)
    cols = 2.0 + (six * six + siy * siy + siz * siz + hi * hi) / l2
    return (a * wx + b * tx, a * wy + b * ty, a * wz + b * tz), rows, cols


def _vecs_of(a: NDArray[np.float64]) -> list[Vec]:
    """(n, 3, 3) -> per leg a tuple of 3 (n,) component arrays: views where the samples are
    contiguous (or broadcast), as in the component-major arrays of ``platform_ik``, else
    contiguous copies."""
    if a.strides[0] in (0, a.itemsize):
        return [(a[:, i, 0], a[:, i, 1], a[:, i, 2]) for i in range(3)]
    c = np.ascontiguousarray(np.transpose(a, (1, 2, 0)))
    return [(c[i, 0], c[i, 1], c[i, 2]) for i in range(3)]


def _vec_of(a: NDArray[np.float64]) -> Vec:
    c = np.ascontiguousarray(a.T)
    return c[0], c[1], c[2]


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
    R_ = np.asarray(R, dtype=np.float64)
    vecs = [np.asarray(a, dtype=np.float64) for a in (omega, omega_dot, q_ddot)]
    batch = np.broadcast_shapes(R_.shape[:-2], *(a.shape[:-1] for a in vecs))
    n = int(np.prod(batch, dtype=np.int64))
    R_ = np.broadcast_to(R_, batch + (3, 3)).reshape(n, 9)
    w, wd, qdd = (_vec_of(np.broadcast_to(a, batch + (3,)).reshape(n, 3)) for a in vecs)
    force, moment = _wrench_core(params.mass, tuple(params.gravity.tolist()),
                                 tuple(params.inertia.ravel().tolist()),
                                 tuple(np.ascontiguousarray(R_.T)), w, wd, qdd)
    return (np.stack(force, axis=-1).reshape(batch + (3,)),
            np.stack(moment, axis=-1).reshape(batch + (3,)))


def characteristic_length(mech: MechanismLike) -> float:
    """Length ``L`` that makes moments comparable to forces: RMS attachment radius [m]."""
    points = np.asarray(mech.attach_platform, dtype=np.float64).tolist()
    length = math.sqrt(sum(c * c for point in points for c in point) / 3.0)
    return length if length > 0.0 else 1.0


_LAST_CONSTANTS: tuple[Any, Any, Any] = (None, None, None)


def _constants(mech: MechanismLike, params: PlatformParams
               ) -> tuple[float, float, tuple[float, ...], tuple[float, ...]]:
    """``L^2``, mass, gravity and row-major inertia; the last (mechanism, parameters) pair is
    remembered (both are frozen)."""
    global _LAST_CONSTANTS
    last_mech, last_params, last = _LAST_CONSTANTS
    if last_mech is mech and last_params is params:
        return last
    length = characteristic_length(mech)
    out = (length * length, float(params.mass), tuple(params.gravity.tolist()),
           tuple(params.inertia.ravel().tolist()))
    _LAST_CONSTANTS = (mech, params, out)
    return out


def _leg_inputs(ball_top: bool, p_abs: Sequence[Vec], r: Sequence[Vec]) -> Sequence[Vec]:
    """The levers of the leg forces about the mass centre: ``p_abs`` (ball_top) or
    ``p_abs - r`` (ball_bottom), per leg. Floats, arrays and compiled (a tuple)."""
    if ball_top:
        return p_abs
    return (_sub(p_abs[0], r[0]), _sub(p_abs[1], r[1]), _sub(p_abs[2], r[2]))


def _leg_outputs(f: Vec, r: Vec, x: Vec, sqrt: Callable[[Any], Any]
                 ) -> tuple[Vec, Any, Any, Any, Any]:
    """Of one leg with force ``f`` on the platform: the moment ``-r x f``, the axial and the
    transverse (along ``x``) force, lift-off (normal force <= 0) and the friction
    coefficient (inf at lift-off). Components; floats and compiled (not arrays)."""
    f0, f1, f2 = f
    r0, r1, r2 = r
    x0, x1, x2 = x
    off = not f2 > 0.0 and f2 == f2
    return ((f1 * r2 - f2 * r1, f2 * r0 - f0 * r2, f0 * r1 - f1 * r0),
            (f0 * r0 + f1 * r1 + f2 * r2) / sqrt(r0 * r0 + r1 * r1 + r2 * r2),
            f0 * x0 + f1 * x1 + f2 * x2, off, _INF if off else sqrt(f0 * f0 + f1 * f1) / f2)


def _single(ball_top: bool, consts: tuple[float, float, tuple[float, ...], tuple[float, ...]],
            limits: DynamicsLimits, p_abs: list[Vec], r: list[Vec], x: list[Vec],
            y: list[Vec], R: Sequence[float], w: Vec, wd: Vec, qdd: Vec) -> LegForces:
    """One sample on Python floats (same arithmetic as the batched path).

    Per leg ``p_abs``, ``r``, ``x``, ``y`` (3 components each); ``R`` row-major (9).
    """
    l2, mass, gravity, inertia = consts
    force, moment = _wrench_core(mass, gravity, inertia, R, w, wd, qdd)
    f, cond = _legs_core(_leg_inputs(ball_top, p_abs, r), y, force, moment, l2,
                         _recip_float, _sqrt_float)
    condition = cond if cond == cond else _INF
    values: list[float] = []      # force on the platform, on the AGV, moment, zeros, ...
    mom: list[float] = []
    axial: list[float] = []
    transverse: list[float] = []
    normal: list[float] = []
    mu: list[float] = []
    lift_off: list[bool] = []
    max_mu = limits.max_mu
    for fi, ri, xi in zip(f, r, x, strict=True):
        values += fi
        m_i, axial_i, transverse_i, off, mu_i = _leg_outputs(fi, ri, xi, _sqrt_float)
        mom += m_i
        axial.append(axial_i)
        transverse.append(transverse_i)
        normal.append(fi[2])
        lift_off.append(off)
        mu.append(mu_i)
    finite = all(map(math.isfinite, axial + transverse))
    # One array per type; the outputs are views of it.
    values += [-v for v in values]
    values += mom
    values += [0.0] * 9
    values += axial + transverse + normal + mu
    values.append(condition)
    flags = [not condition <= limits.max_condition, finite and math.isfinite(condition)]
    return _pack_forces(np.array(values), np.array(flags + lift_off + [m > max_mu for m in mu]),
                        ball_top)


def _pack_forces(out: FloatArray, flags: NDArray[np.bool_], ball_top: bool) -> LegForces:
    """:class:`LegForces` of one sample from its blocks (views of them): ``out`` (49,):
    force on the platform, on the AGV, ``-r x f``, zeros (3 x 3 each), axial, transverse,
    normal force, mu (3 each), condition; ``flags`` (8,): ill-conditioned, valid, lift-off
    (3), friction exceeded (3)."""
    vecs = out[:36].reshape(4, 3, 3)
    return LegForces(
        force_on_agv=vecs[1],
        moment_on_agv=vecs[2] if ball_top else vecs[3],
        force_on_platform=vecs[0],
        moment_on_platform=vecs[3] if ball_top else vecs[2],
        axial_force=out[36:39],
        transverse_force=out[39:42],
        normal_force=out[42:45],
        mu=out[45:48],
        condition=out[48, ...],
        ill_conditioned=flags[0, ...],
        lift_off=flags[2:5],
        friction_exceeded=flags[5:8],
        valid=flags[1, ...],
    )


def _numpy_loop(ball_top: bool, consts: tuple[float, float, tuple[float, ...], tuple[float, ...]],
                p_abs: FloatArray, r: FloatArray, x_leg: FloatArray, y_leg: FloatArray,
                R_: FloatArray, omega_: FloatArray, omega_dot_: FloatArray,
                q_ddot_: FloatArray, force: FloatArray, force_on_agv: FloatArray,
                moment: FloatArray, axial: FloatArray, transverse: FloatArray,
                normal: FloatArray, mu: FloatArray, condition: FloatArray) -> None:
    """The cores on (n,) component arrays, chunk by chunk, into the component-major
    outputs of :func:`platform_inverse_dynamics`."""
    l2, mass, gravity, inertia = consts
    n = R_.shape[0]
    with np.errstate(divide='ignore', invalid='ignore'):
        for start in range(0, n, _CHUNK):
            c = slice(start, min(start + _CHUNK, n))
            p_c, r_c, x_c, y_c = (_vecs_of(a[c]) for a in (p_abs, r, x_leg, y_leg))
            wrench = _wrench_core(mass, gravity, inertia,
                                  tuple(np.ascontiguousarray(R_[c].T)),
                                  _vec_of(omega_[c]), _vec_of(omega_dot_[c]),
                                  _vec_of(q_ddot_[c]))
            f, condition[c] = _legs_core(_leg_inputs(ball_top, p_c, r_c), y_c, *wrench, l2,
                                         _recip_plain, np.sqrt)
            for i in range(3):
                fi, ri = f[i], r_c[i]
                mom = _cross(fi, ri)  # -r x f
                axial[i, c] = _dot(fi, ri) / np.sqrt(_dot(ri, ri))
                transverse[i, c] = _dot(fi, x_c[i])
                normal[i, c] = fi[2]
                mu[i, c] = np.sqrt(fi[0] * fi[0] + fi[1] * fi[1]) / fi[2]
                for k in range(3):
                    force[k, i, c] = fi[k]
                    np.negative(fi[k], out=force_on_agv[k, i, c])
                    moment[k, i, c] = mom[k]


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
        Batch shape S is the broadcast of the inputs' leading shapes. A single sample
        (S = ()) is computed on Python floats, a batch on numpy arrays in chunks or, from
        ``agvpm_kinematics.compiled.MIN_BATCH`` samples on, compiled (numba); all run the
        same arithmetic, with identical results.
    """
    limits = _DEFAULT_LIMITS if limits is None else limits
    if mech.layout not in LAYOUTS:
        raise ValueError(f'unknown layout {mech.layout!r}; expected one of {LAYOUTS}')
    ball_top = mech.layout == 'ball_top'
    consts = _constants(mech, params)
    l2, _, gravity, inertia = consts
    legs = [np.asarray(a, dtype=np.float64) for a in (ik.p_abs, ik.r, ik.x_leg, ik.y_leg)]
    R_ = np.asarray(R, dtype=np.float64)
    vecs = [np.asarray(a, dtype=np.float64) for a in (omega, omega_dot, q_ddot)]
    shapes = [a.shape[:-2] for a in legs] + [R_.shape[:-2]] + [a.shape[:-1] for a in vecs]
    batch = shapes[0] if all(s == shapes[0] for s in shapes) else np.broadcast_shapes(*shapes)

    if batch == ():
        p_abs_l, r_l, x_l, y_l = (a.tolist() for a in legs)
        w_l, wd_l, qdd_l = (a.tolist() for a in vecs)
        return _single(ball_top, consts, limits, p_abs_l, r_l, x_l, y_l, R_.ravel().tolist(),
                       w_l, wd_l, qdd_l)

    n = int(np.prod(batch, dtype=np.int64))
    p_abs, r, x_leg, y_leg = (np.broadcast_to(a, batch + (3, 3)).reshape(n, 3, 3)
                              for a in legs)
    R_ = np.broadcast_to(R_, batch + (3, 3)).reshape(n, 9)
    omega_, omega_dot_, q_ddot_ = (np.broadcast_to(a, batch + (3,)).reshape(n, 3)
                                   for a in vecs)
    # Component-major storage (component, leg, sample), returned as transposed views: the
    # chunks are written with contiguous copies.
    # One memory block for all results (cheaper first touch than separate arrays).
    block: FloatArray = np.empty((40, n))
    force, force_on_agv, moment = (block[9 * i:9 * i + 9].reshape(3, 3, n) for i in range(3))
    axial, transverse, normal, mu = (block[27 + 3 * i:30 + 3 * i] for i in range(4))
    condition: FloatArray = block[39]
    if compiled.use(n):
        from ._platform_compiled import leg_forces_loop

        leg_forces_loop(ball_top, l2, consts[1], gravity, inertia, p_abs, r, x_leg, y_leg,
                        np.ascontiguousarray(R_), omega_, omega_dot_, q_ddot_, force,
                        force_on_agv, moment, axial, transverse, normal, mu, condition)
    else:
        _numpy_loop(ball_top, consts, p_abs, r, x_leg, y_leg, R_, omega_, omega_dot_, q_ddot_,
                    force, force_on_agv, moment, axial, transverse, normal, mu, condition)
    condition[~np.isfinite(condition)] = _INF
    lift_off = normal <= 0.0
    mu[lift_off] = _INF
    finite = np.isfinite(axial) & np.isfinite(transverse)
    zeros = np.zeros(batch + (3, 3))
    vec_shape, leg_shape = (3, 3) + batch, (3,) + batch

    def vec(a: FloatArray) -> FloatArray:
        return np.moveaxis(a.reshape(vec_shape), (0, 1), (-1, -2))

    def leg(a: NDArray[Any]) -> NDArray[Any]:
        return np.moveaxis(a.reshape(leg_shape), 0, -1)

    moment_on_agv, moment_on_platform = (vec(moment), zeros) if ball_top else (zeros, vec(moment))
    return LegForces(
        force_on_agv=vec(force_on_agv),
        moment_on_agv=moment_on_agv,
        force_on_platform=vec(force),
        moment_on_platform=moment_on_platform,
        axial_force=leg(axial),
        transverse_force=leg(transverse),
        normal_force=leg(normal),
        mu=leg(mu),
        condition=condition.reshape(batch),
        ill_conditioned=(~(condition <= limits.max_condition)).reshape(batch),
        lift_off=leg(lift_off),
        friction_exceeded=leg(mu > limits.max_mu),
        valid=(np.isfinite(condition) & np.all(finite, axis=0)).reshape(batch),
    )
