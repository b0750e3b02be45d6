r"""Platform inverse kinematics: AGV positions, velocities, accelerations and jerks.

Given the platform pose ``(q, R)`` and optionally its rates, :func:`platform_ik` returns the AGV
reference points ``b_i`` (lower joint centres, on the floor plane ``z = 0``), the leg vectors and
frames, the leg angles ``gamma_i`` and their time derivatives, for both joint layouts.

Position (paper eqs. 1-4 and 14-16)
-----------------------------------
``p_abs^i = R p^i``, ``top_i = q + p_abs^i`` and ``b_i = top_i - r_i`` (eq. 1) with the leg
vector ``r_i = l_i (cos(gamma_i) d_i + sin(gamma_i) u_i)`` in the leg plane spanned by the unit
vectors ``d_i`` (horizontal in the plane, toward the platform) and ``u_i`` (up in the plane).
The floor constraint ``b_i,z = 0`` fixes ``gamma_i``:

* ``ball_top`` (2.1): ``d_i = (sin a, cos a, 0)`` and ``u_i = n3`` are fixed in the world, so
  ``r_i,z = l_i sin(beta_i) = top_i,z`` and ``beta_i = asin(top_i,z / l_i)`` (eq. 4); the branch
  with ``cos(beta_i) > 0`` (leg leaning outward) is taken.
* ``ball_bottom`` (2.2): the plane is fixed in the platform, ``d_i = R d^p_i``, ``u_i = k3``.
  Eqs. 14-16 (the lower end on a circle of radius ``l_i`` in the leg frame, at ``z = 0``) reduce
  to ``A cos(zeta) + B sin(zeta) = C`` with ``A = (R d^p_i)_z``, ``B = (R k3)_z``,
  ``C = top_i,z / l_i``. With ``rho = hypot(A, B)`` the branch continuous with
  ``zeta = beta`` at a level pose is ``zeta = atan2(B, A) - acos(C / rho)``. It is evaluated
  without trigonometric round trips: with ``s = sqrt(rho^2 - C^2)``,
  ``cos(zeta) = (A C + B s) / rho^2`` and ``sin(zeta) = (B C - A s) / rho^2``.

In both cases ``d(r_z)/d(gamma) = l s`` (``s = cos(beta)`` for ball_top), which vanishes at the
singular poses. The leg frame is ``z_leg = r / l``, ``x_leg = x_i`` (revolute axis,
``x_i = (cos a, -sin a, 0)`` in its frame), ``y_leg = z_leg x x_leg = sin(g) d - cos(g) u``.

Rates (derived here, uniform for both layouts)
----------------------------------------------
The leg plane frame turns with ``omega_f = 0`` (ball_top) or ``omega_f = omega`` (ball_bottom);
the leg turns relative to it about ``x_i``: ``omega_leg = omega_f + gamma_dot x_i``, so
``r_dot = omega_leg x r``. Differentiating ``b = q + R p - r`` and imposing
``b_dot_z = b_ddot_z = b_dddot_z = 0`` gives one scalar equation per leg and order whose only
unknown is the newest leg-angle derivative, multiplying ``(x_i x r_i)_z = l s``:

* velocity: ``b_dot = q_dot + omega x g - gamma_dot (x x r)`` with ``g = p_abs`` (ball_top) or
  ``g = p_abs - r = b - q`` (ball_bottom), and ``gamma_dot = [q_dot + omega x g]_z / (l s)``;
* acceleration: ``b_ddot = K - gamma_ddot (x x r)``, ``gamma_ddot = K_z / (l s)``, where for
  ball_top ``K = q_ddot + omega_dot x p + omega x (omega x p) + gamma_dot^2 r`` and for
  ball_bottom ``K = q_ddot + omega_dot x e + omega x (omega x e)
  - 2 gamma_dot (omega . r) x + gamma_dot (2 omega . x + gamma_dot) r`` with ``e = b - q``;
* jerk: ``r_dddot = j_leg x r + 2 alpha_leg x r_dot + omega_leg x r_ddot`` with
  ``alpha_leg = alpha_f + gamma_ddot x + gamma_dot x_dot``, ``j_leg = j_f + gamma_dddot x
  + 2 gamma_ddot x_dot + gamma_dot x_ddot``, ``x_dot = omega_f x x``, and
  ``b_dddot = q_dddot + omega_ddot x p + 2 omega_dot x p_dot + omega x p_ddot - r_dddot``.

Where this departs from the paper
---------------------------------
* Eq. 7 prints ``x_leg = (cos a, sin a, 0)``, which is not perpendicular to the leg plane of
  eq. 2; the revolute axis is ``(cos a, -sin a, 0)``.
* Eq. 12, ``[I - y y^T] b_dot = [I - y y^T] v``, cannot be solved for ``b_dot``: ``I - y y^T``
  is a rank-2 projector (``y`` spans its null space), so eq. 12 only says that ``v - b_dot`` is
  parallel to ``y_leg`` (eq. 11 is the same identity, with ``b_dot`` on both sides). The
  missing equation is ``b_dot_z = 0``; with it the solution above follows.
* Eq. 13 writes ``beta_ddot x l z_leg`` and ``beta_dot x l z_leg_dot`` (scalars in cross
  products); the intended terms are ``beta_ddot x_leg x r`` and ``omega_leg x r_dot``.
* Eq. 17 has the leg term with the wrong sign: with ``z_leg`` along the leg from bottom to top
  (eqs. 14-16: ``b - top`` has leg-frame components ``(0, 0, -l)``),
  ``b_dot = v - omega_leg x l z_leg``. Eq. 19, its derivative, keeps that sign and also drops
  the terms that come from the leg plane turning with the platform: ``omega_dot x r`` and
  ``zeta_dot (omega x x_leg) x r`` (``alpha_leg = omega_dot + zeta_ddot x_leg
  + zeta_dot omega x x_leg``).
* Eq. 18 (``zeta`` from ``acos``) measures the leg angle from ``-p_abs``, which equals the
  in-plane angle from ``d_i`` only for radial leg planes and attachments at platform height,
  and loses the sign; the in-plane angle from ``d_i`` is used.
* (AGV level, not implemented here) eq. 22 has the sign of the steering rate reversed.

Unreachable legs
----------------
A leg is flagged ``reachable = False`` and all its solution-dependent outputs (``b``, ``r``,
``y_leg``, ``z_leg``, ``gamma``, ``elevation`` and all rates) are NaN when its upper end is not
above the floor (``top_z <= 0``), cannot be reached (``|top_z| > l``; ball_bottom: the leg plane
does not reach the floor, ``|C| > rho``), or the pose is within ``singular_tol`` of a
singularity (``s = d(r_z)/d(gamma) / l <= singular_tol``: leg vertical in its plane, or the
ball_bottom leg plane nearly horizontal). ``p_abs``, ``top`` and ``x_leg`` depend only on the
pose and stay finite.

Implementation
--------------
The arithmetic is written once, on components, so that the same code runs on numpy arrays
(batches, processed in cache-sized chunks with legs by samples ``(3, n)``) and on Python floats
(a single pose, where numpy's per-call overhead would dominate). Both paths perform the same
IEEE operations in the same order and call the same numpy functions for ``atan2``/``asin``,
so their results are identical.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .mechanism import Mechanism

__all__ = ['PlatformIK', 'platform_ik', 'SINGULAR_TOL']

#: Default threshold on ``s = d(r_z)/d(gamma) / l`` (dimensionless) below which a leg is
#: treated as singular (for ball_top, ``s = cos(beta)``: within ~1e-6 rad of vertical).
SINGULAR_TOL = 1e-6

# Samples per chunk in the batched path: keeps the working set of the ~100 temporaries
# (3 x 4096 doubles each) inside the L2 cache.
_CHUNK = 4096

_NAN = math.nan
_VEC_NAMES = ('p', 'top', 'b', 'r', 'x', 'y', 'z', 'bd', 'bdd', 'bddd')
_SCA_NAMES = ('gd', 'gdd', 'gddd')
Vec = Sequence[Any]   # three components: floats or broadcastable arrays


@dataclass(frozen=True)
class PlatformIK:
    """Result of :func:`platform_ik` for batch shape ``S`` (legs are the axis of size 3).

    Attributes
    ----------
    p_abs : ndarray, shape S + (3, 3)
        ``R p^i``, platform centre to upper joint, world frame [m].
    top : ndarray, shape S + (3, 3)
        Upper joint centres ``q + p_abs^i``, world frame [m].
    b : ndarray, shape S + (3, 3)
        AGV reference points (lower joint centres), world frame [m]; ``b[..., 2] == 0``.
    r : ndarray, shape S + (3, 3)
        Leg vectors from ``b_i`` to ``top_i``, world frame [m]; ``|r_i| = l_i``.
    x_leg, y_leg, z_leg : ndarray, shape S + (3, 3)
        Leg frame axes (revolute axis, ``z_leg x x_leg``, along the leg), world frame [-].
    gamma : ndarray, shape S + (3,)
        Leg angle in its plane, ``beta_i`` (ball_top) or ``zeta_i`` (ball_bottom) [rad].
    elevation : ndarray, shape S + (3,)
        Leg elevation above the floor, ``asin(r_z / l)`` [rad] (``== gamma`` for ball_top).
    b_dot, b_ddot, b_dddot : ndarray, shape S + (3, 3), or None
        AGV velocity [m/s], acceleration [m/s^2], jerk [m/s^3], world frame; z component 0.
        ``None`` when the corresponding platform rate was not given.
    gamma_dot, gamma_ddot, gamma_dddot : ndarray, shape S + (3,), or None
        Leg angle rates [rad/s, rad/s^2, rad/s^3].
    reachable : ndarray of bool, shape S + (3,)
        False where the leg cannot be placed (see the module docstring); its values are NaN.

    Notes
    -----
    For batches the arrays are views on component-major storage (``b[..., 0]`` is
    contiguous), not C-contiguous ``S + (3, 3)`` blocks; use ``np.ascontiguousarray`` where
    a C layout is needed. For ``ball_top`` batches ``x_leg`` is a read-only broadcast of
    ``Mechanism.joint_axis`` (it does not depend on the pose).
    """

    p_abs: NDArray[np.float64]
    top: NDArray[np.float64]
    b: NDArray[np.float64]
    r: NDArray[np.float64]
    x_leg: NDArray[np.float64]
    y_leg: NDArray[np.float64]
    z_leg: NDArray[np.float64]
    gamma: NDArray[np.float64]
    elevation: NDArray[np.float64]
    reachable: NDArray[np.bool_]
    b_dot: NDArray[np.float64] | None = None
    gamma_dot: NDArray[np.float64] | None = None
    b_ddot: NDArray[np.float64] | None = None
    gamma_ddot: NDArray[np.float64] | None = None
    b_dddot: NDArray[np.float64] | None = None
    gamma_dddot: NDArray[np.float64] | None = None


# --------------------------------------------------------------------------- component algebra
# These work on Python floats and on broadcastable numpy arrays alike.

def _cross(a: Vec, b: Vec) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a: Vec, b: Vec) -> Any:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _bad_float(ok: bool) -> float:
    return 0.0 if ok else _NAN


def _bad_array(ok: NDArray[np.bool_]) -> NDArray[np.float64]:
    return np.where(ok, 0.0, _NAN)


def _platform_point(R: Sequence[Any], px: Any, py: Any, pz: Any) -> Vec:
    """``R p`` for the attachment points (``pz`` None when all heights are zero)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    if pz is None:
        return (r00 * px + r01 * py, r10 * px + r11 * py, r20 * px + r21 * py)
    return (r00 * px + r01 * py + r02 * pz, r10 * px + r11 * py + r12 * pz,
            r20 * px + r21 * py + r22 * pz)


