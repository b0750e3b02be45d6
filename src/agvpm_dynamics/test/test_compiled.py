"""The compiled batch path of platform_inverse_dynamics (numba) against the numpy path, bit
for bit, and the whole chain on it."""

import numpy as np
import pytest

from agvpm_dynamics import platform_inverse_dynamics
from agvpm_dynamics.chain import ChainConfig, solve_trajectory
from agvpm_dynamics.params import PlatformParams
from agvpm_kinematics import Mechanism, compiled, paper_maneuver_1

pytest.importorskip('numba')

FIELDS = ['force_on_agv', 'moment_on_agv', 'force_on_platform', 'moment_on_platform',
          'axial_force', 'transverse_force', 'normal_force', 'mu', 'condition',
          'ill_conditioned', 'lift_off', 'friction_exceeded', 'valid']


def both(monkeypatch, fn):
    """fn() on the compiled path and on the numpy path."""
    monkeypatch.setattr(compiled, 'MIN_BATCH', 2)
    monkeypatch.delenv('AGVPM_JIT', raising=False)
    fast = fn()
    monkeypatch.setenv('AGVPM_JIT', '0')
    return fast, fn()


@pytest.mark.parametrize('layout', ['ball_top', 'ball_bottom'])
def test_compiled_leg_forces_equal_numpy_bit_for_bit(monkeypatch, geometry_factory,
                                                     rotation_factory, layout):
    rng = np.random.default_rng(5)
    n = 3001
    geo = geometry_factory(rng, n)
    R = rotation_factory(rng, n)
    omega, omega_dot, q_ddot = rng.normal(scale=[2.0, 20.0, 5.0], size=(n, 3, 3)).T \
        .transpose(0, 2, 1)
    geo.y_leg[:3] = geo.y_leg[3]                 # degenerate: parallel force planes
    omega[3:6] = np.nan                          # garbage in
    R[6:8] = np.inf
    mech = Mechanism.default(layout)
    params = PlatformParams()
    fast, ref = both(monkeypatch, lambda: platform_inverse_dynamics(
        mech, params, geo, R, omega, omega_dot, q_ddot))
    assert ref.ill_conditioned.any() and ref.valid.any() and not ref.valid.all()
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(fast, name), getattr(ref, name), err_msg=name)


@pytest.mark.parametrize('layout', ['ball_top', 'ball_bottom'])
def test_chain_on_the_compiled_path_equals_numpy(monkeypatch, layout):
    config = ChainConfig(mechanism=Mechanism.default(layout))
    traj = paper_maneuver_1(config.mechanism, rate_hz=1000.0)
    fast, ref = both(monkeypatch, lambda: solve_trajectory(config, traj))
    for part in ('ik', 'forces', 'motion', 'torques', 'flags'):
        a, b = getattr(fast, part), getattr(ref, part)
        for name, value in vars(b).items():
            if isinstance(value, np.ndarray):
                np.testing.assert_array_equal(getattr(a, name), value, err_msg=f'{part}.{name}')
