"""Platform inverse dynamics on geometry built from random arrays and by hand.

Independent checks: the paper's 9x9 system (eqs 26-28, corrected) written from each layout's
free-body diagrams and solved with np.linalg.solve; Newton-Euler residuals recomputed with
np.cross and R I R^T from the returned forces and moments; np.linalg.cond for the condition
number; the static symmetric pose in closed form.
"""

from __future__ import annotations

import types

import numpy as np
import pytest

from agvpm_dynamics import DynamicsLimits, PlatformParams, platform_inverse_dynamics
from agvpm_dynamics.platform import characteristic_length, platform_wrench

LAYOUTS = ('ball_top', 'ball_bottom')


def _skew(v: np.ndarray) -> np.ndarray:
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def _required_wrench(params, R, omega, omega_dot, q_ddot):
    inertia_world = R @ params.inertia @ np.swapaxes(R, -1, -2)
    moment = (np.einsum('...ij,...j->...i', inertia_world, omega_dot)
              + np.cross(omega, np.einsum('...ij,...j->...i', inertia_world, omega)))
    return params.mass * (q_ddot - params.gravity), moment


def _reference_9x9(layout, geo, force, moment):
    """Solve eqs 26-28 for the nine components of the forces on the platform.

    ball_top: the legs load the platform with forces at p_abs only. ball_bottom: the revolute
    at the platform adds the moment n_i = -r_i x f_i (leg in equilibrium about its top).
    Eq 26 for both: the revolute carries no moment about its axis x_leg.
    """
    n = force.shape[0]
    A = np.zeros((n, 9, 9))
    rhs = np.concatenate([np.zeros((n, 3)), force, moment], axis=-1)
    for i in range(3):
        cols = slice(3 * i, 3 * i + 3)
        # x_leg . (r x f) = 0  <=>  (x_leg x r) . f = 0 ... written as row (x_leg^T [r]x).
        A[:, i, cols] = np.einsum('nj,njk->nk', geo.x_leg[:, i], _skew(geo.r[:, i]))
        A[:, 3:6, cols] = np.eye(3)
        lever = _skew(geo.p_abs[:, i])
        if layout == 'ball_bottom':
            lever = lever - _skew(geo.r[:, i])
        A[:, 6:9, cols] = lever
    return np.linalg.solve(A, rhs[..., None])[..., 0].reshape(n, 3, 3)


def _random_motion(rng, n, rotation_factory):
    return (rotation_factory(rng, n), rng.normal(size=(n, 3)), 5.0 * rng.normal(size=(n, 3)),
            3.0 * rng.normal(size=(n, 3)))


@pytest.mark.parametrize('layout', LAYOUTS)
def test_matches_9x9_solve(layout, geometry_factory, rotation_factory, mech_factory):
    rng = np.random.default_rng(11)
    n = 500
    geo = geometry_factory(rng, n)
    R, omega, omega_dot, q_ddot = _random_motion(rng, n, rotation_factory)
    params = PlatformParams()
    out = platform_inverse_dynamics(mech_factory(layout), params, geo, R, omega, omega_dot,
                                    q_ddot)
    force, moment = _required_wrench(params, R, omega, omega_dot, q_ddot)
    ref = _reference_9x9(layout, geo, force, moment)
    scale = np.max(np.abs(ref), axis=(-1, -2))
    err = np.max(np.abs(out.force_on_platform - ref), axis=(-1, -2))
    # Rounding grows with the conditioning of the random geometry.
    assert np.all(err <= 1e-12 * scale * out.condition), np.max(err / scale / out.condition)
    np.testing.assert_array_equal(out.force_on_agv, -out.force_on_platform)