# --------------------------------------------------------------------------- layout cores
def _core_ball_top(leg: tuple[Any, ...], q: Vec, R: Sequence[Any], qd: Vec | None,
                   w: Vec | None, qdd: Vec | None, wd: Vec | None, tol2: float,
                   sqrt: Callable[[Any], Any], bad_of: Callable[[Any], Any]) -> dict[str, Any]:
    """Ball joints at the platform (paper 2.1): eqs. 1-4 and the rates derived above."""
    l_i, inv_l, px, py, pz, sa, ca = leg
    p = _platform_point(R, px, py, pz)
    top = (q[0] + p[0], q[1] + p[1], q[2] + p[2])
    c_ = top[2] * inv_l                   # sin(beta), eq. 4
    s2 = 1.0 - c_ * c_
    ok = (s2 > tol2) & (top[2] > 0.0)
    bad = bad_of(ok)                      # 0 where reachable, NaN elsewhere
    sin_g = c_ + bad
    cos_g = sqrt(s2 + bad)                # > 0: leaning outward
    lc = l_i * cos_g
    rz = top[2] + bad                     # l_i sin(beta)
    r = (lc * sa, lc * ca, rz)            # eq. 2
    xr = (-rz * sa, -rz * ca, lc)         # x_leg x r = l_i (cos(b) n3 - sin(b) d)
    res: dict[str, Any] = {
        'ok': ok, 'bad': bad, 'p': p, 'top': top, 'r': r, 'xr': xr,
        'b': (top[0] - r[0], top[1] - r[1], bad),
        'x': (ca, -sa, 0.0), 'y': (sin_g * sa, sin_g * ca, -cos_g),
        'z': (cos_g * sa, cos_g * ca, sin_g), 'sin_g': sin_g, 'cos_g': cos_g, 'lS': lc,
        'sin_e': sin_g,
    }
    if qd is None or w is None:
        return res
    wp = _cross(w, p)
    gd = (qd[2] + wp[2]) / lc             # top_dot_z = l_i cos(beta) beta_dot
    res['gd'] = gd
    res['bd'] = (qd[0] + wp[0] - gd * xr[0], qd[1] + wp[1] - gd * xr[1], bad)
    if qdd is None or wd is None:
        return res
    ap = _cross(wd, p)
    wwp = _cross(w, wp)
    g2 = gd * gd
    gdd = (qdd[2] + ap[2] + wwp[2] + g2 * rz) / lc
    res['gdd'] = gdd
    res['rigid'] = (p, wp, ap, wwp)
    res['g2'] = g2
    res['bdd'] = (qdd[0] + ap[0] + wwp[0] + g2 * r[0] - gdd * xr[0],
                  qdd[1] + ap[1] + wwp[1] + g2 * r[1] - gdd * xr[1], bad)
    return res


