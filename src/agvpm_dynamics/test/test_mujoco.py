"""Leg forces against an independent simulator: MuJoCo (test-only dependency).

For each layout the mechanism is built in MJCF:

* the platform is a free body with the platform mass and inertia, under gravity;
* each AGV is a body on two slide joints (x, y), heavy (1e4 kg) and driven along the platform
  IK trajectory: before every step its position and velocity are set to ``b``, ``b_dot`` and
  a force ``M b_ddot`` is applied, so it follows the IK exactly and the legs barely disturb
  its acceleration (F / M ~ 3e-4 m/s^2 within a step);
* each leg is a body of 1e-5 kg (gravity compensated) on a hinge joint at the revolute end:
  on its AGV for ``ball_top`` (axis ``x_leg``, fixed in world), on the platform for
  ``ball_bottom`` (axis ``x_leg`` fixed in the platform frame);
* the ball end closes the loop with a ``connect`` equality constraint (leg end to platform
  site, or leg end to AGV site), stiff (solref 2 dt, solimp 0.9999).

The platform itself is not driven: its pose is what the closed chain gives. After a settling
phase at the start pose, the run records (a) the platform pose MuJoCo produces against the
commanded one, and (b) the ball-joint constraint force (``efc_force`` of the connect
equality; it acts on the leg end, its negative on the other body) and the revolute-joint
force and moment (``cfrc_int`` of the leg body, the moment shifted to the joint centre)
against ``platform_inverse_dynamics``.

Numbers recorded (5 kHz, dt = 2e-4 s, both paper maneuvers; largest error over all 20001
samples; force error (ball and revolute joint) relative to the largest ball-force component,
moment error (revolute joint) relative to that times the leg length):

===========  ========  =========  =========  =========  ==========
layout       maneuver  pose [m]   pose [rad] force [%]  moment [%]
===========  ========  =========  =========  =========  ==========
ball_top     1         2.5e-6     8.7e-6     0.023      0.018
ball_top     2         2.7e-6     9.3e-6     0.0038     0.0016
ball_bottom  1         2.5e-6     7.0e-6     0.069      0.017
ball_bottom  2         2.5e-6     6.0e-8     0.0038     0.0012
===========  ========  =========  =========  =========  ==========

The pose error is the static sag of the soft constraints; the force error is mostly the leg
inertia and the first-order (Euler) integration. For contrast, eq 28 as printed (no revolute
moment at the platform) misses MuJoCo's ball_bottom forces in maneuver 1 by 43 %.

MuJoCo cannot make a body massless, so the legs carry 1e-5 kg and 1e-9 kg m^2 (their
inertial forces are below 1e-4 N); everything else of the model is represented exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

from agvpm_dynamics import PlatformParams, platform_inverse_dynamics
from agvpm_kinematics import (
    Mechanism,
    matrix_to_quat,
    paper_maneuver_1,
    paper_maneuver_2,
    platform_ik,
)

mujoco = pytest.importorskip(
    'mujoco', reason='MuJoCo (the independent simulator of this test) is not installed')

RATE_HZ = 5000.0
AGV_MASS = 1.0e4
LEG_MASS = 1.0e-5
SETTLE_STEPS = 500

def _num(values) -> str:
    return ' '.join(f'{v:.17g}' for v in np.ravel(values))


def _wxyz(R: np.ndarray) -> np.ndarray:
    x, y, z, w = matrix_to_quat(R)
    return np.array([w, x, y, z])


def build_model(mech, params, ik0, q0, R0, dt):
    """MJCF of the mechanism at its start pose (qpos0 satisfies all loop constraints)."""
    inertia = params.inertia
    solver = f'solref="{2 * dt:.17g} 1" solimp="0.9999 0.9999 0.001 0.5 2"'
    leg_inertial = f'mass="{LEG_MASS}" diaginertia="{_num([LEG_MASS * 1e-4] * 3)}"'
    platform_children, bodies, equality = [], [], []
    for i in range(3):
        b0, r0, x = ik0.b[i], ik0.r[i], ik0.x_leg[i]
        slides = (f'<joint name="ax{i}" type="slide" axis="1 0 0"/>'
                  f'<joint name="ay{i}" type="slide" axis="0 1 0"/>'
                  f'<inertial pos="0 0 0" mass="{AGV_MASS}" diaginertia="1 1 1"/>')
        if mech.layout == 'ball_top':
            # Revolute on the AGV (axis fixed in world), ball at the platform.
            platform_children.append(
                f'<site name="ball{i}" pos="{_num(mech.attach_platform[i])}"/>')
            bodies.append(
                f'<body name="agv{i}" pos="{_num(b0)}">{slides}'
                f'<body name="leg{i}" gravcomp="1">'
                f'<joint name="hinge{i}" type="hinge" axis="{_num(x)}" pos="0 0 0"/>'
                f'<inertial pos="{_num(r0 / 2)}" {leg_inertial}/>'
                f'<site name="end{i}" pos="{_num(r0)}"/></body></body>')
        else:
            # Revolute on the platform (axis fixed in the platform frame), ball on the AGV.
            x_p, r_p = R0.T @ x, R0.T @ r0
            platform_children.append(
                f'<body name="leg{i}" pos="{_num(mech.attach_platform[i])}" gravcomp="1">'
                f'<joint name="hinge{i}" type="hinge" axis="{_num(x_p)}" pos="0 0 0"/>'
                f'<inertial pos="{_num(-r_p / 2)}" {leg_inertial}/>'
                f'<site name="end{i}" pos="{_num(-r_p)}"/></body>')
            bodies.append(f'<body name="agv{i}" pos="{_num(b0)}">{slides}'
                          f'<site name="ball{i}" pos="0 0 0"/></body>')
        equality.append(f'<connect site1="end{i}" site2="ball{i}" {solver}/>')
    xml = f"""<mujoco>
      <option timestep="{dt:.17g}" gravity="{_num(params.gravity)}" integrator="Euler"
              solver="Newton" tolerance="1e-14" iterations="500">
        <flag contact="disable"/>
      </option>
      <worldbody>
        <body name="platform" pos="{_num(q0)}" quat="{_num(_wxyz(R0))}">
          <freejoint name="free"/>
          <inertial pos="0 0 0" mass="{params.mass:.17g}" fullinertia="{_num(
              [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2],
               inertia[1, 2]])}"/>
          {''.join(platform_children)}
        </body>
        {''.join(bodies)}
      </worldbody>
      <equality>{''.join(equality)}</equality>
    </mujoco>"""
    return mujoco.MjModel.from_xml_string(xml)


def simulate(mech, params, traj):
    """Run MuJoCo along traj; return platform pose, joint loads and ours.

    The joint loads are the force of each leg on the body at its ball end, and the force and
    moment (about the joint centre) of each leg on the body at its revolute end, world.
    """
    ik = platform_ik(mech, traj.q, traj.R, traj.q_dot, traj.omega, traj.q_ddot,
                     traj.omega_dot)
    ours = platform_inverse_dynamics(mech, params, ik, traj.R, traj.omega, traj.omega_dot,
                                     traj.q_ddot)
    ik0 = platform_ik(mech, traj.q[0], traj.R[0])
    dt = float(traj.t[1] - traj.t[0])
    model = build_model(mech, params, ik0, traj.q[0], traj.R[0], dt)
    data = mujoco.MjData(model)
    dofs = np.array([[model.jnt_dofadr[model.joint(f'a{c}{i}').id] for c in 'xy']
                     for i in range(3)])
    qadr = np.array([[model.jnt_qposadr[model.joint(f'a{c}{i}').id] for c in 'xy']
                     for i in range(3)])
    legs = [model.body(f'leg{i}').id for i in range(3)]
    roots = [model.body_rootid[b] for b in legs]
    eq_rows = None
    n = len(traj.t)
    pos, quat = np.zeros((n, 3)), np.zeros((n, 4))
    ball_force, revolute_moment = np.zeros((n, 3, 3)), np.zeros((n, 3, 3))
    revolute_force = np.zeros((n, 3, 3))

    def drive(k: int) -> None:
        data.qpos[qadr] = (ik.b[k] - ik0.b)[:, :2]
        data.qvel[dofs] = ik.b_dot[k][:, :2]
        data.qfrc_applied[dofs] = AGV_MASS * ik.b_ddot[k][:, :2]

    for _ in range(SETTLE_STEPS):
        drive(0)
        mujoco.mj_step(model, data)
    for k in range(n):
        drive(k)
        pos[k], quat[k] = data.qpos[:3], data.qpos[3:7]
        mujoco.mj_forward(model, data)
        mujoco.mj_rnePostConstraint(model, data)
        if eq_rows is None:
            eq = data.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
            eq_rows = [np.nonzero(eq & (data.efc_id == i))[0] for i in range(3)]
        for i in range(3):
            # efc_force acts on site1 (the leg end); the ball body gets its negative.
            ball_force[k, i] = -data.efc_force[eq_rows[i]]
            # cfrc_int: wrench of the parent on the leg, about subtree_com of its root.
            torque, force = data.cfrc_int[legs[i], :3], data.cfrc_int[legs[i], 3:]
            arm = data.subtree_com[roots[i]] - data.xpos[legs[i]]
            revolute_moment[k, i] = -(torque + np.cross(arm, force))
            revolute_force[k, i] = -force
        mujoco.mj_step(model, data)
    return pos, quat, ball_force, revolute_force, revolute_moment, ours


def _angle_between(quat_wxyz: np.ndarray, R: np.ndarray) -> np.ndarray:
    cmd = np.array([_wxyz(r) for r in R])
    dot = np.abs(np.sum(cmd * quat_wxyz, axis=-1)) / np.linalg.norm(quat_wxyz, axis=-1)
    return 2.0 * np.arccos(np.clip(dot, -1.0, 1.0))


def _paper_eq28_forces(ik, params, traj):
    """Forces on the platform from eq 26-28 exactly as printed (lever p_abs for both)."""
    mech_top = Mechanism.default('ball_top')
    # Same solver, but told the leg loads the platform at p_abs only (ball_top lever).
    return platform_inverse_dynamics(mech_top, params, ik, traj.R, traj.omega,
                                     traj.omega_dot, traj.q_ddot).force_on_platform


@pytest.mark.parametrize('maneuver', [1, 2])
@pytest.mark.parametrize('layout', ['ball_top', 'ball_bottom'])
def test_leg_forces_match_mujoco(layout, maneuver):
    mech = Mechanism.default(layout)
    params = PlatformParams()
    make = paper_maneuver_1 if maneuver == 1 else paper_maneuver_2
    traj = make(mech, rate_hz=RATE_HZ)
    pos, quat, ball_force, revolute_force, revolute_moment, ours = simulate(mech, params,
                                                                            traj)

    pose_m = np.max(np.linalg.norm(pos - traj.q, axis=-1))
    pose_rad = np.max(_angle_between(quat, traj.R))
    ball_ours = ours.force_on_platform if layout == 'ball_top' else ours.force_on_agv
    revolute_ours = ours.moment_on_agv if layout == 'ball_top' else ours.moment_on_platform
    revolute_force_ours = ours.force_on_agv if layout == 'ball_top' else ours.force_on_platform
    force_scale = np.max(np.abs(ball_ours))
    moment_scale = force_scale * float(np.max(mech.leg_length))
    force_err = max(np.max(np.abs(ball_force - ball_ours)),
                    np.max(np.abs(revolute_force - revolute_force_ours))) / force_scale
    moment_err = np.max(np.abs(revolute_moment - revolute_ours)) / moment_scale
    print(f'\nMuJoCo {layout} maneuver {maneuver}: pose {pose_m:.2e} m {pose_rad:.2e} rad, '
          f'force {100 * force_err:.4f} % of {force_scale:.3f} N, '
          f'moment {100 * moment_err:.4f} % of {moment_scale:.3f} N m')
    assert pose_m < 1e-5
    assert pose_rad < 1e-4
    assert force_err < 0.01
    assert moment_err < 0.01
    # The check discriminates: under the translation of maneuver 1 the legs of ball_bottom
    # bend (transverse forces), and eq 28 as printed (no revolute moment at the platform)
    # misses MuJoCo by far more than the tolerance.
    if layout == 'ball_bottom' and maneuver == 1:
        ik = platform_ik(mech, traj.q, traj.R, traj.q_dot, traj.omega, traj.q_ddot,
                         traj.omega_dot)
        printed = -_paper_eq28_forces(ik, params, traj)
        printed_err = np.max(np.abs(ball_force - printed)) / force_scale
        print(f'eq 28 as printed: {100 * printed_err:.1f} % of {force_scale:.3f} N')
        assert printed_err > 0.1
