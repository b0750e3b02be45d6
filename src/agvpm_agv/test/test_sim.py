"""Simulated synchro-drive AGV behind the AgvHardware interface."""

import math

import numpy as np
import pytest

from agvpm_agv import (
    AgvHardware,
    AgvLimits,
    AgvParams,
    SimulatedAgv,
    SteerTracker,
    agv_ik,
    drive_inertia,
)

DT = 1e-3
EPS = 1e-9


def run(sim, steps, dt=DT):
    return [sim.update(dt) for _ in range(steps)]


def series(states, name):
    return np.stack([getattr(s, name) for s in states])


def test_constant_velocity_reaches_the_right_position():
    params, limits = AgvParams(), AgvLimits()
    rng = np.random.default_rng(1)
    heading = rng.uniform(-np.pi, np.pi, 3)
    start = rng.uniform(-1, 1, (3, 2))
    speed = np.array([0.5, 1.0, -0.3])
    sim = SimulatedAgv(params, limits, position=start, steer_angle=heading)
    sim.command(heading, 0.0, speed / params.wheel_radius)
    states = run(sim, 2000)
    # ramp at max_acceleration, then cruise: distance = v (T - |v| / (2 a))
    travelled = speed * (2.0 - np.abs(speed) / (2 * limits.max_acceleration))
    u = np.stack([np.cos(heading), np.sin(heading)], -1)
    expected = start + travelled[:, None] * u
    final = states[-1]
    np.testing.assert_allclose(np.stack([final.x, final.y], -1), expected, atol=1e-9)
    np.testing.assert_allclose(final.drive_angle * params.wheel_radius, travelled, atol=1e-9)
    np.testing.assert_allclose(final.steer_angle, heading, atol=1e-12)
    np.testing.assert_allclose(final.drive_torque, 0.0, atol=1e-12)  # cruising, no load
    assert final.time == pytest.approx(2.0)


def test_limits_are_respected():
    params, limits = AgvParams(), AgvLimits()
    sim = SimulatedAgv(params, limits, position=np.zeros((2, 2)), steer_angle=[0.0, 1.0])
    target = np.array([3.0, -2.0])
    sim.command(target, 0.0, np.array([200.0, -200.0]))  # beyond max_speed / r = 75 rad/s
    states = run(sim, 1500)
    r = params.wheel_radius
    steer_rate = series(states, 'steer_rate')
    drive_rate = series(states, 'drive_rate')
    assert np.abs(steer_rate).max() <= limits.max_steer_rate + EPS
    assert np.abs(np.diff(steer_rate, axis=0) / DT).max() <= limits.max_steer_acceleration + EPS
    assert np.abs(drive_rate * r).max() <= limits.max_speed + EPS
    assert np.abs(np.diff(drive_rate, axis=0) / DT * r).max() <= limits.max_acceleration + EPS
    # the limits are reached, and the steering settles on the target without overshoot
    assert np.abs(steer_rate).max() == pytest.approx(limits.max_steer_rate)
    np.testing.assert_allclose(drive_rate[-1] * r, [1.5, -1.5])
    steer = series(states, 'steer_angle')
    np.testing.assert_allclose(steer[-1], target, atol=1e-6)
    start = np.array([0.0, 1.0])
    assert np.all((steer - start) / (target - start) <= 1.0 + 1e-6)
    assert np.abs(series(states, 'drive_torque')).max() <= limits.max_drive_torque + EPS
    assert np.abs(series(states, 'steer_torque')).max() <= limits.max_steer_torque + EPS


def test_torque_limit_bounds_acceleration():
    params = AgvParams()
    limits = AgvLimits(max_drive_torque=0.05, max_acceleration=50.0)
    sim = SimulatedAgv(params, limits)
    sim.set_leg_force([1.0, 0.0, -5.0])  # along the heading: helps the drive forward
    sim.command(0.0, 0.0, 50.0)
    states = run(sim, 5)
    r = params.wheel_radius
    acc = np.diff(np.r_[0.0, series(states, 'drive_rate')]) / DT
    np.testing.assert_allclose(acc, (0.05 + r * 1.0) / drive_inertia(params), rtol=1e-9)
    np.testing.assert_allclose(series(states, 'drive_torque'), 0.05, rtol=1e-9)