@pytest.mark.parametrize('layout', LAYOUTS)
def test_newton_euler_residuals(layout, geometry_factory, rotation_factory, mech_factory):
    rng = np.random.default_rng(12)
    n = 400
    geo = geometry_factory(rng, n)
    R, omega, omega_dot, q_ddot = _random_motion(rng, n, rotation_factory)
    params = PlatformParams(mass=1.3, inertia=[[2e-3, 1e-4, -2e-4], [1e-4, 1.5e-3, 3e-4],
                                               [-2e-4, 3e-4, 2.5e-3]],
                            gravity=[0.3, -0.2, -9.7])
    mech = mech_factory(layout)
    out = platform_inverse_dynamics(mech, params, geo, R, omega, omega_dot, q_ddot)
    f = out.force_on_platform
    scale = 1.0 + np.max(np.linalg.norm(f, axis=-1), axis=-1)
    # Platform: sum of forces and of moments about the mass centre.
    force_res = f.sum(axis=-2) + params.mass * params.gravity - params.mass * q_ddot
    inertia_world = np.einsum('nij,jk,nlk->nil', R, params.inertia, R)
    euler = (np.einsum('nij,nj->ni', inertia_world, omega_dot)
             + np.cross(omega, np.einsum('nij,nj->ni', inertia_world, omega)))
    moment_res = (np.cross(geo.p_abs, f) + out.moment_on_platform).sum(axis=-2) - euler
    assert np.max(np.linalg.norm(force_res, axis=-1) / scale) < 1e-9
    assert np.max(np.linalg.norm(moment_res, axis=-1) / scale) < 1e-9
    # Each massless leg in equilibrium: forces at its two ends cancel; moments about b_i.
    leg_moment = (np.cross(geo.r, -f) - out.moment_on_platform - out.moment_on_agv)
    assert np.max(np.linalg.norm(leg_moment, axis=-1) / scale[:, None]) < 1e-9
    # Eq 26: no moment about the revolute axis; the ball end carries none at all.
    revolute = out.moment_on_agv if layout == 'ball_top' else out.moment_on_platform
    ball = out.moment_on_platform if layout == 'ball_top' else out.moment_on_agv
    assert np.max(np.abs(np.einsum('nij,nij->ni', revolute, geo.x_leg)) / scale[:, None]) < 1e-9
    assert np.all(ball == 0.0)
    # Decomposition along the leg and the joint axis.
    np.testing.assert_allclose(
        out.axial_force[..., None] * geo.z_leg + out.transverse_force[..., None] * geo.x_leg,
        f, atol=1e-9 * scale.max())


@pytest.mark.parametrize('layout', LAYOUTS)
def test_condition_is_frobenius_condition(layout, geometry_factory, mech_factory):
    rng = np.random.default_rng(13)
    n = 300
    geo = geometry_factory(rng, n)
    mech = mech_factory(layout)
    out = platform_inverse_dynamics(mech, PlatformParams(), geo, np.eye(3), np.zeros(3),
                                    np.zeros(3), np.zeros(3))
    lever = geo.p_abs if layout == 'ball_top' else geo.p_abs - geo.r
    length = characteristic_length(mech)
    J = np.zeros((n, 6, 6))
    for i in range(3):
        for k, axis in enumerate((geo.z_leg[:, i], geo.x_leg[:, i])):
            J[:, :3, 2 * i + k] = axis
            J[:, 3:, 2 * i + k] = np.cross(lever[:, i], axis) / length
    np.testing.assert_allclose(out.condition, np.linalg.cond(J, 'fro'), rtol=1e-9)
    assert np.all(out.condition >= 6.0)
    assert np.all(out.ill_conditioned == (out.condition > DynamicsLimits().max_condition))


def test_singular_geometry_is_flagged(mech_factory):
    # All three force planes coincide (same normal, levers in the plane): no leg can resist
    # a force along that normal.
    rng = np.random.default_rng(14)
    y = np.array([0.0, 1.0, 0.0])
    p_abs = np.array([[0.05, 0.0, 0.02], [-0.04, 0.0, 0.01], [0.0, 0.0, -0.03]])
    z = rng.normal(size=(3, 3))
    z -= np.outer(z @ y, y)
    z /= np.linalg.norm(z, axis=-1, keepdims=True)
    x = np.cross(y, z)
    geo = types.SimpleNamespace(p_abs=p_abs, r=0.2 * z, x_leg=x, y_leg=np.tile(y, (3, 1)),
                                z_leg=z)
    out = platform_inverse_dynamics(mech_factory('ball_top'), PlatformParams(), geo,
                                    np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3))
    assert out.condition == np.inf
    assert out.ill_conditioned
    assert not out.valid


@pytest.mark.parametrize('layout', LAYOUTS)
@pytest.mark.parametrize('beta_deg', [30.0, 48.6, 71.8, 89.0])
def test_static_symmetric_pose(layout, beta_deg, symmetric_factory):
    beta = np.deg2rad(beta_deg)
    mech, geo = symmetric_factory(beta, layout)
    params = PlatformParams()
    out = platform_inverse_dynamics(mech, params, geo, np.eye(3), np.zeros(3), np.zeros(3),
                                    np.zeros(3))
    weight = params.mass * 9.81
    np.testing.assert_allclose(out.normal_force, weight / 3.0, rtol=1e-12)
    np.testing.assert_allclose(out.force_on_agv[:, 2], -weight / 3.0, rtol=1e-12)
    np.testing.assert_allclose(out.mu, 1.0 / np.tan(beta), rtol=1e-10)
    # The legs carry pure compression along their axes: no transverse force, no moment.
    np.testing.assert_allclose(out.axial_force, weight / 3.0 / np.sin(beta), rtol=1e-12)
    np.testing.assert_allclose(out.transverse_force, 0.0, atol=1e-12)
    np.testing.assert_allclose(out.moment_on_agv, 0.0, atol=1e-12)
    np.testing.assert_allclose(out.moment_on_platform, 0.0, atol=1e-12)
    assert not out.lift_off.any()
    assert np.all(out.friction_exceeded == (1.0 / np.tan(beta) > 1.0))


