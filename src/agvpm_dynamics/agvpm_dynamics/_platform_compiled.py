"""The batched platform inverse dynamics compiled (see :mod:`agvpm_kinematics.compiled`).

Imported by :func:`agvpm_dynamics.platform_inverse_dynamics` only for large batches;
importing it imports numba. The wrench and leg-force cores of :mod:`agvpm_dynamics.platform`
run unchanged on the floats of one sample inside a loop compiled by numba; this module only
moves numbers in and out, into the arrays the numpy path fills.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from agvpm_kinematics.compiled import OPTIONS, compile_functions

from . import platform

# (the float-path helpers _recip_float, _sqrt_float are compiled for the one-sample chain,
# agvpm_dynamics._chain_compiled, which takes its cores from here)
_cores = compile_functions(platform, ('_cross', '_sub', '_mat_vec', '_mat_t_vec',
                                      '_wrench_core', '_one_leg', '_legs_core', '_leg_inputs',
                                      '_leg_outputs', '_recip_float', '_sqrt_float'),
                           inline='always')
_wrench_core = _cores['_wrench_core']
_legs_core = _cores['_legs_core']
_leg_inputs = _cores['_leg_inputs']
_leg_outputs = _cores['_leg_outputs']


@njit(inline='always', **OPTIONS)
def _recip(x: float) -> float:
    return 1.0 / x  # +-inf at 0 (error_model 'numpy'), as on arrays


@njit(inline='always', **OPTIONS)
def _sqrt(x: float) -> float:
    return np.sqrt(x)


@njit(inline='always', **OPTIONS)  # no call: arrays passed to a call are refcounted
def _leg(a: Any, s: int, i: int) -> tuple[float, float, float]:
    return (a[s, i, 0], a[s, i, 1], a[s, i, 2])


@njit(**OPTIONS)
def leg_forces_loop(ball_top: bool, l2: float, mass: float, gravity: Any, inertia: Any,
                    p_abs: Any, r: Any, x: Any, y: Any, R: Any, omega: Any, omega_dot: Any,
                    q_ddot: Any, force: Any, force_on_agv: Any, moment: Any, axial: Any,
                    transverse: Any, normal: Any, mu: Any, condition: Any) -> None:
    """All samples: inputs ``(n, 3, 3)`` per leg, ``R`` (n, 9) row-major, rates (n, 3);
    ``gravity`` (3,) and ``inertia`` (9,) tuples. Writes the component-major outputs
    ``force``, ``force_on_agv``, ``moment`` (3, 3, n), ``axial`` ... ``mu`` (3, n) and
    ``condition`` (n,), as the numpy path of ``platform_inverse_dynamics``."""
    for s in range(R.shape[0]):
        Rs = (R[s, 0], R[s, 1], R[s, 2], R[s, 3], R[s, 4], R[s, 5], R[s, 6], R[s, 7], R[s, 8])
        wrench_f, wrench_m = _wrench_core(
            mass, gravity, inertia, Rs, (omega[s, 0], omega[s, 1], omega[s, 2]),
            (omega_dot[s, 0], omega_dot[s, 1], omega_dot[s, 2]),
            (q_ddot[s, 0], q_ddot[s, 1], q_ddot[s, 2]))
        ps = (_leg(p_abs, s, 0), _leg(p_abs, s, 1), _leg(p_abs, s, 2))
        rs = (_leg(r, s, 0), _leg(r, s, 1), _leg(r, s, 2))
        f, condition[s] = _legs_core(_leg_inputs(ball_top, ps, rs),
                                     (_leg(y, s, 0), _leg(y, s, 1), _leg(y, s, 2)),
                                     wrench_f, wrench_m, l2, _recip, _sqrt)
        for i in range(3):
            fi = f[i]
            # (mu is inf at lift-off here already; the caller sets that for both paths)
            mom, axial[i, s], transverse[i, s], _, mu[i, s] = _leg_outputs(
                fi, rs[i], _leg(x, s, i), _sqrt)
            for k in range(3):
                force[k, i, s] = fi[k]
                force_on_agv[k, i, s] = -fi[k]
                moment[k, i, s] = mom[k]
            normal[i, s] = fi[2]
