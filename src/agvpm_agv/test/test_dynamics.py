"""AGV inverse dynamics (paper eqs 29-38): power balance, T^T form, holding torque."""

import numpy as np
import pytest

from agvpm_agv import (
    AgvMotion,
    AgvParams,
    agv_ik,
    agv_inverse_dynamics,
    agv_inverse_dynamics_newton_euler,
    holding_torque,
    synchro_drive_twist_map,
)

H = 1e-5  # central-difference step [s]


def kinetic_energy(params, b_dot, b_ddot):
    """KE of body + 3 wheels from the rolling condition, independent of the library.

    Wheel spin omega_s = n3 x b_dot / r (rolling without slip), steer rate from the
    curvature of the path, wheel KE = 1/2 m |b_dot|^2 + 1/2 omega^T I omega with the disc
    inertia I = I_a e e^T + I_d (1 - e e^T) about the axle e.

    Returns (total, steer part 3/2 I_d steer_rate^2), each shape (N, 3) [J].
    """
    k = np.array([0.0, 0.0, 1.0])
    r = params.wheel_radius
    spin = np.cross(k, b_dot) / r
    speed2 = np.sum(b_dot[..., :2] ** 2, axis=-1)
    turn = (b_dot[..., 0] * b_ddot[..., 1] - b_dot[..., 1] * b_ddot[..., 0]) / speed2
    omega = spin + turn[..., None] * k
    e = spin / np.linalg.norm(spin, axis=-1, keepdims=True)
    eet = e[..., :, None] * e[..., None, :]
    inertia = (params.axial_inertia * eet
               + params.diametral_inertia * (np.eye(3) - eet))
    wheel_rot = 0.5 * np.einsum('...i,...ij,...j->...', omega, inertia, omega)
    steer = 1.5 * params.diametral_inertia * turn**2
    return 0.5 * params.total_mass * speed2 + 3.0 * wheel_rot, steer


def leg_force_at(rng, t):
    """Smooth random leg forces, shape (N, 3, 3) [N], pushing down."""
    amp = rng.uniform(-3.0, 3.0, (3, 3))
    w = rng.uniform(0.5, 4.0, (3, 3))
    f = amp * np.cos(w * np.asarray(t)[:, None, None])
    f[..., 2] -= 5.0
    return f


@pytest.mark.parametrize('seed', [0, 1, 2, 3])
@pytest.mark.parametrize('reverse_heading', [False, True])
@pytest.mark.parametrize('form', ['closed', 'newton_euler'])
def test_power_balance(planar, seed, reverse_heading, form):
    """tau_theta theta_dot + tau_psi psi_dot = d(KE)/dt - leg_force . b_dot."""
    params = AgvParams(wheel_inertia_axial=3e-5, wheel_inertia_diametral=2e-5,
                       body_mass=0.7)
    t = np.linspace(0.0, 3.0, 301)
    traj = planar(np.random.default_rng(seed), t, turns=1.0 if seed % 2 else 0.0)
    heading = None
    if reverse_heading:  # drive the whole way with reversed wheels
        heading = np.arctan2(traj.b_dot[0, :, 1], traj.b_dot[0, :, 0]) + np.pi
    m = agv_ik(params, traj.b_dot, traj.b_ddot, traj.b_dddot, initial_heading=heading)
    assert m.reversed.all() == reverse_heading
    f = leg_force_at(np.random.default_rng(100 + seed), t)
    solve = agv_inverse_dynamics if form == 'closed' else agv_inverse_dynamics_newton_euler
    tau = solve(params, m, traj.b_ddot, f)
    power = tau.drive_torque * m.drive_rate + tau.steer_torque * m.steer_rate

    tp = planar(np.random.default_rng(seed), t + H, turns=1.0 if seed % 2 else 0.0)
    tm = planar(np.random.default_rng(seed), t - H, turns=1.0 if seed % 2 else 0.0)
    (ke_p, steer_p), (ke_m, steer_m) = (kinetic_energy(params, x.b_dot, x.b_ddot)
                                        for x in (tp, tm))
    dke = (ke_p - ke_m) / (2 * H)
    leg_power = np.einsum('...i,...i->...', f, traj.b_dot)
    expected = dke - leg_power
    scale = np.max(np.abs(dke) + np.abs(leg_power))
    assert np.max(np.abs(power - expected)) / scale < 1e-6
    # the gyroscopic terms cancel: each motor alone balances its own share of KE
    steer_power = tau.steer_torque * m.steer_rate
    dsteer = (steer_p - steer_m) / (2 * H)
    assert np.max(np.abs(steer_power - dsteer)) / np.max(np.abs(dsteer)) < 1e-6
    drive_power = tau.drive_torque * m.drive_rate
    assert np.max(np.abs(drive_power - (expected - dsteer))) / scale < 1e-6


