"""The controller's governor: validation, soft stop within the deceleration, jump-free blend."""

from __future__ import annotations

import numpy as np

from agvpm_bringup.governor import (Governor, GovernorParams, Mode, PlatformMotion,
                                    validate_command)
from agvpm_kinematics.rotation import matrix_to_rotvec, rotvec_to_matrix


def _motion(t: float, q=(0.0, 0.0, 0.15), v=(0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0),
            yaw: float = 0.0) -> PlatformMotion:
    z = np.zeros(3)
    return PlatformMotion(t, np.array(q, float), rotvec_to_matrix(np.array([0, 0, yaw])),
                          np.array(v, float), np.array(w, float), z, z)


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
    for quat in ([0, 0, 0, 0.0], [0, 0, 0, 1.01], [1, 1, 0, 0.0]):
        assert validate_command(10, 5, **dict(ok, quat=np.array(quat)))[0] == 'bad_quaternion'
    assert validate_command(10, 5, **dict(ok, quat=np.array([0, 0, 0, 1.0005]))) is None


def test_brake_respects_deceleration_and_comes_to_rest() -> None:
    p = GovernorParams(stop_deceleration=0.5, stop_angular_deceleration=2.0)
    g = Governor(p)
    start = _motion(0.0, v=(0.3, -0.4, 0.0), w=(0.0, 0.0, 1.0))
    assert g.on_command(start) is start
    g.accepted(start)
    g.refuse()
    assert g.mode == Mode.BRAKE
    dt = 0.01
    speeds, rates = [0.5], [1.0]
    for _ in range(200):
        m = g.brake_step(dt)
        if m is None:
            break
        speeds.append(float(np.linalg.norm(m.v)))
        rates.append(float(np.linalg.norm(m.w)))
    assert g.mode == Mode.HOLD
    dv = -np.diff(speeds) / dt
    dw = -np.diff(rates) / dt
    assert dv.max() <= 0.5 + 1e-9 and dv.min() >= -1e-12
    assert dw.max() <= 2.0 + 1e-9
    # stopping distance v^2 / (2 a) along the original direction
    travelled = np.linalg.norm(g.executed.q - start.q)
    assert abs(travelled - 0.5 ** 2 / (2 * 0.5)) < 0.01
    assert np.allclose(g.executed.v, 0) and np.allclose(g.executed.w, 0)


def test_blend_converges_without_jump() -> None:
    rng = np.random.default_rng(7)
    p = GovernorParams()
    g = Governor(p)
    rest = _motion(0.0)
    g.on_command(rest)
    g.accepted(rest)
    g.refuse()
    while g.brake_step(0.01) is not None and g.mode == Mode.BRAKE:
        pass
    assert g.mode == Mode.HOLD
    # the command stream moves at constant velocity from a pose 2 cm and 0.05 rad away
    v_c = np.array([0.05, 0.02, 0.0])
    w_c = np.array([0.0, 0.0, 0.1])
    q0 = np.array([0.02, -0.01, 0.15]) + rng.normal(0, 1e-3, 3)
    prev = g.executed
    max_dv = 0.0
    t = 0.0
    for _ in range(1000):
        t += 0.01
        cmd = PlatformMotion(t, q0 + v_c * t, rotvec_to_matrix(np.array([0, 0, 0.05 + 0.1 * t])),
                             v_c, w_c, np.zeros(3), np.zeros(3))
        m = g.on_command(cmd)
        assert m is not None
        g.accepted(m)
        max_dv = max(max_dv, float(np.linalg.norm(m.v - prev.v)))
        assert np.linalg.norm(m.q - prev.q) < 0.01  # no pose jump
        prev = m
        if g.mode == Mode.TRACK:
            break
    assert g.mode == Mode.TRACK, 'blend did not converge in 10 s'
    assert np.linalg.norm(prev.q - cmd.q) < p.blend_position_tolerance
    assert np.linalg.norm(matrix_to_rotvec(cmd.R @ prev.R.T)) < p.blend_rotation_tolerance
    # velocity changes only by bounded acceleration steps (no velocity step)
    assert max_dv <= (p.blend_max_acceleration + 1e-9) * 0.01 + 1e-12


def test_stop_request_blocks_commands_until_resume() -> None:
    g = Governor(GovernorParams())
    m = _motion(0.0)
    g.accepted(g.on_command(m))
    g.request_stop()
    assert g.on_command(_motion(0.1)) is None
    while g.brake_step(0.01) is not None and g.mode == Mode.BRAKE:
        pass
    assert g.on_command(_motion(0.2)) is None
    g.resume()
    assert g.on_command(_motion(0.3)) is not None
    assert g.mode == Mode.BLEND
