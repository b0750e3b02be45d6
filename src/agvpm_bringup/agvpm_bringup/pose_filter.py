"""Velocity and acceleration of the platform from a stream of stamped poses.

For sources that publish only ``geometry_msgs/PoseStamped`` on ``/platform/pose``. The
filter is a one-sided local quadratic fit (a Savitzky-Golay filter for uneven stamps): over
the last ``window`` poses it fits, by least squares, ``x(t) = x0 + v (t - t_k) + a (t - t_k)^2
/ 2`` to the positions and, for the orientation, to the rotation vectors of ``R_j R_k^T``
(world frame, small angles within a window), and reports ``v``, ``a``, ``omega`` and
``omega_dot`` at the newest sample ``t_k``. It is exact for motions of constant acceleration
and adds no lag at the newest sample; noise is averaged over the window. Fewer than three
poses give zero velocity and acceleration. Pure numpy.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import NDArray

from agvpm_bringup.governor import PlatformMotion
from agvpm_kinematics.rotation import matrix_to_rotvec, quat_to_matrix

FloatArray = NDArray[np.float64]


class PoseDifferentiator:
    """Streaming estimate of twist and acceleration from poses (see module docstring).

    Parameters
    ----------
    quaternion_tolerance : float
        Unused here (the caller validates); kept so the filter and the controller agree.
    window : int
        Number of poses in the fit (>= 3). Default 7 (70 ms at 100 Hz).
    max_gap : float
        A gap between poses longer than this [s] restarts the fit (the motion before the
        gap says nothing about the motion after it).
    """

    def __init__(self, quaternion_tolerance: float = 1e-3, window: int = 7,
                 max_gap: float = 0.25) -> None:
        if window < 3:
            raise ValueError('window must be >= 3')
        self.window = window
        self.max_gap = max_gap
        self.samples: deque[tuple[float, FloatArray, FloatArray]] = deque(maxlen=window)

    def reset(self) -> None:
        """Forget the history."""
        self.samples.clear()

    def update(self, t: float, q: FloatArray, quat: FloatArray) -> PlatformMotion:
        """Add a pose; return the motion estimate at ``t``.

        Parameters
        ----------
        t : float
            Stamp [s], increasing.
        q : ndarray (3,)
            Position, world [m].
        quat : ndarray (4,)
            Unit orientation quaternion (x, y, z, w), platform to world.
        """
        R = quat_to_matrix(quat)
        if self.samples and t - self.samples[-1][0] > self.max_gap:
            self.samples.clear()
        self.samples.append((t, np.asarray(q, dtype=np.float64), R))
        z = np.zeros(3)
        if len(self.samples) < 3:
            return PlatformMotion(t, q, R, z, z, z, z)
        ts = np.array([s[0] for s in self.samples]) - t
        pos = np.array([s[1] for s in self.samples])
        rot = np.array([matrix_to_rotvec(s[2] @ R.T) for s in self.samples])
        # columns: 1, dt, dt^2 / 2
        A = np.stack([np.ones_like(ts), ts, 0.5 * ts * ts], axis=1)
        coef_q, *_ = np.linalg.lstsq(A, pos, rcond=None)
        coef_r, *_ = np.linalg.lstsq(A, rot, rcond=None)
        return PlatformMotion(t, q, R, coef_q[1], coef_r[1], coef_q[2], coef_r[2])