def random_motion(rng, shape):
    return AgvMotion(
        steer_angle=rng.uniform(-10, 10, shape),
        steer_rate=rng.normal(0, 3, shape),
        steer_acceleration=rng.normal(0, 30, shape),
        drive_rate=rng.normal(0, 30, shape),
        drive_acceleration=rng.normal(0, 100, shape),
        held=np.zeros(shape, dtype=bool),
        reversed=np.zeros(shape, dtype=bool),
    )


def test_closed_form_equals_newton_euler_form():
    rng = np.random.default_rng(21)
    params = AgvParams(wheel_inertia_axial=4e-5, wheel_inertia_diametral=1e-5)
    shape = (50, 3)
    m = random_motion(rng, shape)
    b_ddot = rng.normal(0, 2, shape + (3,))  # need not match the motion
    f = rng.normal(0, 5, shape + (3,))
    closed = agv_inverse_dynamics(params, m, b_ddot, f)
    general = agv_inverse_dynamics_newton_euler(params, m, b_ddot, f)
    np.testing.assert_allclose(general.drive_torque, closed.drive_torque, rtol=1e-12,
                               atol=1e-15)
    np.testing.assert_allclose(general.steer_torque, closed.steer_torque, rtol=1e-12,
                               atol=1e-15)
    # leg moment (ball_top revolute) and (vertical) gravity do no work along T
    loaded = agv_inverse_dynamics_newton_euler(
        params, m, b_ddot, f, leg_moment=rng.normal(0, 1, shape + (3,)),
        gravity=(0.0, 0.0, rng.normal(0, 10)))
    np.testing.assert_allclose(loaded.drive_torque, closed.drive_torque, rtol=1e-12,
                               atol=1e-15)
    np.testing.assert_allclose(loaded.steer_torque, closed.steer_torque, rtol=1e-12,
                               atol=1e-15)
    # a tilted gravity would (the check can fail)
    tilted = agv_inverse_dynamics_newton_euler(params, m, b_ddot, f, gravity=(1.0, 0, -9.8))
    assert np.max(np.abs(tilted.drive_torque - closed.drive_torque)) > 1e-3
    # the vertical force does no work either
    f_vertical = f.copy()
    f_vertical[..., 2] += 100.0
    np.testing.assert_allclose(agv_inverse_dynamics(params, m, b_ddot, f_vertical)
                               .drive_torque, closed.drive_torque, rtol=1e-12)


def test_twist_map_rolls_without_slip():
    """T maps theta_dot to a wheel spin whose contact point is at rest."""
    rng = np.random.default_rng(4)
    params = AgvParams()
    angle = rng.uniform(-4, 4, 20)
    t_map = synchro_drive_twist_map(params, angle)
    speeds = rng.normal(0, 5, (20, 2))
    twist = np.einsum('...bic,...c->...bi', t_map, speeds)
    omega, c_dot = twist[:, :3, :3], twist[:, :3, 3:]
    contact = np.array([0.0, 0.0, -params.wheel_radius])
    np.testing.assert_allclose(c_dot + np.cross(omega, contact), 0.0, atol=1e-12)
    expected_v = params.wheel_radius * speeds[:, 0, None] * np.stack(
        [np.cos(angle), np.sin(angle), 0 * angle], -1)
    np.testing.assert_allclose(twist[:, 3, 3:], expected_v, atol=1e-12)
    np.testing.assert_array_equal(twist[:, 3, :3], 0.0)  # body does not rotate
    np.testing.assert_allclose(omega[..., 2], np.repeat(speeds[:, 1:], 3, axis=1))  # about +n3


