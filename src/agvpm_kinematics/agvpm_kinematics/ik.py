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
* jerk: with ``E`` the vector from ``q`` to the point whose jerk is wanted (``p`` for
  ball_top, ``e = b - q`` for ball_bottom), fixed in the platform but for the leg turning in
  its plane, and the relative derivatives of ``r`` in its plane frame ``d1 = gd (x x r)``,
  ``d2 = gdd (x x r) - gd^2 r``, ``d3 = gddd (x x r) - 3 gd gdd r - gd^3 (x x r)`` (as
  ``x . r = 0``, ``x x (x x r) = -r``)::

      b_dddot = q_dddot + P3(E) - d3 - [ball_bottom] 3 (omega_dot x d1 + omega x (omega x d1 + d2))

  where ``P3(E) = omega_ddot x E + 2 omega_dot x (omega x E) + omega x (omega_dot x E
  + omega x (omega x E))`` is the jerk of a platform-fixed point; ``b_dddot_z = 0`` gives
  ``gamma_dddot``.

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
(batches, processed in cache-sized chunks with legs by samples ``(3, n)``), on Python floats
(a single pose, where numpy's per-call overhead would dominate) and, for jerk-level batches
of at least ``compiled.MIN_BATCH`` samples, compiled by numba in a loop over samples (see
:mod:`agvpm_kinematics.compiled`; ``AGVPM_JIT=0`` turns it off). All paths perform the same
IEEE operations in the same order and take ``atan2``/``asin`` from numpy, so their results
are identical bit for bit (the tests hold them to that).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import compiled
from .mechanism import Mechanism

__all__ = ['PlatformIK', 'platform_ik', 'SINGULAR_TOL']

#: Default threshold on ``s = d(r_z)/d(gamma) / l`` (dimensionless) below which a leg is
#: treated as singular (for ball_top, ``s = cos(beta)``: within ~1e-6 rad of vertical).
SINGULAR_TOL = 1e-6

# Samples per chunk in the batched path: keeps the working set of the ~100 temporaries
# (3 x 4096 doubles each) inside the L2 cache.
_CHUNK = 4096

# Rate levels whose batches run compiled (agvpm_kinematics.compiled). The compiled loop
# always computes up to the jerk (the cores' levels depend on the length of their rates,
# which numba fixes per call site) and runs scalar code: it is faster than numpy's
# vectorised temporaries for the long jerk-level expressions (~25 % less time for 100,000
# samples), slower for the shorter lower levels.
_COMPILED_LEVELS = (3,)

_NAN = math.nan
_VEC_NAMES = ('p', 'top', 'b', 'r', 'x', 'y', 'z', 'bd', 'bdd', 'bddd')
_SCA_NAMES = ('gd', 'gdd', 'gddd')
#: Positions in the tuple a layout core returns (tuples, not dicts: numba compiles them).
_FIELDS = ('ok', 'p', 'top', 'r', 'b', 'x', 'y', 'z', 'sin_g', 'cos_g', 'sin_e',
           'gd', 'bd', 'gdd', 'bdd', 'gddd', 'bddd')
_AT = {name: i for i, name in enumerate(_FIELDS)}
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
    a C layout is needed. All arrays of one batch share one memory block, which lives as long
    as any of them does (copy a field to keep it alone). For ``ball_top`` batches ``x_leg``
    is a read-only broadcast of ``Mechanism.joint_axis`` (it does not depend on the pose).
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

def _bad_float(ok: bool) -> float:
    return 0.0 if ok else _NAN


def _bad_array(ok: NDArray[np.bool_]) -> NDArray[np.float64]:
    return np.where(ok, 0.0, _NAN)


# --------------------------------------------------------------------------- layout cores
# Written out on scalar components (no helper calls, few tuples): for one pose the cost is
# that of the Python operations themselves, and every tuple made is work for the garbage
# collector too. Numba compiles them as they are (agvpm_kinematics.compiled), hence: one
# return of a fixed tuple (positions in _FIELDS; the levels not requested hold
# placeholders) and p_z as an argument (None: no heights, its terms skipped).

def _core_ball_top(leg: tuple[Any, ...], pz: Any, q: Vec, R: Sequence[Any],
                   rates: Sequence[Vec], tol2: float, sqrt: Callable[[Any], Any],
                   bad_of: Callable[[Any], Any]) -> tuple[Any, ...]:
    """Ball joints at the platform (paper 2.1): eqs. 1-4 and the rates derived above.

    ``rates``: ``(q_dot, omega, q_ddot, omega_dot, q_dddot, omega_ddot)`` up to the
    requested level (0, 2, 4 or 6 vectors).
    """
    l_i, inv_l, px, py, _, sa, ca = leg   # p_z: the argument pz (None: zero, terms skipped)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    if pz is None:
        p0, p1, p2 = r00 * px + r01 * py, r10 * px + r11 * py, r20 * px + r21 * py
    else:
        p0 = r00 * px + r01 * py + r02 * pz
        p1 = r10 * px + r11 * py + r12 * pz
        p2 = r20 * px + r21 * py + r22 * pz
    t0, t1, t2 = q[0] + p0, q[1] + p1, q[2] + p2
    c_ = t2 * inv_l                       # sin(beta), eq. 4
    s2 = 1.0 - c_ * c_
    ok = (s2 > tol2) & (t2 > 0.0)
    bad = bad_of(ok)                      # 0 where reachable, NaN elsewhere
    sin_g = c_ + bad
    cos_g = sqrt(s2 + bad)                # > 0: leaning outward
    lc = l_i * cos_g
    rz = t2 + bad                         # l_i sin(beta)
    r0, r1 = lc * sa, lc * ca             # eq. 2
    xr0, xr1 = -rz * sa, -rz * ca         # x_leg x r = l_i (cos(b) n3 - sin(b) d); z: lc
    n_rates = len(rates)
    gd = gdd = gddd = bad                 # placeholders of the levels not requested
    bd = bdd = bddd = (bad, bad, bad)
    if n_rates >= 2:
        (v0, v1, v2), (w0, w1, w2) = rates[0], rates[1]
        wp0, wp1, wp2 = w1 * p2 - w2 * p1, w2 * p0 - w0 * p2, w0 * p1 - w1 * p0  # w x p
        gd = (v2 + wp2) / lc              # top_dot_z = l_i cos(beta) beta_dot
        bd = (v0 + wp0 - gd * xr0, v1 + wp1 - gd * xr1, bad)
        if n_rates >= 4:
            (a0, a1, a2), (u0, u1, u2) = rates[2], rates[3]
            ap0, ap1, ap2 = u1 * p2 - u2 * p1, u2 * p0 - u0 * p2, u0 * p1 - u1 * p0  # wd x p
            ww0, ww1, ww2 = w1 * wp2 - w2 * wp1, w2 * wp0 - w0 * wp2, w0 * wp1 - w1 * wp0
            g2 = gd * gd
            gdd = (a2 + ap2 + ww2 + g2 * rz) / lc
            bdd = (a0 + ap0 + ww0 + g2 * r0 - gdd * xr0, a1 + ap1 + ww1 + g2 * r1 - gdd * xr1,
                   bad)
            if n_rates >= 6:
                # Jerk (module docstring): q_dddot + P3(p) + 3 gd gdd r + gd^3 (x x r),
                # less gddd x x r.
                (j0, j1, j2), (k0, k1, k2) = rates[4], rates[5]
                d0, d1, d2 = ap0 + ww0, ap1 + ww1, ap2 + ww2                     # p_ddot
                k_r = 3.0 * gd * gdd
                k_xr = g2 * gd
                m0 = (j0 + (k1 * p2 - k2 * p1) + 2.0 * (u1 * wp2 - u2 * wp1)
                      + (w1 * d2 - w2 * d1) + k_r * r0 + k_xr * xr0)
                m1 = (j1 + (k2 * p0 - k0 * p2) + 2.0 * (u2 * wp0 - u0 * wp2)
                      + (w2 * d0 - w0 * d2) + k_r * r1 + k_xr * xr1)
                m2 = (j2 + (k0 * p1 - k1 * p0) + 2.0 * (u0 * wp1 - u1 * wp0)
                      + (w0 * d1 - w1 * d0) + k_r * rz + k_xr * lc)
                gddd = m2 / lc
                bddd = (m0 - gddd * xr0, m1 - gddd * xr1, bad)
    return (ok, (p0, p1, p2), (t0, t1, t2), (r0, r1, rz), (t0 - r0, t1 - r1, bad),
            (ca, -sa, 0.0), (sin_g * sa, sin_g * ca, -cos_g), (cos_g * sa, cos_g * ca, sin_g),
            sin_g, cos_g, sin_g, gd, bd, gdd, bdd, gddd, bddd)


def _core_ball_bottom(leg: tuple[Any, ...], pz: Any, q: Vec, R: Sequence[Any],
                      rates: Sequence[Vec], tol2: float, sqrt: Callable[[Any], Any],
                      bad_of: Callable[[Any], Any]) -> tuple[Any, ...]:
    """Ball joints on the AGVs (paper 2.2): eqs. 1, 14-16 and the rates derived above.

    ``rates`` as for :func:`_core_ball_top`.
    """
    l_i, inv_l, px, py, _, sa, ca = leg   # p_z: the argument pz (None: zero, terms skipped)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    if pz is None:
        p0, p1, p2 = r00 * px + r01 * py, r10 * px + r11 * py, r20 * px + r21 * py
    else:
        p0 = r00 * px + r01 * py + r02 * pz
        p1 = r10 * px + r11 * py + r12 * pz
        p2 = r20 * px + r21 * py + r22 * pz
    d0, d1, a_ = r00 * sa + r01 * ca, r10 * sa + r11 * ca, r20 * sa + r21 * ca  # R d^p
    x0, x1, x2 = r00 * ca - r01 * sa, r10 * ca - r11 * sa, r20 * ca - r21 * sa  # R x^p
    q0, q1, q2 = q
    t0, t1, t2 = q0 + p0, q1 + p1, q2 + p2
    # A = (R d^p)_z = a_;  B = (R k3)_z = r22
    c_ = t2 * inv_l                       # C
    rho2 = a_ * a_ + r22 * r22
    s2 = rho2 - c_ * c_
    ok = (s2 > tol2) & (t2 > 0.0)
    bad = bad_of(ok)                      # 0 where reachable, NaN elsewhere
    s_ = sqrt(s2 + bad)
    inv = 1.0 / (rho2 + bad)
    cos_g = (a_ * c_ + r22 * s_) * inv    # zeta = atan2(B, A) - acos(C / rho)
    sin_g = (r22 * c_ - a_ * s_) * inv
    sin_e = c_ + bad
    z0, z1 = cos_g * d0 + sin_g * r02, cos_g * d1 + sin_g * r12                 # r / l_i
    n0, n1 = cos_g * r02 - sin_g * d0, cos_g * r12 - sin_g * d1                 # -y_leg
    rz = t2 + bad
    r0, r1 = l_i * z0, l_i * z1
    ls_ = l_i * s_
    xr0, xr1 = l_i * n0, l_i * n1         # x_leg x r = l_i (cos u - sin d) = -l_i y_leg
    e0, e1, e2 = p0 - r0, p1 - r1, -q2    # b - q (b_z = 0)
    n_rates = len(rates)
    gd = gdd = gddd = bad                 # placeholders of the levels not requested
    bd = bdd = bddd = (bad, bad, bad)
    if n_rates >= 2:
        (v0, v1, v2), (w0, w1, w2) = rates[0], rates[1]
        we0, we1, we2 = w1 * e2 - w2 * e1, w2 * e0 - w0 * e2, w0 * e1 - w1 * e0  # w x e
        gd = (v2 + we2) / ls_
        bd = (v0 + we0 - gd * xr0, v1 + we1 - gd * xr1, bad)
        if n_rates >= 4:
            (a0, a1, a2), (u0, u1, u2) = rates[2], rates[3]
            ae0, ae1, ae2 = u1 * e2 - u2 * e1, u2 * e0 - u0 * e2, u0 * e1 - u1 * e0  # wd x e
            ww0, ww1, ww2 = w1 * we2 - w2 * we1, w2 * we0 - w0 * we2, w0 * we1 - w1 * we0
            c1 = 2.0 * gd * (w0 * r0 + w1 * r1 + w2 * rz)
            c2 = gd * (2.0 * (w0 * x0 + w1 * x1 + w2 * x2) + gd)
            gdd = (a2 + ae2 + ww2 - c1 * x2 + c2 * rz) / ls_
            bdd = (a0 + ae0 + ww0 - c1 * x0 + c2 * r0 - gdd * xr0,
                   a1 + ae1 + ww1 - c1 * x1 + c2 * r1 - gdd * xr1, bad)
            if n_rates >= 6:
                # Jerk (module docstring): q_dddot + P3(e) + 3 gd gdd r + gd^3 (x x r)
                # - 3 (wd x d1 + w x (w x d1 + d2)), less gddd x x r.
                (j0, j1, j2), (k0, k1, k2) = rates[4], rates[5]
                h0, h1, h2 = ae0 + ww0, ae1 + ww1, ae2 + ww2                     # e_ddot
                g2 = gd * gd
                k_r = 3.0 * gd * gdd
                k_xr = g2 * gd
                # f = w x d1 + d2 with d1 = gd xr, d2 = gdd xr - gd^2 r
                wx0 = w1 * ls_ - w2 * xr1                                        # w x xr
                wx1 = w2 * xr0 - w0 * ls_
                wx2 = w0 * xr1 - w1 * xr0
                f0 = gd * wx0 + gdd * xr0 - g2 * r0
                f1 = gd * wx1 + gdd * xr1 - g2 * r1
                f2 = gd * wx2 + gdd * ls_ - g2 * rz
                m0 = (j0 + (k1 * e2 - k2 * e1) + 2.0 * (u1 * we2 - u2 * we1)
                      + (w1 * h2 - w2 * h1) + k_r * r0 + k_xr * xr0
                      - 3.0 * (gd * (u1 * ls_ - u2 * xr1) + (w1 * f2 - w2 * f1)))
                m1 = (j1 + (k2 * e0 - k0 * e2) + 2.0 * (u2 * we0 - u0 * we2)
                      + (w2 * h0 - w0 * h2) + k_r * r1 + k_xr * xr1
                      - 3.0 * (gd * (u2 * xr0 - u0 * ls_) + (w2 * f0 - w0 * f2)))
                m2 = (j2 + (k0 * e1 - k1 * e0) + 2.0 * (u0 * we1 - u1 * we0)
                      + (w0 * h1 - w1 * h0) + k_r * rz + k_xr * ls_
                      - 3.0 * (gd * (u0 * xr1 - u1 * xr0) + (w0 * f1 - w1 * f0)))
                gddd = m2 / ls_
                bddd = (m0 - gddd * xr0, m1 - gddd * xr1, bad)
    return (ok, (p0, p1, p2), (t0, t1, t2), (r0, r1, rz), (q0 + e0, q1 + e1, bad),
            (x0, x1, x2), (-n0, -n1, -s_), (z0, z1, sin_e), sin_g, cos_g, sin_e,
            gd, bd, gdd, bdd, gddd, bddd)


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
    legs = _single_legs(mech, ball_top, q.ravel().tolist(), R.ravel().tolist(),
                        [a.ravel().tolist() for a in rates], tol2)
    return _pack_single(legs, ball_top, shape, n_levels)


def _single_legs(mech: Mechanism, ball_top: bool, q: list[float], R: list[float],
                 rates: list[list[float]], tol2: float) -> list[tuple[Any, ...]]:
    """The layout core of one pose for each leg, on Python floats.

    ``q`` (3), ``R`` (9, row-major) and ``rates`` (``q_dot``, ``omega``, ... as in the
    cores) as plain floats; returns per leg the tuple of components (see the cores and
    ``_FIELDS``).
    """
    core = _core_ball_top if ball_top else _core_ball_bottom
    return [core(leg, leg[4], q, R, rates, tol2, math.sqrt, _bad_float)
            for leg in mech._leg_floats]


_VEC_AT = tuple(_AT[name] for name in _VEC_NAMES)
_SCA_AT = tuple(_AT[name] for name in ('sin_e', 'sin_g', 'cos_g') + _SCA_NAMES)


def _pack_single(legs: list[tuple[Any, ...]], ball_top: bool, shape: tuple[int, ...],
                 n_levels: int) -> PlatformIK:
    """:class:`PlatformIK` of one pose from :func:`_single_legs`."""
    vec_at = _VEC_AT[:7 + n_levels]
    sca_at = _SCA_AT[:3 + n_levels]
    # One numpy call for all vectors and one for all scalars; the outputs are views.
    flat: list[float] = []
    for i in vec_at:
        for res in legs:
            flat += res[i]
    vec = np.array(flat).reshape((len(vec_at),) + shape + (3, 3))
    flat = [res[i] for i in sca_at for res in legs]
    sca = np.array(flat).reshape((len(sca_at),) + shape + (3,))
    reachable = np.array([res[0] for res in legs], dtype=bool).reshape(shape + (3,))
    return _pack_arrays(vec, sca, reachable, ball_top, n_levels)


def _pack_arrays(vec: NDArray[np.float64], sca: NDArray[np.float64],
                 reachable: NDArray[np.bool_], ball_top: bool, n_levels: int) -> PlatformIK:
    """:class:`PlatformIK` of one pose from its blocks (views of them): ``vec`` (at least
    ``7 + n_levels``, 3, 3) in the order of ``_VEC_NAMES``; ``sca`` (at least
    ``3 + n_levels``, 3): ``sin(elevation)``, ``sin(gamma)``, ``cos(gamma)``, then the leg
    angle rates; the angles are taken here, by numpy."""
    elevation = np.arcsin(sca[0])
    gamma = elevation.copy() if ball_top else np.arctan2(sca[1], sca[2])
    return PlatformIK(
        p_abs=vec[0], top=vec[1], b=vec[2], r=vec[3], x_leg=vec[4], y_leg=vec[5], z_leg=vec[6],
        gamma=gamma, elevation=elevation, reachable=reachable,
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
    # ball_top: x_leg is the same for every sample; it is returned as a read-only broadcast.
    vec_names = ['p', 'top', 'b', 'r'] + ([] if ball_top else ['x']) + ['y', 'z']
    vec_names += ['bd', 'bdd', 'bddd'][:n_levels]
    sca_names = ['gd', 'gdd', 'gddd'][:n_levels] + ['gamma', 'elevation']
    # All results in one block: its first touch (page faults) costs less than that of
    # many separate arrays.
    block = np.empty((9 * len(vec_names) + 3 * len(sca_names), n_total))
    outv = {key: block[9 * i:9 * i + 9].reshape(3, 3, n_total)
            for i, key in enumerate(vec_names)}
    base = 9 * len(vec_names)
    outs = {key: block[base + 3 * i:base + 3 * i + 3] for i, key in enumerate(sca_names)}
    reachable = np.empty((3, n_total), dtype=bool)
    if n_levels in _COMPILED_LEVELS and compiled.use(n_total):
        _compiled_loop(mech, ball_top, inputs, n_levels, tol2, vec_names, sca_names, block,
                       reachable)
    else:
        _numpy_loop(mech, ball_top, inputs, n_levels, tol2, outv, outs, reachable)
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


def _compiled_loop(mech: Mechanism, ball_top: bool, inputs: list[NDArray[np.float64]],
                   n_levels: int, tol2: float, vec_names: list[str], sca_names: list[str],
                   block: NDArray[np.float64], reachable: NDArray[np.bool_]) -> None:
    """The cores compiled, sample by sample, into the same block (:mod:`.compiled`)."""
    from ._ik_compiled import ik_loop

    n_total = inputs[0].shape[0]
    vec_rows = np.full(len(_VEC_NAMES), -1, dtype=np.int64)
    for i, key in enumerate(vec_names):
        vec_rows[_VEC_NAMES.index(key)] = 9 * i
    base = 9 * len(vec_names)
    sca_rows = np.full(5, -1, dtype=np.int64)
    for i, key in enumerate(sca_names):
        sca_rows[(*_SCA_NAMES, 'gamma', 'elevation').index(key)] = base + 3 * i
    unused = np.zeros((1, 3))             # the rates of the levels not requested
    arrays = [np.ascontiguousarray(a) for a in inputs]
    arrays += [unused] * (8 - len(arrays))
    cos_g = np.empty((3, n_total))
    ik_loop(ball_top, mech._has_height, np.ascontiguousarray(mech._leg_table), *arrays,
            n_levels, tol2, vec_rows, sca_rows, block, reachable, cos_g)
    gamma, elevation = (block[sca_rows[k]:sca_rows[k] + 3] for k in (3, 4))
    np.arcsin(elevation, out=elevation)
    if ball_top:
        gamma[...] = elevation
    else:
        np.arctan2(gamma, cos_g, out=gamma)


def _numpy_loop(mech: Mechanism, ball_top: bool, inputs: list[NDArray[np.float64]],
                n_levels: int, tol2: float, outv: dict[str, NDArray[np.float64]],
                outs: dict[str, NDArray[np.float64]], reachable: NDArray[np.bool_]) -> None:
    """The cores on (3 legs, n samples) arrays, chunk by chunk."""
    n_total = inputs[0].shape[0]
    n_rates = len(inputs) - 2
    k_rows = 12 + 3 * n_rates
    chunk = max(1, min(_CHUNK, n_total))
    rows = np.empty((k_rows, chunk))      # per-sample inputs of one chunk, one row each
    table = mech._leg_table                                          # (3 legs, 7)
    leg: tuple[Any, ...] = tuple(table[:, k:k + 1] for k in range(7))
    if not mech._has_height:
        leg = leg[:4] + (None,) + leg[5:]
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
        rc = [(c[12 + 3 * j], c[13 + 3 * j], c[14 + 3 * j]) for j in range(n_rates)]
        res = core(leg, leg[4], qc, Rc, rc, tol2, np.sqrt, _bad_array)
        sin_e = np.arcsin(res[_AT['sin_e']])
        angles = {'elevation': sin_e,
                  'gamma': sin_e if ball_top else np.arctan2(res[_AT['sin_g']],
                                                             res[_AT['cos_g']])}
        for key, dst in outv.items():
            for k, comp in enumerate(res[_AT[key]]):
                dst[k, :, i0:i1] = comp
        for key, dst in outs.items():
            dst[:, i0:i1] = angles[key] if key in angles else res[_AT[key]]
        reachable[:, i0:i1] = res[0]
