"""The full chain: trajectory == streaming stepper, configuration loading, flags, purity."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from agvpm_agv import AgvLimits, AgvParams, first_motion_heading
from agvpm_dynamics import DynamicsLimits, PlatformParams
from agvpm_dynamics.chain import ChainConfig, ChainFlags, ChainStepper, solve_trajectory
from agvpm_kinematics import Mechanism

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'chain.yaml'


def _fields(result):
    """Every array the chain returns, by name."""
    out = {'b': result.ik.b, 'b_dot': result.ik.b_dot, 'b_ddot': result.ik.b_ddot}
    for group in (result.forces, result.motion, result.torques, result.flags):
        for f in dataclasses.fields(group):
            out[f'{type(group).__name__}.{f.name}'] = np.asarray(getattr(group, f.name))
    return out


@pytest.mark.parametrize('with_jerk', [True, False])
@pytest.mark.parametrize('layout', ['ball_top', 'ball_bottom'])
def test_stepper_equals_trajectory(layout, with_jerk, trajectory_factory):
    rng = np.random.default_rng(21)
    traj = trajectory_factory(rng, n=600, rate_hz=200.0, with_jerk=with_jerk)
    config = ChainConfig(mechanism=Mechanism.default(layout))
    whole = solve_trajectory(config, traj)
    heading = first_motion_heading(config.agv, whole.ik.b_dot)
    stepper = ChainStepper(config, initial_heading=heading)
    expected = _fields(whole)
    for k in range(len(traj.t)):
        jerks = (traj.q_dddot[k], traj.omega_ddot[k]) if with_jerk else (None, None)
        one = stepper.step(traj.t[k], traj.q[k], traj.R[k], traj.q_dot[k], traj.omega[k],
                           traj.q_ddot[k], traj.omega_dot[k], *jerks)
        assert one.t.shape == ()
        for name, value in _fields(one).items():
            np.testing.assert_allclose(value, expected[name][k], rtol=1e-12, atol=1e-12,
                                       err_msg=f'{name} at sample {k}')
    # The AGVs really steer and drive in this trajectory (the comparison is not vacuous).
    assert np.ptp(whole.motion.steer_angle, axis=0).min() > 0.1
    assert np.abs(whole.torques.drive_torque).max() > 1e-3


@pytest.mark.parametrize('with_jerk', [True, False])
def test_stepper_state_and_restore(with_jerk, trajectory_factory):
    """A restored snapshot continues exactly as if the steps after it had not been made."""
    rng = np.random.default_rng(25)
    traj = trajectory_factory(rng, n=120, rate_hz=200.0, with_jerk=with_jerk)
    config = ChainConfig()

    def sample(k, t_shift=0.0):
        jerks = (traj.q_dddot[k], traj.omega_ddot[k]) if with_jerk else (None, None)
        return (traj.t[k] + t_shift, traj.q[k], traj.R[k], traj.q_dot[k], traj.omega[k],
                traj.q_ddot[k], traj.omega_dot[k], *jerks)

    reference = ChainStepper(config, initial_heading=0.2)
    expected = [_fields(reference.step(*sample(k))) for k in range(len(traj.t))]
    stepper = ChainStepper(config, initial_heading=0.2)
    for k in range(60):
        stepper.step(*sample(k))
    saved = stepper.state()
    heading = stepper.heading
    assert saved.t_prev == traj.t[59]
    # trial steps that are taken back: other samples at later times
    for k in range(100, 110):
        stepper.step(*sample(k, t_shift=1.0))
    assert not np.allclose(stepper.heading, heading)
    stepper.restore(saved)
    np.testing.assert_array_equal(stepper.heading, heading)
    stepper.restore(saved)  # idempotent
    for k in range(60, 90):
        got = _fields(stepper.step(*sample(k)))
        for name, value in got.items():
            np.testing.assert_array_equal(value, expected[k][name], err_msg=f'{name} at {k}')
    # The snapshot was not changed by the steps after it: restore it into a new stepper.
    other = ChainStepper(config)
    other.restore(saved)
    got = _fields(other.step(*sample(60)))
    for name, value in got.items():
        np.testing.assert_array_equal(value, expected[60][name], err_msg=name)
    # A snapshot before the first step forgets the time order; one after refuses going back.
    fresh = ChainStepper(config, initial_heading=0.2)
    empty = fresh.state()
    assert empty.t_prev is None
    fresh.step(*sample(5))
    fresh.restore(empty)
    fresh.step(*sample(0))
    with pytest.raises(ValueError, match='increase'):
        other.step(*sample(10))
    with pytest.raises(TypeError):
        other.restore(stepper)


def test_stepper_reset_and_time_order(trajectory_factory):
    traj = trajectory_factory(np.random.default_rng(22), n=5)
    stepper = ChainStepper(ChainConfig(), initial_heading=0.3)
    args = (traj.q[0], traj.R[0], traj.q_dot[0], traj.omega[0], traj.q_ddot[0],
            traj.omega_dot[0])
    stepper.step(0.0, *args)
    with pytest.raises(ValueError, match='increase'):
        stepper.step(0.0, *args)
    stepper.reset(0.3)
    np.testing.assert_allclose(stepper.heading, 0.3)
    stepper.step(0.0, *args)


def test_config_from_one_ros_file(tmp_path):
    default = ChainConfig.from_yaml(CONFIG, strict=True)
    reference = ChainConfig()
    assert default.mechanism == reference.mechanism
    assert default.agv == reference.agv
    assert default.agv_limits == reference.agv_limits
    assert default.limits == reference.limits
    np.testing.assert_allclose(default.platform.inertia, reference.platform.inertia,
                               rtol=1e-15)
    path = tmp_path / 'params.yaml'
    path.write_text("""/**:
  ros__parameters:
    controller_rate_hz: 100.0
    mechanism:
      layout: ball_top
      leg_length: [0.2, 0.21, 0.22]
    platform:
      mass: 1.1
    agv.wheel_radius: 0.025
    agv_limits:
      max_speed: 2.0
    limits:
      max_mu: 0.8
""")
    config = ChainConfig.from_yaml(path)
    assert config.mechanism.layout == 'ball_top'
    np.testing.assert_array_equal(config.mechanism.leg_length, [0.2, 0.21, 0.22])
    assert config.platform.mass == 1.1
    assert config.agv.wheel_radius == 0.025
    assert config.agv_limits.max_speed == 2.0
    assert config.limits.max_mu == 0.8
    again = ChainConfig.from_dict(config.to_dict(), strict=True)
    assert again.mechanism == config.mechanism
    assert again.agv == config.agv
    assert again.agv_limits == config.agv_limits
    with pytest.raises(ValueError, match='platfrom'):
        ChainConfig.from_dict({'platfrom': {'mass': 1.0}}, strict=True)
    with pytest.raises(ValueError, match='masss'):
        ChainConfig.from_dict({'platform': {'masss': 1.0}})


def _hold(config, q, q_ddot=(0.0, 0.0, 0.0), q_dot=(0.0, 0.0, 0.0)):
    stepper = ChainStepper(config, initial_heading=0.0)
    zero = np.zeros(3)
    return stepper.step(0.0, q, np.eye(3), q_dot, zero, q_ddot, zero)


def test_flags():
    config = ChainConfig()
    ok = _hold(config, (0.0, 0.0, 0.15))
    assert ok.ok and ok.flags.violated() == []
    # Too high: the legs cannot reach the floor.
    assert _hold(config, (0.0, 0.0, 0.25)).flags.unreachable.all()
    # Low: beta below 45 deg needs mu > 1 (paper 4.1).
    low = _hold(config, (0.0, 0.0, 0.13))
    assert low.flags.friction_exceeded.all() and not low.ok
    # Falling faster than gravity: the legs would have to pull.
    fall = _hold(config, (0.0, 0.0, 0.15), q_ddot=(0.0, 0.0, -11.0))
    assert fall.flags.lift_off.all()
    fast = _hold(config, (0.0, 0.0, 0.15), q_dot=(2.0, 0.0, 0.0))
    assert fast.flags.speed_exceeded.all()
    strict = dataclasses.replace(config, agv_limits=AgvLimits(max_drive_torque=1e-3),
                                 limits=DynamicsLimits(max_condition=6.0))
    held = _hold(strict, (0.0, 0.0, 0.15))
    # Holding torque against the legs (leg 1 pushes across the wheels at heading 0).
    assert held.flags.drive_torque_exceeded.tolist() == [False, True, True]
    assert held.flags.ill_conditioned
    counts = ChainFlags.counts(held.flags)
    assert counts['drive_torque_exceeded'] == 1 and counts['lift_off'] == 0


def test_trajectory_without_jerk_needs_uniform_time(trajectory_factory):
    traj = trajectory_factory(np.random.default_rng(23), n=50, with_jerk=False)
    bent = types.SimpleNamespace(**{**vars(traj), 't': traj.t ** 1.01})
    with pytest.raises(ValueError, match='uniform'):
        solve_trajectory(ChainConfig(), bent)


def test_library_imports_without_ros():
    code = ('import sys\n'
            'import agvpm_dynamics, agvpm_dynamics.chain, agvpm_dynamics.paper\n'
            'bad = [m for m in sys.modules if m.split(".")[0] == "rclpy" or '
            'm.split(".")[0].endswith("_msgs") or m.startswith("matplotlib")]\n'
            'assert not bad, bad\n')
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    done = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr


def test_defaults_are_the_contract():
    assert isinstance(ChainConfig().platform, PlatformParams)
    assert isinstance(ChainConfig().agv, AgvParams)
    assert ChainConfig().mechanism.layout == 'ball_bottom'


def test_stepper_copy_is_independent(trajectory_factory):
    traj = trajectory_factory(np.random.default_rng(26), n=40, rate_hz=200.0, with_jerk=False)
    stepper = ChainStepper(ChainConfig(), initial_heading=0.2)

    def step(s, k):
        return _fields(s.step(traj.t[k], traj.q[k], traj.R[k], traj.q_dot[k], traj.omega[k],
                              traj.q_ddot[k], traj.omega_dot[k]))

    for k in range(20):
        step(stepper, k)
    twin = stepper.copy()
    assert twin.config is stepper.config and twin.compiled == stepper.compiled
    ahead = [step(twin, k) for k in range(20, 30)]      # the copy goes on ...
    assert stepper.state().t_prev == traj.t[19]          # ... the original does not move
    for k in range(20, 30):
        for name, value in step(stepper, k).items():
            np.testing.assert_array_equal(value, ahead[k - 20][name], err_msg=name)