def _core_ball_bottom(leg: tuple[Any, ...], q: Vec, R: Sequence[Any], qd: Vec | None,
                      w: Vec | None, qdd: Vec | None, wd: Vec | None, tol2: float,
                      sqrt: Callable[[Any], Any], bad_of: Callable[[Any], Any]
                      ) -> dict[str, Any]:
    """Ball joints on the AGVs (paper 2.2): eqs. 1, 14-16 and the rates derived above."""
    l_i, inv_l, px, py, pz, sa, ca = leg
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    p = _platform_point(R, px, py, pz)
    d = (r00 * sa + r01 * ca, r10 * sa + r11 * ca, r20 * sa + r21 * ca)   # R d^p
    x = (r00 * ca - r01 * sa, r10 * ca - r11 * sa, r20 * ca - r21 * sa)   # R x^p
    top = (q[0] + p[0], q[1] + p[1], q[2] + p[2])
    a_ = d[2]                             # A = (R d^p)_z;  B = (R k3)_z = r22
    c_ = top[2] * inv_l                   # C
    rho2 = a_ * a_ + r22 * r22
    s2 = rho2 - c_ * c_
    ok = (s2 > tol2) & (top[2] > 0.0)
    bad = bad_of(ok)                      # 0 where reachable, NaN elsewhere
    s_ = sqrt(s2 + bad)
    inv = 1.0 / (rho2 + bad)
    cos_g = (a_ * c_ + r22 * s_) * inv    # zeta = atan2(B, A) - acos(C / rho)
    sin_g = (r22 * c_ - a_ * s_) * inv
    sin_e = c_ + bad
    z = (cos_g * d[0] + sin_g * r02, cos_g * d[1] + sin_g * r12, sin_e)   # r / l_i
    n = (cos_g * r02 - sin_g * d[0], cos_g * r12 - sin_g * d[1])          # -y_leg
    rz = top[2] + bad
    r = (l_i * z[0], l_i * z[1], rz)
    ls_ = l_i * s_
    xr = (l_i * n[0], l_i * n[1], ls_)        # x_leg x r = l_i (cos u - sin d) = -l_i y_leg
    e = (p[0] - r[0], p[1] - r[1], -q[2])  # b - q (b_z = 0)
    res: dict[str, Any] = {
        'ok': ok, 'bad': bad, 'p': p, 'top': top, 'r': r, 'xr': xr,
        'b': (q[0] + e[0], q[1] + e[1], bad), 'x': x, 'y': (-n[0], -n[1], -s_), 'z': z,
        'sin_g': sin_g, 'cos_g': cos_g, 'lS': ls_, 'sin_e': sin_e,
    }
    if qd is None or w is None:
        return res
    we = _cross(w, e)
    gd = (qd[2] + we[2]) / xr[2]
    res['gd'] = gd
    res['bd'] = (qd[0] + we[0] - gd * xr[0], qd[1] + we[1] - gd * xr[1], bad)
    if qdd is None or wd is None:
        return res
    ae = _cross(wd, e)
    ww = _cross(w, we)
    c1 = 2.0 * gd * _dot(w, r)
    c2 = gd * (2.0 * _dot(w, x) + gd)
    gdd = (qdd[2] + ae[2] + ww[2] - c1 * x[2] + c2 * rz) / xr[2]
    res['gdd'] = gdd
    res['rigid'] = (e, we, ae, ww)
    res['g2'] = gd * gd
    res['bdd'] = (qdd[0] + ae[0] + ww[0] - c1 * x[0] + c2 * r[0] - gdd * xr[0],
                  qdd[1] + ae[1] + ww[1] - c1 * x[1] + c2 * r[1] - gdd * xr[1], bad)
    return res