def test_holding_torque_at_rest(reversing):
    """A stopped AGV holds against the leg force along its held heading."""
    params = AgvParams()
    rng = np.random.default_rng(8)
    t = np.arange(0.0, 2.0, 1e-3)
    traj = reversing(t, 0.9)
    m = agv_ik(params, traj.b_dot, traj.b_ddot, traj.b_dddot)
    f = rng.normal(0, 3, (3,))
    rest = m.held[:, 0] & (t > 1.6)
    assert rest.sum() > 100
    tau = agv_inverse_dynamics(params, m[rest], np.zeros((rest.sum(), 1, 3)), f)
    u = np.array([np.cos(0.9), np.sin(0.9), 0.0])
    np.testing.assert_allclose(tau.drive_torque, -params.wheel_radius * u @ f, rtol=1e-12)
    np.testing.assert_array_equal(tau.steer_torque, 0.0)
    np.testing.assert_allclose(holding_torque(params, 0.9, f), -params.wheel_radius * u @ f)
    # sign: a leg force along +u needs a negative drive torque; along the axle, none
    assert holding_torque(params, 0.9, 2.0 * u) < 0
    axle = np.array([-np.sin(0.9), np.cos(0.9), 0.0])
    assert abs(holding_torque(params, 0.9, axle + [0, 0, -5])) < 1e-15
    # it depends on the held heading (and flips with a reversed one)
    np.testing.assert_allclose(holding_torque(params, 0.9 + np.pi, f),
                               -holding_torque(params, 0.9, f))


def test_straight_line_acceleration_by_hand():
    """Newton by hand: a = 2 m/s^2 along 30 deg, no leg force, heading 30 deg."""
    params = AgvParams()
    r = params.wheel_radius
    u = np.array([np.cos(np.pi / 6), np.sin(np.pi / 6), 0.0])
    m = agv_ik(params, 0.4 * u, 2.0 * u, np.zeros(3))
    tau = agv_inverse_dynamics(params, m, 2.0 * u, np.zeros(3))
    # traction on the ground = m_tot a; each wheel's spin needs I_a a / r more
    expected = r * params.total_mass * 2.0 + 3 * params.axial_inertia * 2.0 / r
    np.testing.assert_allclose(tau.drive_torque, expected, rtol=1e-12)
    assert tau.steer_torque == 0.0


def test_one_sample_equals_batch():
    """Per-sample calls (the controller's) give the batch's torques bit for bit, NaN where
    the heading is unknown or a vertical component is not finite (it is dotted with 0)."""
    rng = np.random.default_rng(33)
    params = AgvParams(wheel_inertia_axial=2e-5, body_mass=0.9)
    shape = (40, 3)
    m = random_motion(rng, shape)
    m.steer_angle[3, 1] = np.nan
    b_ddot = rng.normal(0, 2, shape + (3,))
    f = rng.normal(0, 5, shape + (3,))
    b_ddot[5, 0, 2] = np.inf
    f[7, 2, 2] = np.nan
    batch = agv_inverse_dynamics(params, m, b_ddot, f)
    with np.errstate(invalid='ignore'):
        general = agv_inverse_dynamics_newton_euler(params, m, b_ddot, f)
    nan = np.zeros(shape, dtype=bool)
    nan[3, 1] = nan[5, 0] = nan[7, 2] = True
    np.testing.assert_array_equal(np.isnan(batch.drive_torque), nan)
    np.testing.assert_array_equal(np.isnan(general.drive_torque), nan)
    np.testing.assert_allclose(batch.drive_torque[~nan], general.drive_torque[~nan],
                               rtol=1e-12, atol=1e-15)
    for k in range(shape[0]):
        one = agv_inverse_dynamics(params, m[k], b_ddot[k], f[k])
        np.testing.assert_array_equal(one.drive_torque, batch.drive_torque[k])
        np.testing.assert_array_equal(one.steer_torque, batch.steer_torque[k])
        scalar = agv_inverse_dynamics(params, m[k, 2], b_ddot[k, 2], f[k, 2])
        assert np.shape(scalar.drive_torque) == ()
        np.testing.assert_array_equal(scalar.drive_torque, batch.drive_torque[k, 2])
    # a leg force broadcast over the samples
    tau = agv_inverse_dynamics(params, m, b_ddot, f[0, 0])
    np.testing.assert_array_equal(
        tau.drive_torque, agv_inverse_dynamics(params, m, b_ddot,
                                               np.broadcast_to(f[0, 0], f.shape)).drive_torque)
