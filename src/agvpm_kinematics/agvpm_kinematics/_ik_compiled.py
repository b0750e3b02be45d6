"""The batched platform IK compiled (see :mod:`agvpm_kinematics.compiled`).

Imported by :func:`agvpm_kinematics.platform_ik` only for large batches; importing it
imports numba. The layout cores of :mod:`agvpm_kinematics.ik` run unchanged on the floats of
one sample and one leg inside a loop compiled by numba; this module only moves numbers in
and out, into the same result block the numpy path fills.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from . import ik
from .compiled import OPTIONS, compile_functions


_cores = compile_functions(ik, ('_bad_float', '_core_ball_top', '_core_ball_bottom'),
                           inline='always')
_core_ball_top = _cores['_core_ball_top']
_core_ball_bottom = _cores['_core_ball_bottom']
_bad_float = _cores['_bad_float']


@njit(**OPTIONS)
def _sqrt(x: float) -> float:
    return np.sqrt(x)  # NaN below zero (error_model 'numpy'), as np.sqrt on arrays


@njit(inline='always', **OPTIONS)
def leg_core(ball_top: bool, has_height: bool, leg: Any, q: Any, R: Any, rates: Any,
             tol2: float) -> Any:
    """The layout core of one leg (``leg``: ``(l, 1/l, p_x, p_y, p_z, sin a, cos a)``); also
    used by the compiled one-sample chain (agvpm_dynamics._chain_compiled)."""
    # p_z None where the mechanism has no heights: the cores then skip those terms, as on
    # the other paths (an argument that is None is resolved when compiling)
    if ball_top and has_height:
        return _core_ball_top(leg, leg[4], q, R, rates, tol2, _sqrt, _bad_float)
    if ball_top:
        return _core_ball_top(leg, None, q, R, rates, tol2, _sqrt, _bad_float)
    if has_height:
        return _core_ball_bottom(leg, leg[4], q, R, rates, tol2, _sqrt, _bad_float)
    return _core_ball_bottom(leg, None, q, R, rates, tol2, _sqrt, _bad_float)


@njit(inline='always', **OPTIONS)  # no call: arrays passed to a call are refcounted
def _put(block: Any, row: int, leg: int, s: int, v: Any) -> None:
    """Vector ``v`` of one leg into component-major rows ``row + 3 k + leg`` (none if < 0)."""
    if row >= 0:
        block[row + leg, s] = v[0]
        block[row + 3 + leg, s] = v[1]
        block[row + 6 + leg, s] = v[2]


@njit(inline='always', **OPTIONS)  # no call: arrays passed to a call are refcounted
def _vec(a: Any, s: int) -> tuple[float, float, float]:
    return (a[s, 0], a[s, 1], a[s, 2])


@njit(**OPTIONS)
def ik_loop(ball_top: bool, has_height: bool, legs: Any, q: Any, R: Any, q_dot: Any,
            omega: Any, q_ddot: Any, omega_dot: Any, q_dddot: Any, omega_ddot: Any,
            n_levels: int, tol2: float, vec_rows: Any, sca_rows: Any, block: Any,
            reachable: Any, cos_g: Any) -> None:
    """All samples and legs.

    ``legs`` (3, 7) per leg ``(l, 1/l, p_x, p_y, p_z, sin a, cos a)`` (``p_z`` unused unless
    ``has_height``); ``q`` (n, 3); ``R`` (n, 9) row-major; the rates (n, 3) each (those of
    the levels above ``n_levels`` are not read: any array, e.g. (1, 3)). ``vec_rows`` (10,):
    first block row of ``p, top, b, r, x, y, z, bd, bdd, bddd`` (-1: not stored);
    ``sca_rows`` (5,): of ``gd, gdd, gddd, gamma, elevation``. ``block`` (rows, n),
    ``reachable`` (3, n) and ``cos_g`` (3, n) are written; the rows of ``gamma`` and
    ``elevation`` hold ``sin(gamma)`` and ``sin(elevation)`` (the caller takes the angles).
    """
    n = q.shape[0]
    zero = (0.0, 0.0, 0.0)
    for s in range(n):
        _sample(ball_top, has_height, legs, q, R, q_dot, omega, q_ddot, omega_dot, q_dddot,
                omega_ddot, n_levels, tol2, vec_rows, sca_rows, block, reachable, cos_g, s,
                zero)


@njit(inline='always', **OPTIONS)  # no call: arrays passed to a call are refcounted
def _sample(ball_top: bool, has_height: bool, legs: Any, q: Any, R: Any, q_dot: Any,
            omega: Any, q_ddot: Any, omega_dot: Any, q_dddot: Any, omega_ddot: Any,
            n_levels: int, tol2: float,
            vec_rows: Any, sca_rows: Any, block: Any, reachable: Any, cos_g: Any, s: int,
            zero: tuple[float, float, float]) -> None:
    """Sample ``s`` (see :func:`ik_loop`)."""
    qs = _vec(q, s)
    Rs = (R[s, 0], R[s, 1], R[s, 2], R[s, 3], R[s, 4], R[s, 5], R[s, 6],
          R[s, 7], R[s, 8])
    v = _vec(q_dot, s) if n_levels >= 1 else zero
    w = _vec(omega, s) if n_levels >= 1 else zero
    a = _vec(q_ddot, s) if n_levels >= 2 else zero
    u = _vec(omega_dot, s) if n_levels >= 2 else zero
    j = _vec(q_dddot, s) if n_levels >= 3 else zero
    k = _vec(omega_ddot, s) if n_levels >= 3 else zero
    rs = (v, w, a, u, j, k)
    for i in range(3):
        leg = (legs[i, 0], legs[i, 1], legs[i, 2], legs[i, 3], legs[i, 4], legs[i, 5],
               legs[i, 6])
        res = leg_core(ball_top, has_height, leg, qs, Rs, rs, tol2)
        reachable[i, s] = res[0]
        _put(block, vec_rows[0], i, s, res[1])
        _put(block, vec_rows[1], i, s, res[2])
        _put(block, vec_rows[2], i, s, res[4])
        _put(block, vec_rows[3], i, s, res[3])
        _put(block, vec_rows[4], i, s, res[5])
        _put(block, vec_rows[5], i, s, res[6])
        _put(block, vec_rows[6], i, s, res[7])
        if n_levels >= 1:
            _put(block, vec_rows[7], i, s, res[12])
            block[sca_rows[0] + i, s] = res[11]
        if n_levels >= 2:
            _put(block, vec_rows[8], i, s, res[14])
            block[sca_rows[1] + i, s] = res[13]
        if n_levels >= 3:
            _put(block, vec_rows[9], i, s, res[16])
            block[sca_rows[2] + i, s] = res[15]
        # the angles are taken by numpy afterwards (its asin/atan2, not numba's, so that
        # the results equal the numpy path's bit for bit): sin_g, sin_e here, cos_g apart
        block[sca_rows[3] + i, s] = res[8]
        block[sca_rows[4] + i, s] = res[10]
        cos_g[i, s] = res[9]
