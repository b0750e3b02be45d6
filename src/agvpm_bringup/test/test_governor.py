"""The controller's governor: validation, jerk-limited soft stop, jump-free blend, protocol.

The brake is checked against the closed-form S-curve (an independent computation of the same
profile: phases of constant jerk and constant deceleration), the blend by finite differences
of its own samples, and a hypothesis property test drives the brake from random states.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agvpm_bringup.governor import (Governor, GovernorParams, Mode, PlatformMotion,
                                    stop_substep, validate_command)
from agvpm_kinematics.rotation import matrix_to_rotvec, rotvec_to_matrix


def _motion(t: float, q=(0.0, 0.0, 0.15), v=(0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0),
            a=(0.0, 0.0, 0.0), alpha=(0.0, 0.0, 0.0), yaw: float = 0.0) -> PlatformMotion:
    return PlatformMotion(t, np.array(q, float), rotvec_to_matrix(np.array([0, 0, yaw])),
                          np.array(v, float), np.array(w, float), np.array(a, float),
                          np.array(alpha, float))


def _tracking(g: Governor, m: PlatformMotion) -> None:
    """Bring ``g`` into TRACK executing ``m`` (a first command at rest, then ``m``)."""
    first = m.at_rest(m.t - 0.01)
    assert g.on_command(first) is first
    g.accepted(first)
    assert g.mode == Mode.TRACK
    assert g.on_command(m) is m
    g.accepted(m)


def test_validation_codes() -> None:
    ok = dict(q=np.zeros(3), quat=np.array([0, 0, 0, 1.0]), vectors=np.zeros((4, 3)),
              quaternion_tolerance=1e-3)
    assert validate_command(10, 5, **ok) is None
    assert validate_command(10, None, **ok) is None
    assert validate_command(5, 5, **ok)[0] == 'stamp_not_increasing'
    assert validate_command(4, 5, **ok)[0] == 'stamp_not_increasing'
    bad = dict(ok, vectors=np.array([[0, np.nan, 0]]))
    assert validate_command(10, 5, **bad)[0] == 'non_finite'
    bad = dict(ok, q=np.array([np.inf, 0, 0]))
    assert validate_command(10, 5, **bad)[0] == 'non_finite'
    bad = dict(ok, vectors=np.array([[0, 2e6, 0]]))
    assert validate_command(10, 5, **bad)[0] == 'out_of_range'
    bad = dict(ok, q=np.array([0, 0, -1e300]))
    assert validate_command(10, 5, **bad)[0] == 'out_of_range'
    for quat in ([0, 0, 0, 0.0], [0, 0, 0, 1.01], [1, 1, 0, 0.0]):
        assert validate_command(10, 5, **dict(ok, quat=np.array(quat)))[0] == 'bad_quaternion'
    assert validate_command(10, 5, **dict(ok, quat=np.array([0, 0, 0, 1.0005]))) is None


def _s_curve(s0: float, a0: float, dec: float, jerk: float) -> tuple[float, float]:
    """Stop time and distance of the 1-D jerk-limited stop from speed s0 > 0 with along-path
    acceleration a0 >= -dec, assuming it reaches the full deceleration (closed form)."""
    t = dist = 0.0
    s, a = s0, a0
    # ramp the acceleration to -dec at the jerk limit
    tau = (a + dec) / jerk
    dist += s * tau + a * tau ** 2 / 2 - jerk * tau ** 3 / 6
    s += a * tau - jerk * tau ** 2 / 2
    t += tau
    # cruise until the ramp-out removes exactly the remaining speed
    ramp = dec / jerk
    left = dec * ramp / 2
    tau = (s - left) / dec
    assert tau >= 0, 'too slow to reach the full deceleration'
    dist += s * tau - dec * tau ** 2 / 2
    s -= dec * tau
    t += tau
    dist += s * ramp - dec * ramp ** 2 / 2 + jerk * ramp ** 3 / 6
    return t + ramp, dist


def test_brake_matches_the_closed_form_s_curve() -> None:
    rng = np.random.default_rng(3)
    p = GovernorParams()
    for dt in (0.01, 0.0037):  # tick periods: the result must not depend on them
        for _ in range(5):
            speed = rng.uniform(0.1, 1.4)
            a_along = rng.uniform(-0.5, 2.0)
            direction = np.array([*rng.normal(size=2), 0.0])
            direction /= np.linalg.norm(direction)
            g = Governor(p)
            start = _motion(1.0, v=speed * direction, a=a_along * direction)
            _tracking(g, start)
            g.refuse()
            assert g.mode == Mode.BRAKE
            samples = [start]
            while g.mode == Mode.BRAKE:
                m = g.brake_step(dt)
                g.accepted(m)
                samples.append(m)
                assert len(samples) < 2000
            assert g.mode == Mode.HOLD
            t_stop, d_stop = _s_curve(speed, a_along, p.stop_deceleration, p.stop_jerk)
            t_rest = samples[-1].t - start.t
            assert t_stop - 1e-9 <= t_rest < t_stop + dt + 1e-9
            travelled = samples[-1].q - start.q
            # the ramp-up ends inside an integration step h (a partial-jerk step): the speed
            # differs by up to jerk h^2, the distance by that times the stop time
            bound = p.stop_jerk * p.max_step ** 2 * t_stop
            assert abs(np.linalg.norm(travelled) - d_stop) < bound
            assert np.linalg.norm(np.cross(travelled, direction)) < 1e-12  # kept its path
            v = np.array([m.v for m in samples])
            a = np.array([m.a for m in samples])
            t = np.array([m.t for m in samples])
            jerk = np.linalg.norm(np.diff(a, axis=0), axis=1) / np.diff(t)
            assert jerk.max() <= p.stop_jerk * (1 + 1e-9)
            # never faster backwards than the final ramp's rounding, deceleration bounded
            assert (v @ direction).min() >= 0.0
            assert (a @ direction).min() >= -p.stop_deceleration * (1 + 1e-9)


def test_brake_stops_vertical_and_rotation_on_their_own() -> None:
    p = GovernorParams()
    g = Governor(p)
    start = _motion(0.0, v=(1.2, 0.0, 0.05), w=(0.0, 0.3, 1.0))
    _tracking(g, start)
    g.refuse()
    t_z = t_w = None
    prev = start
    while g.mode == Mode.BRAKE:
        m = g.brake_step(0.01)
        g.accepted(m)
        if t_z is None and m.v[2] == 0.0:
            t_z = m.t
        if t_w is None and not m.w.any():
            t_w = m.t
        assert np.linalg.norm(m.alpha - prev.alpha) <= p.stop_angular_jerk * 0.01 * (1 + 1e-9)
        prev = m
    # vertical: 0.05 m/s at 0.5 m/s^2 (+ ramps); rotation: 1.04 rad/s at 2 rad/s^2
    assert t_z is not None and t_z - start.t < 0.05 / p.stop_deceleration + 0.1
    assert t_w is not None and t_w - start.t < math.hypot(0.3, 1.0) / 2.0 + 0.1
    assert g.executed.t - start.t > 1.2 / p.stop_deceleration  # the horizontal goes on
    assert abs(g.executed.q[2] - start.q[2]) < 0.05 ** 2 / (2 * p.stop_deceleration) + 1e-3


@settings(max_examples=150, deadline=None)
@given(v=st.lists(st.floats(-1.5, 1.5), min_size=3, max_size=3),
       a=st.lists(st.floats(-5.0, 5.0), min_size=3, max_size=3),
       dt=st.sampled_from([0.002, 0.0093, 0.01, 0.05]))
def test_stop_substep_properties(v: list[float], a: list[float], dt: float) -> None:
    """From any state: jerk within the limit, rest reached in bounded time, acceleration
    bounded (along the path by max(|a0|, deceleration), across it by |a0|), no reversal
    along the direction of travel.

    The one excess: a channel that already decelerates at d0 so close to rest that the
    jerk limit would reverse it (|v0| < d0^2 / (2 jerk)) stops with the jerk d0^2 / (2 |v0|).
    """
    dec, jerk = 0.5, 20.0
    vel, acc = np.array(v), np.array(a)
    a0 = float(np.linalg.norm(acc))
    s0 = float(np.linalg.norm(vel))
    d0 = -float(acc @ vel) / s0 if s0 > 0 else 0.0
    j_max = max(jerk, d0 * d0 / (2 * s0)) if d0 > 0 else jerk
    u0 = vel / s0 if s0 > 0 else None
    t = 0.0
    j = np.zeros(3)
    while vel.any() or acc.any():
        _, vel, new, j = stop_substep(vel, acc, dec, jerk, dt)
        # the final ramp's jerk d^2/(2 s) is the limit up to rounding, the perpendicular
        # ramp-out adds its own: at most sqrt(2) jerk in all
        assert np.linalg.norm(new - acc) <= math.sqrt(2) * j_max * dt * (1 + 1e-6) + 1e-12
        # along the path at most max(|a0|, deceleration), across it at most |a0|
        assert np.linalg.norm(new) <= math.hypot(max(a0, dec), a0) * (1 + 1e-9) + 1e-12
        if u0 is not None and abs(float(acc @ u0)) >= 0.999 * a0:  # along the travel
            assert float(vel @ u0) >= -1e-12
        acc = new
        t += dt
        assert t < 3.0 / dec + 2 * (a0 + dec) / jerk + 1.0
    assert np.linalg.norm(j) == 0.0


def test_blend_converges_without_jump() -> None:
    rng = np.random.default_rng(7)
    p = GovernorParams()
    g = Governor(p)
    _tracking(g, _motion(0.01))
    g.refuse()
    while g.mode == Mode.BRAKE:
        g.accepted(g.brake_step(0.01))
    assert g.mode == Mode.HOLD
    # the command stream moves at constant velocity from a pose 2 cm and 0.05 rad away
    v_c = np.array([0.05, 0.02, 0.0])
    w_c = np.array([0.0, 0.0, 0.1])
    q0 = np.array([0.02, -0.01, 0.15]) + rng.normal(0, 1e-3, 3)
    prev = g.executed
    dt = 0.01
    t = prev.t
    max_jerk = max_angular_jerk = 0.0
    for _ in range(1000):
        t += dt
        cmd = PlatformMotion(t, q0 + v_c * t, rotvec_to_matrix(np.array([0, 0, 0.05 + 0.1 * t])),
                             v_c, w_c, np.zeros(3), np.zeros(3))
        m = g.on_command(cmd)
        assert m is not None
        g.accepted(m)
        dv = np.linalg.norm(m.v - prev.v)
        assert dv <= np.linalg.norm(prev.a) * dt + p.blend_max_jerk * dt * dt
        max_jerk = max(max_jerk, float(np.linalg.norm(m.a - prev.a)) / dt)
        max_angular_jerk = max(max_angular_jerk, float(np.linalg.norm(m.alpha - prev.alpha)) / dt)
        assert np.linalg.norm(m.v - cmd.v) < 0.25  # the relative speed is clipped
        prev = m
        if g.mode == Mode.TRACK:
            break
    assert g.mode == Mode.TRACK, 'blend did not converge in 10 s'
    assert prev is cmd  # the switch executes the command itself
    assert t - g.executed.t < 1e-12 and t < 4.0
    # no velocity or acceleration step (the command has zero acceleration and jerk)
    assert max_jerk <= p.blend_max_jerk * (1 + 1e-9)
    assert max_angular_jerk <= p.blend_max_angular_jerk * (1 + 1e-9)


def test_blend_corrects_height_on_its_own_channel() -> None:
    """A stream that starts 1.41 m away horizontally and 4 cm lower: the height error is
    taken out on its own (at up to blend_max_speed), not at the 3 % of the correction speed
    a single clip of the whole offset would leave it (that carried the replayed paper
    maneuver out of the workspace: the command's own climb plus the untaken 4 cm)."""
    p = GovernorParams()
    g = Governor(p)
    g.start_at(np.array([1.0, 1.0, 0.11]), np.eye(3), 0.0)
    assert g.mode == Mode.HOLD
    q0 = np.array([0.0, 0.0, 0.15])
    v_c = np.array([0.0, 0.0, 0.01])  # the command climbs slowly
    dt = 0.01
    prev = g.executed
    worst_h = worst_z = 0.0
    for k in range(1, 201):  # 2 s
        t = k * dt
        cmd = PlatformMotion(t, q0 + v_c * t, np.eye(3), v_c, np.zeros(3), np.zeros(3),
                             np.zeros(3))
        m = g.on_command(cmd)
        assert m is not None
        g.accepted(m)
        rel = m.v - cmd.v  # the blend's velocity relative to the command's
        worst_h = max(worst_h, math.hypot(rel[0], rel[1]))
        worst_z = max(worst_z, abs(rel[2]))
        prev = m
    # each channel within the limit (the horizontal one at it: its offset is large; the
    # clip is on the velocity demand, which the velocity loop follows within 1 %)
    assert 0.9 * p.blend_max_speed < worst_h <= 1.01 * p.blend_max_speed
    assert worst_z <= 1.01 * p.blend_max_speed
    err = prev.q - (q0 + v_c * 2.0)
    assert math.hypot(err[0], err[1]) > 0.9  # still far horizontally
    assert abs(err[2]) < 2e-3, err  # but at the command's height
    # (one clip of the whole offset: 0.2 m/s * 0.04 / 1.41, about 6 mm/s: 3 cm left)


def test_first_command_at_rest_tracks_and_moving_one_blends() -> None:
    g = Governor(GovernorParams())
    first = _motion(5.0)
    assert g.on_command(first) is first
    g.accepted(first)
    assert g.mode == Mode.TRACK
    g = Governor(GovernorParams())
    moving = _motion(5.0, v=(0.3, 0.0, 0.0))
    m = g.on_command(moving)
    assert m is not moving and m.is_rest() and np.array_equal(m.q, moving.q) and m.t == 5.0
    g.accepted(m)
    assert g.mode == Mode.BLEND


def test_refused_proposal_leaves_no_trace() -> None:
    g = Governor(GovernorParams())
    m0 = _motion(0.0)
    _tracking(g, _motion(0.02, v=(0.1, 0, 0)))
    executed = g.executed
    g.on_command(_motion(0.03, v=(0.1, 0, 0), q=(5.0, 0, 0.15)))
    g.refuse()
    assert g.executed is executed and g.mode == Mode.BRAKE
    m = g.brake_step(0.01)
    g.refuse()  # a brake sample the chain refused
    assert g.executed is executed
    assert g.freeze(m.t).is_rest()
    assert m0.t < g.executed.t


def test_stamp_gap_and_stale_commands() -> None:
    p = GovernorParams()
    g = Governor(p)
    _tracking(g, _motion(1.0))
    assert g.gap_problem(_motion(1.0 + p.command_timeout * 0.9)) is None
    assert g.gap_problem(_motion(1.0 + p.command_timeout * 1.1))[0] == 'stamp_gap'
    assert g.on_command(_motion(0.5)) is None  # older than the executed motion


def test_stop_request_blocks_commands_until_resume() -> None:
    g = Governor(GovernorParams())
    _tracking(g, _motion(0.01))
    g.request_stop()
    assert g.on_command(_motion(0.1)) is None
    while g.mode == Mode.BRAKE:
        g.accepted(g.brake_step(0.01))
    assert g.on_command(_motion(0.2)) is None
    g.resume()
    m = g.on_command(_motion(0.3, q=(0.01, 0.0, 0.15)))
    assert m is not None and m.is_rest() and np.array_equal(m.q, g.executed.q)
    g.accepted(m)
    assert g.mode == Mode.BLEND


def test_blend_rotation_error_is_world_frame() -> None:
    """A blend toward a pure yaw offset turns about +z only (no spurious tilt)."""
    g = Governor(GovernorParams())
    _tracking(g, _motion(0.01))
    g.refuse()
    while g.mode == Mode.BRAKE:
        g.accepted(g.brake_step(0.01))
    t = g.executed.t
    for _ in range(300):
        t += 0.01
        m = g.on_command(_motion(t, yaw=0.1))
        g.accepted(m)
    rv = matrix_to_rotvec(g.executed.R)
    assert abs(rv[2] - 0.1) < 1e-3 and np.abs(rv[:2]).max() < 1e-12


def test_start_at_holds_the_measured_pose_and_blends_from_it() -> None:
    """A governor started at a measured pose HOLDs there; the next command starts a blend
    at rest on that pose (not on the command's), and only an idle governor can be started."""
    g = Governor(GovernorParams())
    R = rotvec_to_matrix(np.array([0.0, 0.05, 0.2]))
    g.start_at(np.array([0.4, -0.3, 0.14]), R, 9.99)
    assert g.mode == Mode.HOLD and g.executed.is_rest() and g.executed.t == 9.99
    held = g.hold_step(0.01, settled=True)
    assert held is not None and np.array_equal(held.q, [0.4, -0.3, 0.14])
    cmd = _motion(10.0, q=(1.0, 1.0, 0.15), v=(0.5, 0.0, 0.0))
    m = g.on_command(cmd)
    assert m is not None and m.is_rest() and m.t == 10.0
    assert np.array_equal(m.q, [0.4, -0.3, 0.14]) and np.array_equal(m.R, R)
    g.accepted(m)
    assert g.mode == Mode.BLEND
    # the blend leaves from the measured pose at rest, moving toward the command
    m2 = g.on_command(_motion(10.01, q=(1.005, 1.0, 0.15), v=(0.5, 0.0, 0.0)))
    assert np.linalg.norm(m2.q - [0.4, -0.3, 0.14]) < 1e-3 and m2.v[0] > 0.0
    with pytest.raises(RuntimeError):
        g.start_at(np.zeros(3), np.eye(3), 11.0)
