"""Platform forward kinematics: the pose from the AGV reference points (Newton's method).

Unknowns: the platform position ``q`` and a world-frame rotation increment ``delta``
(``R <- exp([delta]x) R``), six in all. Constraints, two per leg (paper eqs. 1-2, 14-16 read
backwards), with ``e_i = q + R p^i - b_i`` (the leg vector ``r_i``):

* ``f_i = |e_i| - l_i = 0`` (fixed leg length),
* ``g_i = e_i . x_i = 0`` (the leg lies in its plane, normal to the revolute axis), with
  ``x_i`` fixed in the world for ``ball_top`` and ``x_i = R x^p_i`` for ``ball_bottom``.

Analytic Jacobian, for a step ``(dq, delta)``:
``df_i = e^_i . dq + (p_abs^i x e^_i) . delta`` with ``e^ = e / |e|``;
``dg_i = x_i . dq + (p_abs^i x x_i) . delta`` (ball_top) or
``dg_i = x_i . dq + (x_i x (q - b_i)) . delta`` (ball_bottom, since ``x_i`` turns with the
platform).

The mechanism has several assembly modes; Newton converges to the one nearest the guess.
The inverse kinematics picks the mode with the legs leaning outward, so a guess near the
expected pose (e.g. the previous sample) is needed to recover it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .mechanism import Mechanism
from .rotation import _SMALL_ANGLE, rotvec_to_matrix

__all__ = ['FKResult', 'forward_kinematics']

# Largest rotation [rad] of one Newton step; steps are scaled down beyond it (far from the
# solution only: near it the steps are tiny and this never acts).
_MAX_ROTATION_STEP = 0.5


@dataclass(frozen=True)
class FKResult:
    """Result of :func:`forward_kinematics` for batch shape ``S``.

    Attributes
    ----------
    q : ndarray, shape S + (3,)
        Platform mass centre, world frame [m].
    R : ndarray, shape S + (3, 3)
        ``platform_to_world`` rotation matrix.
    converged : ndarray of bool, shape S
        ``residual <= tol`` reached within ``max_iter`` iterations.
    iterations : ndarray of int, shape S
        Newton steps taken per sample.
    residual : ndarray, shape S
        Largest absolute constraint violation at the returned pose [m]; NaN if the
        iteration broke down.
    """

    q: NDArray[np.float64]
    R: NDArray[np.float64]
    converged: NDArray[np.bool_]
    iterations: NDArray[np.int64]
    residual: NDArray[np.float64]


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cross product over the last axis (cheaper than np.cross on small batches)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _solve6(a: list[list[float]], rhs: list[float]) -> list[float] | None:
    """x with a x = rhs (6 x 6, Gaussian elimination with partial pivoting, the inputs
    are overwritten); None when a pivot is zero or not finite."""
    n = 6
    for col in range(n):
        piv = max(range(col, n), key=lambda r: abs(a[r][col]))
        big = a[piv][col]
        if big == 0.0 or not math.isfinite(big):
            return None
        if piv != col:
            a[col], a[piv] = a[piv], a[col]
            rhs[col], rhs[piv] = rhs[piv], rhs[col]
        row = a[col]
        for r in range(col + 1, n):
            factor = a[r][col] / big
            if factor != 0.0:
                target = a[r]
                for c in range(col + 1, n):
                    target[c] -= factor * row[c]
                rhs[r] -= factor * rhs[col]
    x = [0.0] * n
    for r in range(n - 1, -1, -1):
        row = a[r]
        acc = rhs[r]
        for c in range(r + 1, n):
            acc -= row[c] * x[c]
        x[r] = acc / row[r]
    return x


def _cross3(a: list[float], b: list[float]) -> list[float]:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _rotvec_matrix3(phi: list[float]) -> list[list[float]]:
    """:func:`rotvec_to_matrix` of one rotation vector, on floats (the same formula)."""
    t2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    t = math.sqrt(t2)
    if t < _SMALL_ANGLE:
        a, b = 1.0 - t2 / 6.0 + t2 * t2 / 120.0, 0.5 - t2 / 24.0 + t2 * t2 / 720.0
    else:
        a, b = math.sin(t) / t, (1.0 - math.cos(t)) / (t * t)
    x, y, z = phi
    K = [[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]
    return [[(1.0 if r == c else 0.0) + a * K[r][c]
             + b * (K[r][0] * K[0][c] + K[r][1] * K[1][c] + K[r][2] * K[2][c])
             for c in range(3)] for r in range(3)]


def _fk_one(mech: Mechanism, b: list[list[float]], q: list[float], R: list[list[float]],
            tol: float, max_iter: int) -> FKResult | None:
    """:func:`forward_kinematics` of one pose on floats (see its Notes); None when the
    Jacobian is singular at some step (the batch path then takes the pose)."""
    attach = mech.attach_platform.tolist()
    axis = mech.joint_axis.tolist()
    lengths = mech.leg_length.tolist()
    ball_top = mech.layout == 'ball_top'
    residual, converged, iterations = math.nan, False, 0
    for it in range(max_iter + 1):
        f = [0.0] * 6
        legs = []
        for i in range(3):
            a_i = attach[i]
            p = [R[r][0] * a_i[0] + R[r][1] * a_i[1] + R[r][2] * a_i[2] for r in range(3)]
            x_i = axis[i]
            x = x_i if ball_top else [R[r][0] * x_i[0] + R[r][1] * x_i[1] + R[r][2] * x_i[2]
                                      for r in range(3)]
            e = [q[r] + p[r] - b[i][r] for r in range(3)]
            length = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
            f[i] = length - lengths[i]
            f[3 + i] = e[0] * x[0] + e[1] * x[1] + e[2] * x[2]
            legs.append((p, x, e, length))
        res = max(abs(v) for v in f) if all(v == v for v in f) else math.nan
        residual = res
        converged = res <= tol
        if converged or not math.isfinite(res) or it == max_iter:
            break
        jac: list[list[float]] = [[], [], [], [], [], []]
        for i, (p, x, e, length) in enumerate(legs):
            e_hat = [e[0] / length, e[1] / length, e[2] / length]
            jac[i] = e_hat + _cross3(p, e_hat)
            jac[3 + i] = list(x) + (_cross3(p, x) if ball_top else
                                    _cross3(x, [q[r] - b[i][r] for r in range(3)]))
        step = _solve6(jac, [-v for v in f])
        if step is None:
            return None
        rot = math.sqrt(step[3] * step[3] + step[4] * step[4] + step[5] * step[5])
        scale = min(1.0, _MAX_ROTATION_STEP / max(rot, 1e-300))
        step = [v * scale for v in step]
        q = [q[r] + step[r] for r in range(3)]
        E = _rotvec_matrix3(step[3:])
        R = [[E[r][0] * R[0][c] + E[r][1] * R[1][c] + E[r][2] * R[2][c] for c in range(3)]
             for r in range(3)]
        iterations += 1
    return FKResult(q=np.array(q), R=np.array(R), converged=np.array(converged),
                    iterations=np.array(iterations, dtype=np.int64),
                    residual=np.array(residual if math.isfinite(residual) else math.nan))


def _residual(mech: Mechanism, q: NDArray[np.float64], R: NDArray[np.float64],
              b: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    """Constraints (n, 6) and the pieces of the Jacobian, for n samples."""
    p = np.matmul(R, mech.attach_platform.T).swapaxes(-1, -2)           # (n, 3 legs, 3)
    if mech.layout == 'ball_top':
        x = np.broadcast_to(mech.joint_axis, p.shape)
    else:
        x = np.matmul(R, mech.joint_axis.T).swapaxes(-1, -2)
    e = q[:, None, :] + p - b
    length = np.sqrt(np.sum(e * e, axis=-1))
    f = np.concatenate([length - mech.leg_length, np.sum(e * x, axis=-1)], axis=-1)
    return f, p, x, e, length


def forward_kinematics(mech: Mechanism, b: ArrayLike, q_guess: ArrayLike, R_guess: ArrayLike,
                       tol: float = 1e-12, max_iter: int = 50) -> FKResult:
    """Platform pose from the AGV reference points (Newton on 6 unknowns, batched).

    Parameters
    ----------
    mech : Mechanism
        Geometry and joint layout.
    b : array_like, shape (..., 3, 3)
        AGV reference points (lower joint centres) per leg, world frame [m].
    q_guess : array_like, shape (..., 3)
        Initial platform position, world frame [m].
    R_guess : array_like, shape (..., 3, 3)
        Initial ``platform_to_world`` rotation (must be a rotation matrix).
    tol : float
        Convergence threshold on the largest constraint violation [m].
    max_iter : int
        Largest number of Newton steps.

    Returns
    -------
    FKResult
        Batch shape ``S`` is the broadcast of the batch shapes of the inputs. Samples that
        do not converge keep their last iterate and are flagged ``converged = False``.

    Notes
    -----
    One pose (``b`` (3, 3), ``q_guess`` (3,), ``R_guess`` (3, 3)) is solved on Python
    floats (numpy's per-call cost is most of the batch path's time for one sample), with
    the same iteration; its linear solve is Gaussian elimination with partial pivoting
    instead of LAPACK's, so the iterates agree with the batch's to rounding (tested to
    1e-12 m and rad), the number of steps and the verdict alike. A singular Jacobian hands
    the pose to the batch path (pseudo-inverse).
    """
    b_arr = np.asarray(b, dtype=np.float64)
    q0 = np.asarray(q_guess, dtype=np.float64)
    R0 = np.asarray(R_guess, dtype=np.float64)
    if b_arr.ndim < 2 or b_arr.shape[-2:] != (3, 3):
        raise ValueError(f'b: expected shape (..., 3, 3), got {b_arr.shape}')
    if q0.ndim < 1 or q0.shape[-1] != 3:
        raise ValueError(f'q_guess: expected shape (..., 3), got {q0.shape}')
    if R0.ndim < 2 or R0.shape[-2:] != (3, 3):
        raise ValueError(f'R_guess: expected shape (..., 3, 3), got {R0.shape}')
    if max_iter < 0:
        raise ValueError(f'max_iter must be >= 0, got {max_iter}')
    if b_arr.shape == (3, 3) and q0.shape == (3,) and R0.shape == (3, 3):
        one = _fk_one(mech, b_arr.tolist(), q0.tolist(), R0.tolist(), tol, max_iter)
        if one is not None:
            return one
    shape = np.broadcast_shapes(b_arr.shape[:-2], q0.shape[:-1], R0.shape[:-2])
    n = int(np.prod(shape, dtype=np.int64))
    bb = np.broadcast_to(b_arr, shape + (3, 3)).reshape(n, 3, 3)
    q = np.array(np.broadcast_to(q0, shape + (3,)).reshape(n, 3))
    R = np.array(np.broadcast_to(R0, shape + (3, 3)).reshape(n, 3, 3))
    ball_top = mech.layout == 'ball_top'
    residual = np.full(n, np.nan)
    converged = np.zeros(n, dtype=bool)
    iterations = np.zeros(n, dtype=np.int64)
    active = np.arange(n)
    for it in range(max_iter + 1):
        qa, Ra, ba = q[active], R[active], bb[active]
        f, p, x, e, length = _residual(mech, qa, Ra, ba)
        res = np.max(np.abs(f), axis=-1)
        residual[active] = res
        done = res <= tol
        converged[active] = done
        keep = ~done & np.isfinite(res)
        if it == max_iter or not np.any(keep):
            break
        active, qa, Ra, ba = active[keep], qa[keep], Ra[keep], ba[keep]
        f, p, x, e, length = f[keep], p[keep], x[keep], e[keep], length[keep]
        e_hat = e / length[..., None]
        jac = np.empty((active.size, 6, 6))
        jac[:, 0:3, 0:3] = e_hat
        jac[:, 0:3, 3:6] = _cross(p, e_hat)
        jac[:, 3:6, 0:3] = x
        jac[:, 3:6, 3:6] = _cross(p, x) if ball_top else _cross(x, qa[:, None, :] - ba)
        rhs = -f[..., None]
        try:
            step = np.linalg.solve(jac, rhs)[..., 0]
        except np.linalg.LinAlgError:     # a singular Jacobian somewhere in the batch
            step = (np.linalg.pinv(jac) @ rhs)[..., 0]
        rot = np.sqrt(np.sum(step[:, 3:] ** 2, axis=-1))
        scale = np.minimum(1.0, _MAX_ROTATION_STEP / np.maximum(rot, 1e-300))
        step = step * scale[:, None]
        q[active] = qa + step[:, :3]
        R[active] = rotvec_to_matrix(step[:, 3:]) @ Ra
        iterations[active] += 1
    residual = np.where(np.isfinite(residual), residual, np.nan)
    return FKResult(q=q.reshape(shape + (3,)), R=R.reshape(shape + (3, 3)),
                    converged=converged.reshape(shape), iterations=iterations.reshape(shape),
                    residual=residual.reshape(shape))