def test_stop_decelerates_within_limits():
    params, limits = AgvParams(), AgvLimits()
    r = params.wheel_radius
    sim = SimulatedAgv(params, limits, steer_angle=0.4)
    sim.command(0.4, 0.0, 1.2 / r)
    run(sim, 500)
    before = sim.read_state()
    assert before.drive_rate * r == pytest.approx(1.2) and not before.stopped
    sim.stop()
    states = run(sim, 400)
    drive_rate = np.r_[before.drive_rate, series(states, 'drive_rate')]
    decel = np.diff(drive_rate) / DT * r
    assert decel.max() <= EPS and decel.min() >= -limits.max_acceleration - EPS
    stopped_at = np.argmax(drive_rate == 0.0)
    assert stopped_at * DT == pytest.approx(1.2 / limits.max_acceleration, abs=DT)
    distance = np.hypot(states[-1].x - before.x, states[-1].y - before.y)
    assert distance == pytest.approx(1.2**2 / (2 * limits.max_acceleration), rel=1e-6)
    assert states[-1].stopped and states[-1].drive_rate == 0.0
    assert states[-1].steer_angle == pytest.approx(0.4)
    sim.command(0.4, 0.0, 0.1 / r)  # a command clears the stop
    assert not sim.update(DT).stopped


def test_stop_brakes_a_turning_steer():
    params, limits = AgvParams(), AgvLimits()
    sim = SimulatedAgv(params, limits)
    sim.command(3.0)
    run(sim, 150)
    assert abs(sim.read_state().steer_rate) == pytest.approx(limits.max_steer_rate)
    sim.stop()
    states = run(sim, 200)
    rate = np.r_[limits.max_steer_rate, series(states, 'steer_rate')]
    assert np.abs(np.diff(rate) / DT).max() <= limits.max_steer_acceleration + EPS
    assert states[-1].steer_rate == 0.0


def test_watchdog_and_nan_steer_hold():
    params = AgvParams()
    sim = SimulatedAgv(params, command_timeout=0.05, steer_angle=0.2)
    sim.command(np.nan, 0.0, 10.0)  # NaN: keep the wheels where they are
    states = run(sim, 40)
    assert not states[-1].stopped
    np.testing.assert_array_equal(series(states, 'steer_angle'), 0.2)
    states = run(sim, 20)
    assert states[-1].stopped  # no command for more than 50 ms


def test_closed_loop_tracks_an_ik_trajectory(planar):
    """IK -> simulated actuators -> integrated position follows b(t) (forward kinematics)."""
    params, limits = AgvParams(), AgvLimits()
    t = np.arange(0.0, 2.0, DT)
    traj = planar(np.random.default_rng(12), t, turns=0.5)
    m = agv_ik(params, traj.b_dot, traj.b_ddot, traj.b_dddot)
    assert np.abs(m.steer_rate).max() < limits.max_steer_rate
    sim = SimulatedAgv(params, limits, position=traj.b[0, :, :2], steer_angle=m.steer_angle[0],
                       steer_rate=m.steer_rate[0], drive_rate=m.drive_rate[0])
    tracker = SteerTracker(params, initial_heading=m.steer_angle[0])
    xy = []
    for k in range(len(t)):
        sim.command_motion(tracker.update(traj.b_dot[k], traj.b_ddot[k], dt=DT))
        state = sim.update(DT)
        xy.append(np.stack([state.x, state.y], -1))
    # state k is at t[k] + DT
    err = np.linalg.norm(np.array(xy)[:-1] - traj.b[1:, :, :2], axis=-1)
    assert err.max() < 1e-3  # measured 0.32 mm


