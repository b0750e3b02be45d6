"""Unit tests of the maneuver publisher's pure parts: ``trajectory_to_commands`` (field copies
and quaternions against an independent closed form) and ``back_and_forth`` (against finite
differences of the repeated trajectory), on a synthetic rest-to-rest trajectory."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numpy.typing import NDArray

from agvpm_bringup.nodes.maneuver import (back_and_forth, params_file_from_args,
                                          trajectory_to_commands)

F = NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class Traj:
    """Same fields as agvpm_kinematics.Trajectory."""

    t: F
    q: F
    q_dot: F
    q_ddot: F
    q_dddot: F
    R: F
    omega: F
    omega_dot: F
    omega_ddot: F


def _smoothstep(u: F) -> tuple[F, F, F, F]:
    """s(u) = 35u^4 - 84u^5 + 70u^6 - 20u^7 and its first three derivatives (rest to rest,
    zero velocity, acceleration and jerk at both ends)."""
    s = 35 * u**4 - 84 * u**5 + 70 * u**6 - 20 * u**7
    s1 = 140 * u**3 - 420 * u**4 + 420 * u**5 - 140 * u**6
    s2 = 420 * u**2 - 1680 * u**3 + 2100 * u**4 - 840 * u**5
    s3 = 840 * u - 5040 * u**2 + 8400 * u**3 - 4200 * u**4
    return s, s1, s2, s3


def synthetic(rng: np.random.Generator, n: int = 401, span: float = 2.0) -> tuple[Traj, F]:
    """A translation by a random d and a rotation about n3 by a random angle, both along
    the smoothstep; returns the trajectory and the yaw angle (N,) [rad]."""
    t = np.linspace(0.0, span, n)
    s, s1, s2, s3 = _smoothstep(t / span)
    d = rng.uniform(-0.5, 0.5, 3)
    q0 = np.array([0.0, 0.0, 0.15]) + rng.uniform(-0.1, 0.1, 3)
    yaw_total = rng.uniform(-1.0, 1.0)
    yaw = yaw_total * s
    c, si = np.cos(yaw), np.sin(yaw)
    R = np.zeros((n, 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -si, si, c, 1.0
    z = np.zeros(n)

    def about_z(a: F) -> F:
        return np.stack([z, z, a], axis=-1)

    traj = Traj(t=t, q=q0 + np.outer(s, d), q_dot=np.outer(s1 / span, d),
                q_ddot=np.outer(s2 / span**2, d), q_dddot=np.outer(s3 / span**3, d), R=R,
                omega=about_z(yaw_total * s1 / span), omega_dot=about_z(yaw_total * s2 / span**2),
                omega_ddot=about_z(yaw_total * s3 / span**3))
    return traj, yaw


def test_trajectory_to_commands_copies_every_field() -> None:
    rng = np.random.default_rng(11)
    traj, yaw = synthetic(rng, n=201)
    start_ns = 1_700_000_000_123_456_789
    msgs = trajectory_to_commands(traj, start_ns, frame_id='world')
    assert len(msgs) == 201
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs])
    np.testing.assert_array_equal(stamps, start_ns + np.round(traj.t * 1e9).astype(np.int64))
    assert {m.header.frame_id for m in msgs} == {'world'} and all(m.has_jerk for m in msgs)

    def arr(get: object) -> F:
        return np.array([[getattr(v, c) for c in 'xyz'] for v in map(get, msgs)])  # type: ignore

    np.testing.assert_array_equal(arr(lambda m: m.pose.position), traj.q)
    np.testing.assert_array_equal(arr(lambda m: m.twist.linear), traj.q_dot)
    np.testing.assert_array_equal(arr(lambda m: m.twist.angular), traj.omega)
    np.testing.assert_array_equal(arr(lambda m: m.accel.linear), traj.q_ddot)
    np.testing.assert_array_equal(arr(lambda m: m.accel.angular), traj.omega_dot)
    np.testing.assert_array_equal(arr(lambda m: m.jerk), traj.q_dddot)
    np.testing.assert_array_equal(arr(lambda m: m.angular_jerk), traj.omega_ddot)
    # orientation: the closed form of a rotation about n3, up to the quaternion's sign
    quat = np.array([[m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
                      m.pose.orientation.w] for m in msgs])
    want = np.stack([0 * yaw, 0 * yaw, np.sin(yaw / 2), np.cos(yaw / 2)], axis=-1)
    np.testing.assert_allclose(quat * np.sign(quat[:, 3:]), want, atol=1e-12)


@pytest.mark.parametrize('repeat', [1, 2, 3])
def test_back_and_forth_is_continuous_and_consistent(repeat: int) -> None:
    rng = np.random.default_rng(100 + repeat)
    traj, _ = synthetic(rng, n=2001)
    rep = back_and_forth(traj, repeat)
    n = len(traj.t)
    assert len(rep.t) == repeat * (n - 1) + 1
    dt = traj.t[1] - traj.t[0]
    np.testing.assert_allclose(np.diff(rep.t), dt, rtol=1e-9)
    # forward, back, forward...: the ends of the plays are the start and end poses
    for k in range(repeat + 1):
        end = traj.q[-1] if k % 2 else traj.q[0]
        np.testing.assert_allclose(rep.q[k * (n - 1)], end, atol=1e-15)
    # every derivative is the finite difference of the one below, across the junctions
    tol = 5e-4
    for lower, upper in [('q', 'q_dot'), ('q_dot', 'q_ddot'), ('q_ddot', 'q_dddot'),
                         ('omega', 'omega_dot'), ('omega_dot', 'omega_ddot')]:
        fd = np.gradient(getattr(rep, lower), rep.t, axis=0, edge_order=2)
        scale = np.abs(getattr(rep, upper)).max()
        assert np.abs(fd - getattr(rep, upper)).max() < tol * scale, (lower, upper)
    # omega is the finite difference of the orientation: R_dot R^T = [omega]x
    Rd = np.gradient(rep.R, rep.t, axis=0, edge_order=2)
    W = np.einsum('nij,nkj->nik', Rd, rep.R)
    np.testing.assert_allclose(W[:, 1, 0], rep.omega[:, 2], atol=tol * np.abs(rep.omega).max())


def test_back_and_forth_rejects_zero() -> None:
    traj, _ = synthetic(np.random.default_rng(5), n=11)
    with pytest.raises(ValueError, match='repeat'):
        back_and_forth(traj, 0)


def test_params_file_from_args() -> None:
    assert params_file_from_args(['x', '--ros-args', '--params-file', 'a.yaml', '-p',
                                  'b:=1', '--params-file', 'c.yaml']) == 'c.yaml'
    assert params_file_from_args(['x', '--params-file', 'a.yaml']) is None
    assert params_file_from_args(['x', '--ros-args', '-p', 'a:=1', '--', '--params-file',
                                  'z']) is None
