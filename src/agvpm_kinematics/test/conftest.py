"""Shared helpers for the agvpm_kinematics tests: analytic trajectories and error measures."""

import types
from collections.abc import Callable

import numpy as np
import pytest

from agvpm_kinematics import (
    Mechanism,
    Trajectory,
    compose,
    height_for_leg_angle,
    rotvec_to_matrix,
    segment,
)

TrajFn = Callable[[np.ndarray], Trajectory]


def random_trajectory(rng: np.random.Generator, mech: Mechanism, n_segments: int = 3,
                      span: float = 4.0) -> tuple[TrajFn, list[float]]:
    """A seeded 6-dof trajectory as a function of time, and its segment boundaries.

    Overlapping cycloidal segments with different translation directions and rotation axes,
    composed, so that omega, omega_dot and omega_ddot are not parallel. Starts from a
    slightly tilted pose at the paper's height; stays well inside the workspace.
    """
    q0 = np.array([*rng.uniform(-0.2, 0.2, 2), height_for_leg_angle(mech)])
    R0 = rotvec_to_matrix(rng.uniform(-0.08, 0.08, 3))
    windows = []
    for _ in range(n_segments):
        t0 = rng.uniform(0.0, 0.5 * span)
        windows.append((t0, t0 + rng.uniform(0.8, 0.5 * span)))
    dqs = [np.r_[rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.012, 0.012)]
           for _ in range(n_segments)]
    rotvecs = [rng.uniform(-0.12, 0.12, 3) for _ in range(n_segments)]

    def traj(t: np.ndarray) -> Trajectory:
        out = segment(t, *windows[0], q0, R0, dqs[0], rotvecs[0])
        for (t0, t1), dq, phi in zip(windows[1:], dqs[1:], rotvecs[1:], strict=True):
            out = compose(segment(t, t0, t1, np.zeros(3), np.eye(3), dq, phi), out)
        return out

    return traj, [b for w in windows for b in w]


def rel_err(approx: np.ndarray, exact: np.ndarray, floor: float = 1e-3) -> float:
    """Largest absolute deviation relative to the largest exact magnitude (at least floor)."""
    exact = np.asarray(exact)
    scale = max(float(np.max(np.abs(exact))), floor)
    return float(np.max(np.abs(np.asarray(approx) - exact))) / scale


def away_from(t: np.ndarray, boundaries: list[float], margin: float) -> np.ndarray:
    """Mask of times farther than margin from every boundary (jerk steps there)."""
    t = np.asarray(t)
    return np.all(np.abs(t[:, None] - np.asarray(boundaries)[None, :]) > margin, axis=1)


@pytest.fixture(params=['ball_top', 'ball_bottom'])
def mech(request: pytest.FixtureRequest) -> Mechanism:
    return Mechanism.default(request.param)


@pytest.fixture
def helpers() -> types.SimpleNamespace:
    """The helper functions of this module (test modules cannot import conftest)."""
    return types.SimpleNamespace(random_trajectory=random_trajectory, rel_err=rel_err,
                                 away_from=away_from)