def test_hardware_interface_is_abstract():
    with pytest.raises(TypeError):
        AgvHardware()  # type: ignore[abstract]

    class Partial(AgvHardware):
        def command(self, steer_angle, steer_rate=0.0, drive_rate=0.0, **kw):
            self.sent = (steer_angle, steer_rate, drive_rate, kw)

    with pytest.raises(TypeError):
        Partial()  # type: ignore[abstract]

    class Recorder(Partial):
        def update(self, dt):
            return None

        def read_state(self):
            return None

        def stop(self):
            pass

    rec = Recorder()
    m = agv_ik(AgvParams(), [0.1, 0.0, 0.0], [0.0, 0.2, 0.0])
    rec.command_motion(m)
    assert rec.sent[0] == m.steer_angle and rec.sent[2] == m.drive_rate
    assert rec.sent[3]['steer_acceleration'] == m.steer_acceleration
    rec.close()


def test_rejects_bad_arguments():
    with pytest.raises(ValueError, match='dt'):
        SimulatedAgv(AgvParams()).update(0.0)
    with pytest.raises(ValueError, match='position'):
        SimulatedAgv(AgvParams(), position=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match='broadcast'):
        SimulatedAgv(AgvParams(), position=np.zeros((3, 2))).command(np.zeros(2))


def test_steering_turns_the_shortest_way():
    sim = SimulatedAgv(AgvParams(), steer_angle=0.0)
    sim.command(2 * np.pi - 0.1)  # same heading as -0.1: turn by -0.1, not +6.18
    states = run(sim, 400)
    steer = series(states, 'steer_angle')
    assert steer[-1] == pytest.approx(-0.1, abs=1e-6)
    assert steer.min() >= -0.1 - 1e-12 and steer.max() <= 1e-12


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_one_agv_on_floats_equals_the_array_form(seed):
    """The float path of one AGV (shape (), Python-number commands, what the driver node
    runs) gives the states of the array path (shape (1,)) along a random command stream with
    stops, watchdog timeouts, leg forces beyond the torque limit, large and tiny steps."""
    rng = np.random.default_rng(seed)
    params = AgvParams()
    limits = AgvLimits(max_drive_torque=0.05)  # low: the torque bounds of the drive bite
    one = SimulatedAgv(params, limits, position=(0.1, -0.2), steer_angle=0.3,
                       command_timeout=0.05)
    arr = SimulatedAgv(params, limits, position=[(0.1, -0.2)], steer_angle=[0.3],
                       command_timeout=0.05)
    fields = ('x', 'y', 'steer_angle', 'steer_rate', 'drive_angle', 'drive_rate',
              'drive_torque', 'steer_torque')
    used_float_path = 0
    for k in range(3000):
        event = rng.random()
        if event < 0.4:
            cmd = (float(rng.uniform(-8.0, 8.0)), float(rng.normal(0.0, 2.0)),
                   float(rng.normal(0.0, 30.0)))
            if rng.random() < 0.05:
                cmd = (math.nan, cmd[1], cmd[2])  # heading unknown: hold the steer
            if rng.random() < 0.03:
                cmd = (cmd[0], math.inf, -math.inf)  # rates clipped to the limits
            one.command(*cmd)
            arr.command([cmd[0]], [cmd[1]], [cmd[2]])
        elif event < 0.42:
            one.stop()
            arr.stop()
        elif event < 0.5:
            force = rng.normal(0.0, 3.0, 3) * (10.0 if rng.random() < 0.2 else 1.0)
            one.set_leg_force(force)
            arr.set_leg_force(force[None])
        dt = float(rng.choice([1e-4, 0.005, 0.005, 0.01, 0.05]))
        a, b = one.update(dt), arr.update(dt)
        used_float_path += one._scalar_force_finite
        assert a.stopped == b.stopped and a.time == b.time, k
        for name in fields:
            va, vb = float(getattr(a, name)), float(getattr(b, name)[0])
            assert np.shape(getattr(a, name)) == ()
            assert abs(va - vb) <= 1e-12 * max(1.0, abs(vb)), (k, name, va, vb)
    assert used_float_path > 2500


def test_one_agv_with_a_non_finite_leg_force_takes_the_array_form():
    one = SimulatedAgv(AgvParams(), position=(0.0, 0.0), steer_angle=0.0)
    one.command(0.0, 0.0, 5.0)
    one.set_leg_force([math.nan, 0.0, -1.0])
    state = one.update(0.01)
    assert math.isnan(float(state.drive_torque))  # as the array form gives it
