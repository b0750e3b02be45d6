"""The compiled batch path of platform_inverse_dynamics (numba) against the numpy path, bit
for bit, and the whole chain on it; the compiled one-sample chain (ChainStepper(compiled=True))
against the float one, bit for bit."""

import dataclasses

import numpy as np
import pytest

from agvpm_agv import AgvLimits, AgvParams
from agvpm_dynamics import DynamicsLimits, platform_inverse_dynamics
from agvpm_dynamics.chain import ChainConfig, ChainStepper, solve_trajectory
from agvpm_dynamics.params import PlatformParams
from agvpm_kinematics import Mechanism, compiled, paper_maneuver_1

compiled.use_cache_dir()   # before numba is imported (see compiled.cache_dir)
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


# --------------------------------------------------------------------------- one sample

def _all_fields(result) -> dict[str, object]:
    """Every field of a chain result (None kept), by name."""
    out: dict[str, object] = {'t': result.t}
    for part in ('ik', 'forces', 'motion', 'torques', 'flags'):
        group = getattr(result, part)
        for f in dataclasses.fields(group):
            out[f'{part}.{f.name}'] = getattr(group, f.name)
    return out


def _assert_identical(got, want, where: str) -> None:
    a, b = _all_fields(got), _all_fields(want)
    assert a.keys() == b.keys()
    for name, value in b.items():
        other = a[name]
        if value is None:
            assert other is None, f'{name} {where}'
            continue
        assert isinstance(other, np.ndarray) and isinstance(value, np.ndarray), name
        assert (other.shape, other.dtype) == (value.shape, value.dtype), f'{name} {where}'
        # bit for bit, signed zeros included; a NaN is a NaN (its sign and payload depend
        # on operand order, which the compiler may swap in a commutative operation)
        nan = np.isnan(value) if value.dtype.kind == 'f' else np.zeros(value.shape, bool)
        assert np.array_equal(np.isnan(other) if value.dtype.kind == 'f' else nan, nan), \
            f'{name} {where}: {other} != {value}'
        assert other[~nan].tobytes() == value[~nan].tobytes(), \
            f'{name} {where}: {other} != {value}'


def _configs():
    heights = dataclasses.replace(Mechanism.default('ball_top'),
                                  attach_platform=np.array(Mechanism.default().attach_platform)
                                  * [1.0, 1.0, 0.0] + [0.0, 0.0, 0.01])
    return {
        'ball_top': ChainConfig(mechanism=Mechanism.default('ball_top')),
        'ball_bottom': ChainConfig(mechanism=Mechanism.default('ball_bottom')),
        'ball_top, heights, no reversal': ChainConfig(
            mechanism=heights, agv=AgvParams(reverse_drive=False)),
        # limits near the medians of the motion below: every flag both raised and not
        'ball_bottom, tight limits': ChainConfig(
            mechanism=Mechanism.default('ball_bottom'),
            agv_limits=AgvLimits(max_speed=0.07, max_acceleration=0.09, max_steer_rate=1.7,
                                 max_steer_acceleration=4.0, max_drive_torque=0.03,
                                 max_steer_torque=6e-5),
            limits=DynamicsLimits(max_mu=0.75)),
    }


@pytest.mark.parametrize('with_jerk', [True, False])
@pytest.mark.parametrize('name', list(_configs()))
def test_compiled_stepper_equals_the_float_stepper_bit_for_bit(name, with_jerk,
                                                               trajectory_factory):
    """Random motion with garbage in it (NaN, inf, out of reach), steer-branch jumps and
    held AGVs: every field of every step identical, and the steer state too."""
    config = _configs()[name]
    rng = np.random.default_rng(41)
    traj = trajectory_factory(rng, n=400, rate_hz=200.0, with_jerk=True)
    q, omega, q_ddot = traj.q.copy(), traj.omega.copy(), traj.q_ddot.copy()
    q_dot = traj.q_dot.copy()
    omega[50] = np.nan
    q_ddot[51, 1] = np.inf
    q[52, 2] = 5.0                     # out of reach
    q_ddot[300, 2] = -30.0             # falling faster than g: lift-off
    q_dot[100:130] = 0.0               # the AGVs stop and hold their headings
    omega[100:130] = 0.0
    q_dot[200] = -q_dot[199]           # reversal: a steer-branch jump
    floats = ChainStepper(config, initial_heading=0.1)
    fast = ChainStepper(config, initial_heading=0.1, compiled=True)
    assert fast.compiled and not floats.compiled
    held = branch_jumps = 0
    raised = {}
    branch = fast.state().steer._sample
    for k in range(len(traj.t)):
        jerks = (traj.q_dddot[k], traj.omega_ddot[k]) if with_jerk else (None, None)
        args = (traj.t[k], q[k], traj.R[k], q_dot[k], omega[k], q_ddot[k],
                traj.omega_dot[k], *jerks)
        want = floats.step(*args)
        _assert_identical(fast.step(*args), want, f'at sample {k}')
        assert fast.state().steer._sample == floats.state().steer._sample
        held += int(want.motion.held.sum())
        for f in dataclasses.fields(want.flags):
            raised.setdefault(f.name, set()).update(
                np.asarray(getattr(want.flags, f.name)).ravel().tolist())
        now = fast.state().steer._sample
        branch_jumps += int(branch is not None and now.branch != branch.branch)
        branch = now
    assert held > 30 and branch_jumps > 0   # (the comparison covers those branches)
    if 'tight' in name:
        # (ok is never true here: some limit is always exceeded; it is in the other cases)
        assert [flag for flag, seen in raised.items() if seen != {True, False}] == ['ok']
    else:
        assert raised['ok'] == {True, False}


def test_compiled_stepper_state_reset_and_refusals(trajectory_factory, monkeypatch):
    config = ChainConfig()
    traj = trajectory_factory(np.random.default_rng(43), n=60, rate_hz=200.0, with_jerk=False)
    fast = ChainStepper(config, initial_heading=0.2, compiled=True)
    floats = ChainStepper(config, initial_heading=0.2)

    def args(k, shift=0.0):
        return (traj.t[k] + shift, traj.q[k], traj.R[k], traj.q_dot[k], traj.omega[k],
                traj.q_ddot[k], traj.omega_dot[k])

    for k in range(30):
        floats.step(*args(k))
        fast.step(*args(k))
    twin, twin_ref = fast.copy(), floats.copy()
    assert twin.compiled and not twin_ref.compiled
    for k in range(30, 35):     # copies go ahead on their own ...
        _assert_identical(twin.step(*args(k)), twin_ref.step(*args(k)), f'copy, {k}')
    saved = fast.state()
    for k in range(40, 50):
        fast.step(*args(k, 1.0))
    fast.restore(saved)
    for k in range(30, 60):
        _assert_identical(fast.step(*args(k)), floats.step(*args(k)), f'after restore, {k}')
    with pytest.raises(ValueError, match='increase'):
        fast.step(*args(10))
    fast.reset(0.2)
    floats.reset(0.2)
    _assert_identical(fast.step(*args(0)), floats.step(*args(0)), 'after reset')
    # eq 24 needs an interval once a steer rate is known: the same refusal as the float path
    fast.restore(saved)
    fast._t_prev = None
    with pytest.raises(ValueError, match='dt is required'):
        fast.step(*args(31))
    monkeypatch.setenv('AGVPM_JIT', '0')
    with pytest.raises(ValueError, match='numba'):
        ChainStepper(config, compiled=True)
