"""One sample of the chain compiled (see :mod:`agvpm_kinematics.compiled`).

Imported by :class:`agvpm_dynamics.chain.ChainStepper` only when it is made with
``compiled=True``; importing it imports numba. The same component functions as the float
path run here, compiled as they are: the platform IK layout cores of
:mod:`agvpm_kinematics.ik`, the wrench, leg-force and per-leg output cores of
:mod:`agvpm_dynamics.platform` and the steer and drive cores of
:mod:`agvpm_agv.kinematics` and :mod:`agvpm_agv.dynamics`. This module only moves their
numbers into flat blocks; the trigonometric functions (``asin``/``atan2`` of the leg angles,
``atan2`` of the AGV velocity, ``cos``/``sin`` of the steer angle) are left to numpy, so the
results equal the float path's bit for bit.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from agvpm_agv import dynamics as agv_dynamics
from agvpm_agv import kinematics as agv_kinematics
from agvpm_kinematics._ik_compiled import leg_core
from agvpm_kinematics.compiled import OPTIONS, compile_functions

from ._platform_compiled import _cores as _pl

_wrench_core, _legs_core, _leg_inputs, _leg_outputs = (
    _pl['_wrench_core'], _pl['_legs_core'], _pl['_leg_inputs'], _pl['_leg_outputs'])
# the float path's reciprocal and square root (not the batch path's): its results
_recip_float, _sqrt_float = _pl['_recip_float'], _pl['_sqrt_float']
_agv = compile_functions(agv_kinematics, ('_steer_one', '_drive_one'), inline='always')
_steer_one, _drive_one = _agv['_steer_one'], _agv['_drive_one']
_drive_torque_one = compile_functions(agv_dynamics, ('_drive_torque_one',),
                                      inline='always')['_drive_torque_one']

#: whether this process has run every signature once (ChainStepper does it at its first
#: compiled construction: compiling or loading the cache then, not at the first command)
warm = False

#: first index in the flat IK vector block of b_dot, b_ddot, b_dddot (ik._VEC_NAMES)
_BD, _BDD, _BDDD = 63, 72, 81


@njit(inline='always', **OPTIONS)
def _hypot(x: float, y: float) -> float:
    return np.hypot(x, y)


@njit(inline='always', **OPTIONS)
def _rint(x: float) -> float:
    return np.rint(x)


@njit(inline='always', **OPTIONS)
def _put3(block: Any, at: int, v: Any) -> None:
    block[at] = v[0]
    block[at + 1] = v[1]
    block[at + 2] = v[2]


@njit(inline='always', **OPTIONS)
def _store_leg(vec: Any, sca: Any, reach: Any, i: int, res: Any) -> None:
    """One leg's IK tuple (``ik._FIELDS``) into the blocks of ``ik._pack_arrays``: vectors
    in the order of ``ik._VEC_NAMES``, scalars sin_e, sin_g, cos_g, gd, gdd, gddd."""
    reach[i] = res[0]
    for k, v in enumerate((res[1], res[2], res[4], res[3], res[5], res[6], res[7], res[12],
                           res[14], res[16])):
        _put3(vec, 9 * k + 3 * i, v)
    for k, x in enumerate((res[10], res[8], res[9], res[11], res[13], res[15])):
        sca[3 * k + i] = x


@njit(**OPTIONS)
def platform_step(ball_top: bool, has_height: bool, legs: Any, q: Any, R: Any, rates: Any,
                  tol2: float, l2: float, mass: float, gravity: Any, inertia: Any,
                  max_mu: float, max_condition: float) -> Any:
    """Platform IK (all four levels) and inverse dynamics of one sample.

    ``legs``: three tuples ``(l, 1/l, p_x, p_y, p_z, sin a, cos a)``; ``q`` (3), ``R`` (9,
    row-major) and ``rates`` (six 3-tuples: q_dot, omega, q_ddot, omega_dot, q_dddot,
    omega_ddot) as tuples. Returns the IK blocks ``vec`` (90), ``sca`` (18), ``reach`` (3)
    and the leg-force blocks ``out`` (49), ``flags`` (8) of ``platform._pack_forces``.
    """
    vec = np.empty(90)
    sca = np.empty(18)
    reach = np.empty(3, dtype=np.bool_)
    res0 = leg_core(ball_top, has_height, legs[0], q, R, rates, tol2)
    res1 = leg_core(ball_top, has_height, legs[1], q, R, rates, tol2)
    res2 = leg_core(ball_top, has_height, legs[2], q, R, rates, tol2)
    _store_leg(vec, sca, reach, 0, res0)
    _store_leg(vec, sca, reach, 1, res1)
    _store_leg(vec, sca, reach, 2, res2)
    p = (res0[1], res1[1], res2[1])
    r = (res0[3], res1[3], res2[3])
    x = (res0[5], res1[5], res2[5])
    y = (res0[6], res1[6], res2[6])
    force, moment = _wrench_core(mass, gravity, inertia, R, rates[1], rates[3], rates[2])
    f, cond = _legs_core(_leg_inputs(ball_top, p, r), y, force, moment, l2, _recip_float,
                         _sqrt_float)
    condition = cond if cond == cond else np.inf
    out = np.zeros(49)
    flags = np.empty(8, dtype=np.bool_)
    finite = True
    for i in range(3):
        fi = f[i]
        m_i, axial, transverse, off, mu = _leg_outputs(fi, r[i], x[i], _sqrt_float)
        _put3(out, 3 * i, fi)
        _put3(out, 9 + 3 * i, (-fi[0], -fi[1], -fi[2]))
        _put3(out, 18 + 3 * i, m_i)
        out[36 + i] = axial
        out[39 + i] = transverse
        out[42 + i] = fi[2]
        out[45 + i] = mu
        finite = finite and np.isfinite(axial) and np.isfinite(transverse)
        flags[2 + i] = off
        flags[5 + i] = mu > max_mu
    out[48] = condition
    flags[0] = not condition <= max_condition
    flags[1] = finite and np.isfinite(condition)
    return vec, sca, reach, out, flags


@njit(**OPTIONS)
def agv_steer(vec: Any, has_jerk: bool, has_dt: bool, dt: float, raw: Any, ref: Any,
              branch: Any, prev_rate: Any, period: float, lo2: float, hi2: float,
              hold: float) -> Any:
    """Steer angle, rate and acceleration of the three AGVs (``agvpm_agv`` ``_steer_one``).

    ``vec``: the IK vector block of :func:`platform_step`; ``raw`` (3): ``atan2`` of the AGV
    velocities (numpy's); ``ref``, ``branch``, ``prev_rate``: the steer state (3-tuples).
    Returns the motion block (5, 3) with rows angle, rate, acceleration filled (drive rows
    zero), the flags block (2, 3) with row held filled, and the new ``ref``, ``branch``.
    """
    motion = np.zeros((5, 3))
    flags = np.zeros((2, 3), dtype=np.bool_)
    new_ref = np.empty(3)
    new_branch = np.empty(3)
    for i in range(3):
        v, a, j = _BD + 3 * i, _BDD + 3 * i, _BDDD + 3 * i
        jx, jy = (vec[j], vec[j + 1]) if has_jerk else (0.0, 0.0)
        res = _steer_one(vec[v], vec[v + 1], vec[a], vec[a + 1], jx, jy, has_jerk, has_dt,
                         dt, raw[i], ref[i], branch[i], prev_rate[i], period, lo2, hi2, hold,
                         _hypot, _rint)
        motion[0, i], motion[1, i], motion[2, i] = res[0], res[1], res[2]
        new_ref[i], new_branch[i], flags[0, i] = res[3], res[4], res[5]
    return motion, flags, new_ref, new_branch


@njit(**OPTIONS)
def agv_finish(vec: Any, out: Any, pflags: Any, reach: Any, motion: Any, mflags: Any,
               cos: Any, sin: Any, branch: Any, radius: float, reverse: bool, c_acc: float,
               c_mass: float, r: float, c_steer: float, max_speed2: float, max_acc: float,
               max_rate: float, max_steer_acc: float, max_drive: float,
               max_steer: float) -> Any:
    """Drive rates (into ``motion`` rows 3, 4 and ``mflags`` row 1), the torques (2, 3) and
    the chain's flags (28: the per-leg flags of ``chain._flags_single`` in its order, then
    ok), from the blocks of :func:`platform_step` and :func:`agv_steer`; ``cos``, ``sin``
    (3) of the steer angles (numpy's)."""
    tau = np.empty((2, 3))
    fl = np.zeros(28, dtype=np.bool_)
    finite = True
    for i in range(3):
        v, a, f = _BD + 3 * i, _BDD + 3 * i, 9 + 3 * i
        angle = motion[0, i]
        drive, drive_acc, rev = _drive_one(angle, cos[i], sin[i], vec[v], vec[v + 1], vec[a],
                                           vec[a + 1], branch[i], radius, reverse)
        motion[3, i], motion[4, i], mflags[1, i] = drive, drive_acc, rev
        tau[0, i] = _drive_torque_one(cos[i], sin[i], drive_acc,
                                      (vec[a], vec[a + 1], vec[a + 2]),
                                      (out[f], out[f + 1], out[f + 2]), c_acc, c_mass, r)
        tau[1, i] = c_steer * motion[2, i]
        vx, vy = vec[v], vec[v + 1]
        fl[i] = not reach[i]
        fl[3 + i] = pflags[2 + i]                     # lift-off
        fl[6 + i] = pflags[5 + i]                     # friction exceeded
        fl[9 + i] = vx * vx + vy * vy > max_speed2
        fl[12 + i] = abs(drive_acc) > max_acc
        fl[15 + i] = abs(motion[1, i]) > max_rate
        fl[18 + i] = abs(motion[2, i]) > max_steer_acc
        fl[21 + i] = abs(tau[0, i]) > max_drive
        fl[24 + i] = abs(tau[1, i]) > max_steer
        finite = (finite and np.isfinite(tau[0, i]) and np.isfinite(tau[1, i])
                  and np.isfinite(angle))
    ok = finite and not pflags[0] and pflags[1]
    for k in range(27):
        ok = ok and not fl[k]
    fl[27] = ok
    return tau, fl