def test_free_fall_lifts_off(symmetric_factory):
    mech, geo = symmetric_factory(np.deg2rad(60.0), 'ball_bottom')
    params = PlatformParams()
    out = platform_inverse_dynamics(mech, params, geo, np.eye(3), np.zeros(3), np.zeros(3),
                                    [0.0, 0.0, -12.0])
    assert out.lift_off.all()
    assert np.all(out.mu == np.inf)
    assert out.friction_exceeded.all()
    np.testing.assert_allclose(out.normal_force, params.mass * (-12.0 + 9.81) / 3.0)
    # Exact free fall: no load at all.
    out = platform_inverse_dynamics(mech, params, geo, np.eye(3), np.zeros(3), np.zeros(3),
                                    params.gravity)
    np.testing.assert_allclose(out.force_on_platform, 0.0, atol=1e-14)


@pytest.mark.parametrize('layout', LAYOUTS)
def test_batch_equals_single_and_broadcasts(layout, geometry_factory, rotation_factory,
                                            mech_factory):
    rng = np.random.default_rng(15)
    n = 4096 + 37  # more than one internal chunk
    geo = geometry_factory(rng, n)
    R, omega, omega_dot, q_ddot = _random_motion(rng, n, rotation_factory)
    mech = mech_factory(layout)
    params = PlatformParams()
    batch = platform_inverse_dynamics(mech, params, geo, R, omega, omega_dot, q_ddot)
    for k in (0, 4095, 4096, n - 1):
        one = types.SimpleNamespace(**{key: v[k] for key, v in vars(geo).items()})
        single = platform_inverse_dynamics(mech, params, one, R[k], omega[k], omega_dot[k],
                                           q_ddot[k])
        assert single.force_on_agv.shape == (3, 3)
        assert single.condition.shape == ()
        np.testing.assert_array_equal(single.force_on_agv, batch.force_on_agv[k])
        np.testing.assert_array_equal(single.condition, batch.condition[k])
    # Batch shape (2, 5) with a shared rotation and shared geometry.
    shaped = types.SimpleNamespace(**{key: v[:1] for key, v in vars(geo).items()})
    grid = rng.normal(size=(2, 5, 3))
    out = platform_inverse_dynamics(mech, params, shaped, R[0], omega[0], omega_dot[0], grid)
    assert out.force_on_platform.shape == (2, 5, 3, 3)
    assert out.mu.shape == (2, 5, 3)
    assert out.condition.shape == (2, 5)
    flat = platform_inverse_dynamics(
        mech, params, types.SimpleNamespace(**{key: v[0] for key, v in vars(geo).items()}),
        R[0], omega[0], omega_dot[0], grid.reshape(10, 3))
    np.testing.assert_allclose(out.force_on_platform.reshape(10, 3, 3),
                               flat.force_on_platform, rtol=0, atol=0)


def test_platform_wrench_matches_reference(rotation_factory):
    rng = np.random.default_rng(16)
    R, omega, omega_dot, q_ddot = _random_motion(rng, 50, rotation_factory)
    params = PlatformParams(inertia=[1e-3, 2e-3, 2.5e-3])
    force, moment = platform_wrench(params, R, omega, omega_dot, q_ddot)
    ref_force, ref_moment = _required_wrench(params, R, omega, omega_dot, q_ddot)
    np.testing.assert_allclose(force, ref_force, rtol=1e-14)
    np.testing.assert_allclose(moment, ref_moment, rtol=1e-12, atol=1e-15)


def test_unknown_layout_rejected(geometry_factory, mech_factory):
    geo = geometry_factory(np.random.default_rng(17), 1)
    mech = mech_factory('ball_middle')
    with pytest.raises(ValueError, match='layout'):
        platform_inverse_dynamics(mech, PlatformParams(), geo, np.eye(3), np.zeros(3),
                                  np.zeros(3), np.zeros(3))
