"""Fixtures shared by the agvpm_dynamics unit tests: leg geometry built from random arrays."""

from __future__ import annotations

import types
from collections.abc import Callable

import numpy as np
import pytest


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_geometry(rng: np.random.Generator, n: int, leg_length: float = 0.2):
    """Leg geometry of n samples drawn at random (not from any IK).

    Returns a namespace with p_abs, r, x_leg, y_leg, z_leg (n, 3, 3), world [m] / unit, where
    x_leg is perpendicular to z_leg and y_leg = z_leg x x_leg, as the contract fixes; the
    three attachment points lie near a 0.06 m circle and the legs point roughly upward.
    """
    phi = np.deg2rad([90.0, 210.0, 330.0]) + rng.normal(scale=0.2, size=(n, 3))
    radius = 0.06 * (1.0 + 0.2 * rng.normal(size=(n, 3)))
    p_abs = np.stack([radius * np.cos(phi), radius * np.sin(phi),
                      0.01 * rng.normal(size=(n, 3))], axis=-1)
    z = _unit(rng.normal(size=(n, 3, 3)) + [0.0, 0.0, 1.2])
    x = _unit(np.cross(z, rng.normal(size=(n, 3, 3))))
    y = np.cross(z, x)
    return types.SimpleNamespace(p_abs=p_abs, r=leg_length * z, x_leg=x, y_leg=y, z_leg=z)


def random_rotation(rng: np.random.Generator, n: int) -> np.ndarray:
    """n rotation matrices from random quaternions, shape (n, 3, 3)."""
    q = _unit(rng.normal(size=(n, 4)))
    x, y, z, w = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], axis=-2)


def symmetric_pose(beta: float, layout: str, radius: float = 0.06, leg_length: float = 0.2):
    """Level platform at rest over radial legs, all at elevation ``beta`` [rad].

    Built by hand from the contract's leg-plane formulas (not from an IK), for one sample.
    Returns (mech, geometry) namespaces.
    """
    phi = np.deg2rad([90.0, 210.0, 330.0])
    alpha = np.arctan2(-np.cos(phi), -np.sin(phi))
    d = np.stack([np.sin(alpha), np.cos(alpha), np.zeros(3)], axis=-1)
    x = np.stack([np.cos(alpha), -np.sin(alpha), np.zeros(3)], axis=-1)
    u = np.array([0.0, 0.0, 1.0])
    r = leg_length * (np.cos(beta) * d + np.sin(beta) * u)
    z = r / leg_length
    p_abs = radius * np.stack([np.cos(phi), np.sin(phi), np.zeros(3)], axis=-1)
    geometry = types.SimpleNamespace(p_abs=p_abs, r=r, x_leg=x, y_leg=np.cross(z, x), z_leg=z)
    mech = types.SimpleNamespace(layout=layout, attach_platform=p_abs,
                                 leg_length=np.full(3, leg_length))
    return mech, geometry


def mech_stub(layout: str, radius: float = 0.06):
    """Mechanism stand-in carrying what the dynamics reads (layout, attach_platform)."""
    phi = np.deg2rad([90.0, 210.0, 330.0])
    attach = radius * np.stack([np.cos(phi), np.sin(phi), np.zeros(3)], axis=-1)
    return types.SimpleNamespace(layout=layout, attach_platform=attach,
                                 leg_length=np.full(3, 0.2))


@pytest.fixture
def geometry_factory() -> Callable[..., types.SimpleNamespace]:
    return random_geometry


@pytest.fixture
def rotation_factory() -> Callable[..., np.ndarray]:
    return random_rotation


@pytest.fixture
def symmetric_factory() -> Callable[..., tuple[types.SimpleNamespace, types.SimpleNamespace]]:
    return symmetric_pose


@pytest.fixture
def mech_factory() -> Callable[..., types.SimpleNamespace]:
    return mech_stub


def random_trajectory(rng: np.random.Generator, n: int = 2000, rate_hz: float = 500.0,
                      with_jerk: bool = True):
    """Smooth trajectory from seeded random sinusoids, with analytic rates (not a maneuver).

    Position: q0 + sum_k A_k sin(w_k t + p_k) about a level start pose 0.15 m up; orientation:
    R = exp(theta(t) [a]x) about a fixed random axis a, so omega = theta' a (world) and its
    derivatives are theta'' a and theta''' a.
    """
    t = np.arange(n) / rate_hz
    w = rng.uniform(0.5, 3.0, size=(4, 1, 1))
    amp = rng.normal(scale=0.01, size=(4, 1, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(4, 1, 3))
    arg = w * t[None, :, None] + phase
    q = np.array([0.0, 0.0, 0.15]) + np.sum(amp * np.sin(arg), axis=0)
    q_dot = np.sum(amp * w * np.cos(arg), axis=0)
    q_ddot = np.sum(-amp * w**2 * np.sin(arg), axis=0)
    q_dddot = np.sum(-amp * w**3 * np.cos(arg), axis=0)
    axis = _unit(rng.normal(size=3) + [0.0, 0.0, 1.5])
    v = rng.uniform(0.5, 3.0, size=(3, 1))
    b = rng.normal(scale=0.05, size=(3, 1))
    psi = rng.uniform(0, 2 * np.pi, size=(3, 1))
    ang = v * t + psi
    theta = np.sum(b * np.sin(ang), axis=0)
    derivs = [np.sum(b * v**k * np.sin(ang + k * np.pi / 2), axis=0) for k in (1, 2, 3)]
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = (np.eye(3) + np.sin(theta)[:, None, None] * K
         + (1 - np.cos(theta))[:, None, None] * (K @ K))
    omega, omega_dot, omega_ddot = (d[:, None] * axis for d in derivs)
    return types.SimpleNamespace(
        t=t, q=q, q_dot=q_dot, q_ddot=q_ddot, q_dddot=q_dddot if with_jerk else None, R=R,
        omega=omega, omega_dot=omega_dot, omega_ddot=omega_ddot if with_jerk else None)


@pytest.fixture
def trajectory_factory() -> Callable[..., types.SimpleNamespace]:
    return random_trajectory
