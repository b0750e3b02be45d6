"""Shared test trajectories for agvpm_agv: analytic planar motions of three AGVs."""

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pytest


class Planar(NamedTuple):
    """b and its first three derivatives, shape (N, 3, 3): samples, AGVs, xyz (z = 0)."""

    b: np.ndarray
    b_dot: np.ndarray
    b_ddot: np.ndarray
    b_dddot: np.ndarray


def smooth_planar(
    rng: np.random.Generator, t: np.ndarray, n_agv: int = 3, turns: float = 0.0
) -> Planar:
    """Seeded sum-of-sinusoids motion that never stops (speed >= 0.15 m/s).

    b(t) = v0 t + rho (cos W t, sin W t) + sum_k A_k sin(w_k t + phi_k), with
    |v0| = 0.5 m/s when ``turns`` is 0, or a circle of speed rho W = 0.5 m/s doing ``turns``
    revolutions over t; the sinusoids add at most 0.35 m/s.
    """
    t = np.asarray(t, dtype=float)[:, None, None]
    span = float(t.max() - t.min()) or 1.0
    out = [np.zeros(t.shape[:1] + (n_agv, 2)) for _ in range(4)]
    if turns:
        omega_c = 2.0 * np.pi * turns / span
        rho = 0.5 / omega_c
        phase = omega_c * t[..., 0] + rng.uniform(0, 2 * np.pi, n_agv)
        c, s = np.cos(phase), np.sin(phase)
        circle = [np.stack(v, -1) for v in (
            (c, s), (-s, c), (-c, -s), (s, -c))]
        for d in range(4):
            out[d] += rho * omega_c**d * circle[d]
    else:
        heading = rng.uniform(-np.pi, np.pi, n_agv)
        v0 = 0.5 * np.stack([np.cos(heading), np.sin(heading)], -1)
        out[0] += v0 * t
        out[1] += v0
    n_terms = 3
    w = rng.uniform(1.0, 6.0, (n_terms, n_agv, 1))
    direction = rng.uniform(0, 2 * np.pi, (n_terms, n_agv))
    amp_dir = np.stack([np.cos(direction), np.sin(direction)], -1)
    amp = amp_dir * (0.35 / n_terms) / w  # |A_k| w_k = 0.35 / 3
    phi = rng.uniform(0, 2 * np.pi, (n_terms, n_agv, 1))
    for k in range(n_terms):
        arg = w[k] * t + phi[k]
        terms = (np.sin(arg), w[k] * np.cos(arg), -w[k] ** 2 * np.sin(arg),
                 -w[k] ** 3 * np.cos(arg))
        for d in range(4):
            out[d] += amp[k] * terms[d]
    pad = [np.concatenate([o, np.zeros(o.shape[:-1] + (1,))], -1) for o in out]
    return Planar(*pad)


def stop_and_reverse(t: np.ndarray, angle: float, t0: float = 0.5, period: float = 1.0,
                     speed: float = 0.5) -> Planar:
    """One AGV at rest until t0, then v = speed sin(2 pi (t - t0)/period) along ``angle``
    for one period (forward, stop, backward), then at rest. Shape (N, 1, 3)."""
    t = np.asarray(t, dtype=float)
    tau = t - t0
    on = (tau > 0) & (tau < period)
    w = 2 * np.pi / period
    s = np.where(on, speed / w * (1 - np.cos(w * tau)), 0.0)
    v = np.where(on, speed * np.sin(w * tau), 0.0)
    a = np.where(on, speed * w * np.cos(w * tau), 0.0)
    j = np.where(on, -speed * w * w * np.sin(w * tau), 0.0)
    u = np.array([np.cos(angle), np.sin(angle), 0.0])
    return Planar(*(x[:, None, None] * u for x in (s, v, a, j)))


@pytest.fixture
def planar() -> Callable[..., Planar]:
    return smooth_planar


@pytest.fixture
def reversing() -> Callable[..., Planar]:
    return stop_and_reverse
