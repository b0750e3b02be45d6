"""The paper's maneuvers through the real IK: Newton-Euler residuals, the quoted figures.

The values the paper quotes (section 4) are regression values here, with the tolerance their
printed precision allows: 48.6 and 71.8 deg to +-0.05 deg, "about 0.9" and "about 0.3" to
+-0.05, "constant" to rounding.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from agvpm_dynamics import PlatformParams, platform_inverse_dynamics
from agvpm_dynamics.paper import main, quoted_figures, reproduce
from agvpm_kinematics import Mechanism, paper_maneuver_1, paper_maneuver_2, platform_ik

LAYOUTS = ('ball_top', 'ball_bottom')


def _residuals(mech, params, traj):
    ik = platform_ik(mech, traj.q, traj.R, traj.q_dot, traj.omega, traj.q_ddot,
                     traj.omega_dot)
    out = platform_inverse_dynamics(mech, params, ik, traj.R, traj.omega, traj.omega_dot,
                                    traj.q_ddot)
    f = out.force_on_platform
    force_res = f.sum(axis=-2) + params.mass * (params.gravity - traj.q_ddot)
    inertia_world = np.einsum('nij,jk,nlk->nil', traj.R, params.inertia, traj.R)
    euler = (np.einsum('nij,nj->ni', inertia_world, traj.omega_dot)
             + np.cross(traj.omega, np.einsum('nij,nj->ni', inertia_world, traj.omega)))
    moment_res = (np.cross(ik.p_abs, f) + out.moment_on_platform).sum(axis=-2) - euler
    revolute = out.moment_on_agv if mech.layout == 'ball_top' else out.moment_on_platform
    axial = np.einsum('nij,nij->ni', revolute, ik.x_leg)
    return ik, out, force_res, moment_res, axial


@pytest.mark.parametrize('layout', LAYOUTS)
@pytest.mark.parametrize('source', ['maneuver1', 'maneuver2', 'random0', 'random1'])
def test_newton_euler_along_trajectories(layout, source, trajectory_factory):
    mech = Mechanism.default(layout)
    params = PlatformParams()
    if source == 'maneuver1':
        traj = paper_maneuver_1(mech)
    elif source == 'maneuver2':
        traj = paper_maneuver_2(mech)
    else:
        traj = trajectory_factory(np.random.default_rng(31 + int(source[-1])), n=3000)
    ik, out, force_res, moment_res, axial = _residuals(mech, params, traj)
    assert ik.reachable.all() and out.valid.all()
    assert np.max(np.abs(force_res)) < 1e-9
    assert np.max(np.abs(moment_res)) < 1e-9
    assert np.max(np.abs(axial)) < 1e-9
    # Not vacuous: the platform accelerates and the legs bend.
    assert np.max(np.abs(out.transverse_force)) > 1e-3


def test_pure_translation_same_kinematics_different_forces():
    """Paper 4.1: "the two joint configurations have the same behavior for pure translation".

    True of the kinematics (same AGV paths, legs and joint axes), false of the forces: under
    the accelerations of maneuver 1 the legs carry transverse forces c_i along the joint
    axes, and the two layouts balance the platform's moments with different levers (p_abs
    vs b - q), so their leg forces differ by more than 1 N. At rest the legs carry pure
    compression (c = 0) and both agree.
    """
    params = PlatformParams()
    result = {}
    for layout in LAYOUTS:
        mech = Mechanism.default(layout)
        traj = paper_maneuver_1(mech)
        ik = platform_ik(mech, traj.q, traj.R, traj.q_dot, traj.omega, traj.q_ddot,
                         traj.omega_dot)
        result[layout] = (traj, ik, platform_inverse_dynamics(
            mech, params, ik, traj.R, traj.omega, traj.omega_dot, traj.q_ddot))
    (t, ik_top, top), (_, ik_bottom, bottom) = result['ball_top'], result['ball_bottom']
    for name in ('b', 'r', 'x_leg', 'y_leg', 'b_dot', 'b_ddot'):
        np.testing.assert_allclose(getattr(ik_top, name), getattr(ik_bottom, name),
                                   rtol=0, atol=1e-12, err_msg=name)
    diff = np.max(np.abs(top.force_on_agv - bottom.force_on_agv), axis=(-1, -2))
    assert diff.max() > 1.0
    at_rest = (t.t < 1.0) | (t.t > 3.0)
    assert diff[at_rest].max() < 1e-12
    np.testing.assert_allclose(top.transverse_force[at_rest], 0.0, atol=1e-12)


@pytest.fixture(scope='module')
def quoted():
    rows = quoted_figures(reproduce(rate_hz=1000.0))
    return {row['quantity']: row['values'] for row in rows}


def test_paper_quoted_figures(quoted):
    for layout in LAYOUTS:
        assert quoted['leg angle beta, start of maneuver 1 [deg]'][layout] == pytest.approx(
            48.6, abs=0.05)
        assert quoted['leg angle beta, end of maneuver 1 [deg]'][layout] == pytest.approx(
            71.8, abs=0.05)
        assert quoted['required friction mu, start of maneuver 1'][layout] == pytest.approx(
            0.9, abs=0.05)
        assert quoted['required friction mu, end of maneuver 1'][layout] == pytest.approx(
            0.3, abs=0.05)
        low, high = quoted['leg angle, maneuver 2 [deg]'][layout]
        assert low == pytest.approx(48.6, abs=0.05) and high == pytest.approx(48.6, abs=0.05)
        assert quoted['vertical leg force, maneuver 2 [N]'][layout] < 1e-9
        assert quoted['steering torque [N m]'][layout] < 1e-3
        assert quoted['drive torque with the AGVs at rest [N m]'][layout] > 0.01
    # The friction is constant in maneuver 2 for ball_bottom only.
    mu = quoted['required friction mu, maneuver 2']
    # (Constant to second order: the small transverse forces that turn the platform add
    # (c / |f_xy|)^2 / 2 ~ 2e-7 to mu.)
    assert mu['ball_bottom'] < 1e-6
    assert mu['ball_top'] > 0.01
    # Maneuver 1 paths are the same for both layouts; maneuver 2 needs far smaller AGV
    # motions with revolutes at the AGVs (ball_top).
    m1 = quoted['AGV path length, maneuver 1 [m]']
    assert m1['ball_top'] == pytest.approx(m1['ball_bottom'], rel=1e-12)
    assert quoted['AGV path length, maneuver 2 [m]']['ratio'] > 2.0
    # At rest the friction is cot(beta), the value behind "about 0.9" and "about 0.3".
    assert quoted['required friction mu, start of maneuver 1']['ball_top'] == pytest.approx(
        1.0 / math.tan(math.radians(48.6)), rel=1e-3)


def test_console_script_writes_table(tmp_path, capsys):
    assert main(['--output-dir', str(tmp_path), '--rate-hz', '200', '--no-plots']) == 0
    table = (tmp_path / 'paper_table.md').read_text()
    assert '| leg angle beta, start of maneuver 1 [deg] | 48.6 |' in table
    assert 'kinematics yes, forces no' in capsys.readouterr().out