def _jerk(res: dict[str, Any], frame_turns: bool, w: Vec, wd: Vec, qddd: Vec,
          wdd: Vec) -> tuple[Any, Vec]:
    """Jerk level for either layout (module docstring), in closed form.

    With ``E`` the vector from the platform to the point whose jerk is wanted (``p`` for
    ball_top, ``e = b - q`` for ball_bottom), fixed in the platform but for the leg turning
    in its plane, and the relative derivatives of the leg vector ``r`` in its plane frame
    (``delta r = gd (x x r)``, ``delta (x x r) = -gd r`` since ``x . r = 0``)::

        b_dddot = q_dddot + P3(E) - r_dddot_rel - [frame turns] 3 (wd x d1 + w x (w x d1 + d2))

    with ``P3(E) = wdd x E + 2 wd x (w x E) + w x (wd x E + w x (w x E))`` the jerk of a
    platform-fixed point, ``d1 = gd (x x r)``, ``d2 = gdd (x x r) - gd^2 r`` the first two
    relative derivatives of ``r`` and ``r_dddot_rel = gddd (x x r) - 3 gd gdd r
    - gd^3 (x x r)``. ``omega_f`` (the leg-plane frame's rate) is ``omega`` for ball_bottom
    and zero for ball_top.
    """
    r, xr = res['r'], res['xr']
    big_e, we, ae, ww = res['rigid']
    gd, gdd = res['gd'], res['gdd']
    c1 = _cross(wdd, big_e)
    c2 = _cross(wd, we)
    c3 = _cross(w, (ae[0] + ww[0], ae[1] + ww[1], ae[2] + ww[2]))
    k_r = 3.0 * gd * gdd
    k_xr = res['g2'] * gd
    m0 = qddd[0] + c1[0] + 2.0 * c2[0] + c3[0] + k_r * r[0] + k_xr * xr[0]
    m1 = qddd[1] + c1[1] + 2.0 * c2[1] + c3[1] + k_r * r[1] + k_xr * xr[1]
    m2 = qddd[2] + c1[2] + 2.0 * c2[2] + c3[2] + k_r * r[2] + k_xr * xr[2]
    if frame_turns:
        # 3 (wd x d1 + w x (w x d1 + d2)) with d1 = gd xr, d2 = gdd xr - gd^2 r
        g2 = res['g2']
        wxr = _cross(w, xr)
        f = (gd * wxr[0] + gdd * xr[0] - g2 * r[0], gd * wxr[1] + gdd * xr[1] - g2 * r[1],
             gd * wxr[2] + gdd * xr[2] - g2 * r[2])
        wf = _cross(w, f)
        dxr = _cross(wd, xr)
        m0 = m0 - 3.0 * (gd * dxr[0] + wf[0])
        m1 = m1 - 3.0 * (gd * dxr[1] + wf[1])
        m2 = m2 - 3.0 * (gd * dxr[2] + wf[2])
    gddd = m2 / res['lS']
    return gddd, (m0 - gddd * xr[0], m1 - gddd * xr[1], res['bad'])


