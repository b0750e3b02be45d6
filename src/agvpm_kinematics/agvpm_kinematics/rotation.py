"""Rotation helpers: quaternions, rotation matrices, rotation vectors.

Conventions
-----------
* Quaternions are stored in ROS order ``(x, y, z, w)``; the scalar part is last.
* A rotation matrix ``R`` maps platform-frame components to world-frame components
  (``platform_to_world``): ``v_world = R @ v_platform``.
* A rotation vector ``phi`` (axis times angle, [rad]) is mapped to a matrix by the exponential
  map ``R = exp([phi]x)`` (Rodrigues' formula); the logarithm returns the angle in ``[0, pi]``.
* Everything is batched over leading axes and vectorised; no Python loop over samples.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    'skew',
    'quat_to_matrix',
    'matrix_to_quat',
    'rotvec_to_matrix',
    'matrix_to_rotvec',
    'quat_norm_error',
    'check_unit_quaternion',
    'normalize_quat',
]

# Below this angle [rad] the Rodrigues coefficients are evaluated from their Taylor series,
# which is accurate to double precision there (next omitted term ~ angle**6 / 5040).
_SMALL_ANGLE = 1e-3


def skew(v: ArrayLike) -> NDArray[np.float64]:
    """Cross-product (skew-symmetric) matrix ``[v]x`` with ``[v]x @ u == cross(v, u)``.

    Parameters
    ----------
    v : array_like, shape (..., 3)
        Vector, any frame, any unit.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Skew-symmetric matrix, same frame and unit as ``v``.
    """
    v = np.asarray(v, dtype=np.float64)
    if v.shape[-1:] != (3,):
        raise ValueError(f'skew: expected shape (..., 3), got {v.shape}')
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def quat_norm_error(quat: ArrayLike) -> NDArray[np.float64]:
    """Deviation of a quaternion's norm from one.

    Parameters
    ----------
    quat : array_like, shape (..., 4)
        Quaternion ``(x, y, z, w)``.

    Returns
    -------
    ndarray, shape (...)
        ``| ||quat|| - 1 |`` (dimensionless).
    """
    quat = np.asarray(quat, dtype=np.float64)
    if quat.shape[-1:] != (4,):
        raise ValueError(f'quaternion: expected shape (..., 4) in (x, y, z, w), got {quat.shape}')
    return np.abs(np.sqrt(np.sum(quat * quat, axis=-1)) - 1.0)


def check_unit_quaternion(quat: ArrayLike, atol: float = 1e-6) -> NDArray[np.float64]:
    """Validate that quaternions are finite and of unit norm; return them as float arrays.

    Parameters
    ----------
    quat : array_like, shape (..., 4)
        Quaternion ``(x, y, z, w)``.
    atol : float
        Largest accepted ``| ||quat|| - 1 |`` (dimensionless).

    Returns
    -------
    ndarray, shape (..., 4)
        The input as a float64 array (not renormalised).

    Raises
    ------
    ValueError
        If any quaternion is non-finite or its norm differs from one by more than ``atol``.
    """
    quat = np.asarray(quat, dtype=np.float64)
    err = quat_norm_error(quat)
    if not np.all(np.isfinite(quat)):
        raise ValueError('quaternion contains non-finite values')
    worst = float(np.max(err)) if err.size else 0.0
    if worst > atol:
        raise ValueError(
            f'quaternion (x, y, z, w) is not normalised: | |q| - 1 | = {worst:.3g} > {atol:.3g}'
        )
    return quat


def normalize_quat(quat: ArrayLike) -> NDArray[np.float64]:
    """Scale quaternions to unit norm.

    Parameters
    ----------
    quat : array_like, shape (..., 4)
        Quaternion ``(x, y, z, w)``; must be non-zero.

    Returns
    -------
    ndarray, shape (..., 4)
        Unit quaternion ``(x, y, z, w)``.
    """
    quat = np.asarray(quat, dtype=np.float64)
    if quat.shape == (4,):   # one: on floats (numpy's per-call cost dominates), same result
        x, y, z, w = quat.tolist()
        n = math.sqrt(x * x + y * y + z * z + w * w)
        if n == 0.0:
            raise ValueError('cannot normalise a zero quaternion')
        return np.array([x / n, y / n, z / n, w / n])
    if quat.shape[-1:] != (4,):
        raise ValueError(f'quaternion: expected shape (..., 4) in (x, y, z, w), got {quat.shape}')
    norm = np.sqrt(np.sum(quat * quat, axis=-1, keepdims=True))
    if np.any(norm == 0.0):
        raise ValueError('cannot normalise a zero quaternion')
    return quat / norm


def quat_to_matrix(quat: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix of a unit quaternion.

    Parameters
    ----------
    quat : array_like, shape (..., 4)
        Unit quaternion ``(x, y, z, w)`` of ``platform_to_world`` (or any ``a_to_b``).
        It is not renormalised; check it with :func:`check_unit_quaternion` if it comes from
        outside.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Rotation matrix ``R`` with ``v_b = R @ v_a``.
    """
    quat = np.asarray(quat, dtype=np.float64)
    if quat.shape == (4,):   # one: on floats (numpy's per-call cost dominates), same result
        x, y, z, w = quat.tolist()
        return np.array([1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w),
                         2.0 * (x * z + y * w), 2.0 * (x * y + z * w),
                         1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w),
                         2.0 * (x * z - y * w), 2.0 * (y * z + x * w),
                         1.0 - 2.0 * (x * x + y * y)]).reshape(3, 3)
    if quat.shape[-1:] != (4,):
        raise ValueError(f'quaternion: expected shape (..., 4) in (x, y, z, w), got {quat.shape}')
    x, y, z, w = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    out = np.empty(quat.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    out[..., 0, 1] = 2.0 * (x * y - z * w)
    out[..., 0, 2] = 2.0 * (x * z + y * w)
    out[..., 1, 0] = 2.0 * (x * y + z * w)
    out[..., 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    out[..., 1, 2] = 2.0 * (y * z - x * w)
    out[..., 2, 0] = 2.0 * (x * z - y * w)
    out[..., 2, 1] = 2.0 * (y * z + x * w)
    out[..., 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return out


def matrix_to_quat(R: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion of a rotation matrix (Shepperd's method, numerically robust).

    Parameters
    ----------
    R : array_like, shape (..., 3, 3)
        Rotation matrix ``a_to_b``.

    Returns
    -------
    ndarray, shape (..., 4)
        Unit quaternion ``(x, y, z, w)`` with ``w >= 0`` (the sign is fixed so that the
        result is unique; ``q`` and ``-q`` are the same rotation).
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape == (3, 3):   # one: on floats (numpy's per-call cost dominates), same result
        return np.array(_matrix_to_quat_one(R.ravel().tolist()))
    if R.shape[-2:] != (3, 3):
        raise ValueError(f'rotation matrix: expected shape (..., 3, 3), got {R.shape}')
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    trace = m00 + m11 + m22
    # Candidates 4*w^2, 4*x^2, 4*y^2, 4*z^2 (minus one); pick the largest for conditioning.
    cand = np.stack([1.0 + 2.0 * m00 - trace, 1.0 + 2.0 * m11 - trace,
                     1.0 + 2.0 * m22 - trace, 1.0 + trace], axis=-1)
    k = np.argmax(cand, axis=-1)
    s = 2.0 * np.sqrt(np.maximum(np.take_along_axis(cand, k[..., None], axis=-1)[..., 0],
                                 1e-300))
    d21 = R[..., 2, 1] - R[..., 1, 2]
    d02 = R[..., 0, 2] - R[..., 2, 0]
    d10 = R[..., 1, 0] - R[..., 0, 1]
    s01 = R[..., 0, 1] + R[..., 1, 0]
    s02 = R[..., 0, 2] + R[..., 2, 0]
    s12 = R[..., 1, 2] + R[..., 2, 1]
    quat = np.empty(R.shape[:-2] + (4,))
    # k == 3: w largest.
    quat[..., 0] = np.select([k == 0, k == 1, k == 2], [0.25 * s, s01 / s, s02 / s], d21 / s)
    quat[..., 1] = np.select([k == 0, k == 1, k == 2], [s01 / s, 0.25 * s, s12 / s], d02 / s)
    quat[..., 2] = np.select([k == 0, k == 1, k == 2], [s02 / s, s12 / s, 0.25 * s], d10 / s)
    quat[..., 3] = np.select([k == 0, k == 1, k == 2], [d21 / s, d02 / s, d10 / s], 0.25 * s)
    quat = np.where(quat[..., 3:4] < 0.0, -quat, quat)
    return quat / np.sqrt(np.sum(quat * quat, axis=-1, keepdims=True))


def _matrix_to_quat_one(m: list[float]) -> list[float]:
    """:func:`matrix_to_quat` of one matrix (row-major, 9 floats), operation for operation
    as the batch: the same candidate (the first largest, a NaN first), the same roundings."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m
    trace = m00 + m11 + m22
    cand = (1.0 + 2.0 * m00 - trace, 1.0 + 2.0 * m11 - trace, 1.0 + 2.0 * m22 - trace,
            1.0 + trace)
    k = 0
    for j in (1, 2, 3):          # np.argmax: the first maximum, the first NaN if any
        if cand[k] != cand[k]:
            break
        if cand[j] != cand[j] or cand[j] > cand[k]:
            k = j
    s = 2.0 * math.sqrt(max(cand[k], 1e-300))   # max keeps a NaN first argument
    d21, d02, d10 = m21 - m12, m02 - m20, m10 - m01
    s01, s02, s12 = m01 + m10, m02 + m20, m12 + m21
    if k == 0:
        q = [0.25 * s, s01 / s, s02 / s, d21 / s]
    elif k == 1:
        q = [s01 / s, 0.25 * s, s12 / s, d02 / s]
    elif k == 2:
        q = [s02 / s, s12 / s, 0.25 * s, d10 / s]
    else:
        q = [d21 / s, d02 / s, d10 / s, 0.25 * s]
    if q[3] < 0.0:
        q = [-v for v in q]
    norm = math.sqrt(((q[0] * q[0] + q[1] * q[1]) + q[2] * q[2]) + q[3] * q[3])
    return [v / norm for v in q]


def rotvec_to_matrix(rotvec: ArrayLike) -> NDArray[np.float64]:
    """Exponential map: rotation matrix of a rotation vector (Rodrigues' formula).

    Parameters
    ----------
    rotvec : array_like, shape (..., 3)
        Rotation vector ``phi = angle * axis`` [rad], expressed in the frame the rotation acts
        in (world for a world-frame increment ``R <- exp(phi) R``).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``exp([phi]x) = I + sin(t)/t [phi]x + (1 - cos(t))/t^2 [phi]x^2``, ``t = |phi|``.
    """
    phi = np.asarray(rotvec, dtype=np.float64)
    if phi.shape[-1:] != (3,):
        raise ValueError(f'rotation vector: expected shape (..., 3), got {phi.shape}')
    t2 = np.sum(phi * phi, axis=-1)
    t = np.sqrt(t2)
    small = t < _SMALL_ANGLE
    t_safe = np.where(small, 1.0, t)
    a = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, np.sin(t_safe) / t_safe)
    b = np.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0,
                 (1.0 - np.cos(t_safe)) / (t_safe * t_safe))
    K = skew(phi)
    eye = np.broadcast_to(np.eye(3), K.shape)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def matrix_to_rotvec(R: ArrayLike) -> NDArray[np.float64]:
    """Logarithm map: rotation vector of a rotation matrix.

    Goes through the quaternion (Shepperd's method), which stays accurate near angle 0 and
    near angle pi where ``arccos((trace - 1) / 2)`` loses precision.

    Parameters
    ----------
    R : array_like, shape (..., 3, 3)
        Rotation matrix.

    Returns
    -------
    ndarray, shape (..., 3)
        Rotation vector ``angle * axis`` [rad] with ``angle`` in ``[0, pi]``.
    """
    quat = matrix_to_quat(R)
    v = quat[..., :3]
    w = quat[..., 3]
    sin_half = np.sqrt(np.sum(v * v, axis=-1))
    angle = 2.0 * np.arctan2(sin_half, w)
    small = sin_half < 1e-12
    # angle / sin(angle / 2) -> 2 as the angle -> 0 (w -> 1).
    scale = np.where(small, 2.0 / np.where(small, w, 1.0),
                     angle / np.where(small, 1.0, sin_half))
    return scale[..., None] * v