# --------------------------------------------------------------------------- public entry
def _as_vec(name: str, value: ArrayLike | None) -> NDArray[np.float64] | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim < 1 or arr.shape[-1] != 3:
        raise ValueError(f'{name}: expected shape (..., 3), got {arr.shape}')
    return arr


def _pair(a: NDArray[np.float64] | None, b: NDArray[np.float64] | None
          ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Both members of a rate pair, a missing one as zeros; None when neither is given."""
    if a is None and b is None:
        return None
    return (np.zeros(3) if a is None else a), (np.zeros(3) if b is None else b)


def platform_ik(mech: Mechanism, q: ArrayLike, R: ArrayLike, q_dot: ArrayLike | None = None,
                omega: ArrayLike | None = None, q_ddot: ArrayLike | None = None,
                omega_dot: ArrayLike | None = None, q_dddot: ArrayLike | None = None,
                omega_ddot: ArrayLike | None = None, *,
                singular_tol: float = SINGULAR_TOL) -> PlatformIK:
    """Inverse kinematics of the platform: AGV positions and their rates.

    Implements paper eqs. 1-4 (ball_top) and 14-16 (ball_bottom) for position and the rate
    relations derived in the module docstring (in place of eqs. 5-13 and 17-19, whose slips
    are listed there).

    Parameters
    ----------
    mech : Mechanism
        Geometry and joint layout.
    q : array_like, shape (..., 3)
        Platform mass centre, world frame [m].
    R : array_like, shape (..., 3, 3)
        ``platform_to_world`` rotation matrix.
    q_dot, omega : array_like, shape (..., 3), optional
        Platform velocity [m/s] and angular velocity [rad/s], world frame. Giving either
        requests the velocity level; a missing partner is taken as zero.
    q_ddot, omega_dot : array_like, shape (..., 3), optional
        Platform acceleration [m/s^2] and angular acceleration [rad/s^2], world frame.
        Requires the velocity level.
    q_dddot, omega_ddot : array_like, shape (..., 3), optional
        Platform jerk [m/s^3] and angular jerk [rad/s^3], world frame. Requires the
        acceleration level.
    singular_tol : float, keyword-only
        Legs with ``d(r_z)/d(gamma) / l <= singular_tol`` are flagged unreachable.

    Returns
    -------
    PlatformIK
        Batch shape ``S`` is the broadcast of the batch shapes of all inputs.

    Raises
    ------
    ValueError
        On malformed shapes, or a rate level requested without the level below it.
    """
    q_arr = np.asarray(q, dtype=np.float64)
    R_arr = np.asarray(R, dtype=np.float64)
    if q_arr.ndim < 1 or q_arr.shape[-1] != 3:
        raise ValueError(f'q: expected shape (..., 3), got {q_arr.shape}')
    if R_arr.ndim < 2 or R_arr.shape[-2:] != (3, 3):
        raise ValueError(f'R: expected shape (..., 3, 3), got {R_arr.shape}')
    if not singular_tol >= 0.0:
        raise ValueError(f'singular_tol must be >= 0, got {singular_tol}')
    vel = _pair(_as_vec('q_dot', q_dot), _as_vec('omega', omega))
    acc = _pair(_as_vec('q_ddot', q_ddot), _as_vec('omega_dot', omega_dot))
    jerk = _pair(_as_vec('q_dddot', q_dddot), _as_vec('omega_ddot', omega_ddot))
    if acc is not None and vel is None:
        raise ValueError('acceleration IK needs the velocity level: give q_dot and/or omega')
    if jerk is not None and acc is None:
        raise ValueError('jerk IK needs the acceleration level: give q_ddot and/or omega_dot')
    rates: list[NDArray[np.float64]] = []
    n_levels = 0
    for pair in (vel, acc, jerk):
        if pair is not None:
            rates += pair
            n_levels += 1
    if q_arr.ndim == 1 and R_arr.ndim == 2 and all(a.ndim == 1 for a in rates):
        shape: tuple[int, ...] = ()
    else:
        shape = np.broadcast_shapes(q_arr.shape[:-1], R_arr.shape[:-2],
                                    *(a.shape[:-1] for a in rates))
    ball_top = mech.layout == 'ball_top'
    tol2 = float(singular_tol) ** 2
    if math.prod(shape) == 1:
        return _single(mech, ball_top, shape, q_arr, R_arr, rates, n_levels, tol2)
    return _batched(mech, ball_top, shape, q_arr, R_arr, rates, n_levels, tol2)


def _single(mech: Mechanism, ball_top: bool, shape: tuple[int, ...], q: NDArray[np.float64],
            R: NDArray[np.float64], rates: list[NDArray[np.float64]], n_levels: int,
            tol2: float) -> PlatformIK:
    """One pose: the component code on Python floats (see module docstring)."""
    qf = q.ravel().tolist()
    Rf = R.ravel().tolist()
    rf = [a.ravel().tolist() for a in rates]
    qd, w = (rf[0], rf[1]) if n_levels >= 1 else (None, None)
    qdd, wd = (rf[2], rf[3]) if n_levels >= 2 else (None, None)
    core = _core_ball_top if ball_top else _core_ball_bottom
    legs = [core(leg, qf, Rf, qd, w, qdd, wd, tol2, math.sqrt, _bad_float)
            for leg in mech._leg_floats]
    if n_levels >= 3:
        for res in legs:
            res['gddd'], res['bddd'] = _jerk(res, not ball_top, w, wd, rf[4], rf[5])  # type: ignore[arg-type]
    vec_names = _VEC_NAMES[:7 + n_levels]
    sca_names = ('sin_e', 'sin_g', 'cos_g') + _SCA_NAMES[:n_levels]
    # One numpy call for all vectors and one for all scalars; the outputs are views.
    flat: list[float] = []
    for key in vec_names:
        for res in legs:
            flat += res[key]
    vec = np.array(flat).reshape((len(vec_names),) + shape + (3, 3))
    flat = [res[key] for key in sca_names for res in legs]
    sca = np.array(flat).reshape((len(sca_names),) + shape + (3,))
    elevation = np.arcsin(sca[0])
    gamma = elevation.copy() if ball_top else np.arctan2(sca[1], sca[2])
    return PlatformIK(
        p_abs=vec[0], top=vec[1], b=vec[2], r=vec[3], x_leg=vec[4], y_leg=vec[5], z_leg=vec[6],
        gamma=gamma, elevation=elevation,
        reachable=np.array([res['ok'] for res in legs], dtype=bool).reshape(shape + (3,)),
        b_dot=vec[7] if n_levels >= 1 else None,
        gamma_dot=sca[3] if n_levels >= 1 else None,
        b_ddot=vec[8] if n_levels >= 2 else None,
        gamma_ddot=sca[4] if n_levels >= 2 else None,
        b_dddot=vec[9] if n_levels >= 3 else None,
        gamma_dddot=sca[5] if n_levels >= 3 else None,
    )


def _batched(mech: Mechanism, ball_top: bool, shape: tuple[int, ...], q: NDArray[np.float64],
             R: NDArray[np.float64], rates: list[NDArray[np.float64]], n_levels: int,
             tol2: float) -> PlatformIK:
    """Many poses: the component code on (3 legs, n samples) arrays, chunk by chunk.

    Results are stored component-major, ``(3 components, 3 legs, N)``, and returned as
    transposed views of shape ``S + (3, 3)``: writing them costs contiguous copies only.
    """
    n_total = math.prod(shape)
    inputs = [np.broadcast_to(q, shape + (3,)).reshape(n_total, 3),
              np.broadcast_to(R, shape + (3, 3)).reshape(n_total, 9)]
    inputs += [np.broadcast_to(a, shape + (3,)).reshape(n_total, 3) for a in rates]
    k_rows = 12 + 3 * len(rates)
    chunk = max(1, min(_CHUNK, n_total))
    rows = np.empty((k_rows, chunk))      # per-sample inputs of one chunk, one row each
    table = mech._leg_table                                          # (3 legs, 7)
    leg: tuple[Any, ...] = tuple(table[:, k:k + 1] for k in range(7))
    if not mech._has_height:
        leg = leg[:4] + (None,) + leg[5:]
    # ball_top: x_leg is the same for every sample; it is returned as a read-only broadcast.
    vec_names = ['p', 'top', 'b', 'r'] + ([] if ball_top else ['x']) + ['y', 'z']
    vec_names += ['bd', 'bdd', 'bddd'][:n_levels]
    sca_names = ['gd', 'gdd', 'gddd'][:n_levels] + ['gamma', 'elevation']
    outv = {key: np.empty((3, 3, n_total)) for key in vec_names}
    outs = {key: np.empty((3, n_total)) for key in sca_names}
    reachable = np.empty((3, n_total), dtype=bool)
    core = _core_ball_top if ball_top else _core_ball_bottom
    for i0 in range(0, n_total, chunk):
        i1 = min(i0 + chunk, n_total)
        c = rows[:, :i1 - i0]
        row = 0
        for a in inputs:                  # transpose inside the cache, chunk by chunk
            c[row:row + a.shape[1]] = a[i0:i1].T
            row += a.shape[1]
        qc = (c[0], c[1], c[2])
        Rc = tuple(c[3:12])
        rc = [(c[12 + 3 * j], c[13 + 3 * j], c[14 + 3 * j]) for j in range(len(rates))]
        qd, w = (rc[0], rc[1]) if n_levels >= 1 else (None, None)
        qdd, wd = (rc[2], rc[3]) if n_levels >= 2 else (None, None)
        res = core(leg, qc, Rc, qd, w, qdd, wd, tol2, np.sqrt, _bad_array)
        if n_levels >= 3:
            res['gddd'], res['bddd'] = _jerk(res, not ball_top, w, wd, rc[4], rc[5])  # type: ignore[arg-type]
        sin_e = np.arcsin(res['sin_e'])
        res['elevation'] = sin_e
        res['gamma'] = sin_e if ball_top else np.arctan2(res['sin_g'], res['cos_g'])
        for key in vec_names:
            dst = outv[key]
            for k, comp in enumerate(res[key]):
                dst[k, :, i0:i1] = comp
        for key in sca_names:
            outs[key][:, i0:i1] = res[key]
        reachable[:, i0:i1] = res['ok']
    v = {key: np.moveaxis(a.reshape((3, 3) + shape), (0, 1), (-1, -2))
         for key, a in outv.items()}
    s = {key: np.moveaxis(a.reshape((3,) + shape), 0, -1) for key, a in outs.items()}
    if ball_top:
        v['x'] = np.broadcast_to(mech.joint_axis, shape + (3, 3))
    return PlatformIK(
        p_abs=v['p'], top=v['top'], b=v['b'], r=v['r'], x_leg=v['x'], y_leg=v['y'],
        z_leg=v['z'], gamma=s['gamma'], elevation=s['elevation'],
        reachable=np.moveaxis(reachable.reshape((3,) + shape), 0, -1),
        b_dot=v.get('bd'), gamma_dot=s.get('gd'), b_ddot=v.get('bdd'),
        gamma_ddot=s.get('gdd'), b_dddot=v.get('bddd'), gamma_dddot=s.get('gddd'),
    )
