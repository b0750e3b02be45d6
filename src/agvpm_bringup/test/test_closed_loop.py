"""The closed loop: command interpolation and the realised pose from three odometries.

The realised pose is checked against the pose the AGV points were made from (their inverse
kinematics), the wrong-assembly-mode case against a wrong mode found here by the forward
kinematics itself.
"""

from __future__ import annotations

import numpy as np
import pytest

from agvpm_bringup.closed_loop import CommandHistory, Odometry, PoseTracker
from agvpm_kinematics import (Mechanism, forward_kinematics, matrix_to_rotvec,
                              paper_maneuver_1, paper_maneuver_2, platform_ik, rotvec_to_matrix)
from agvpm_kinematics.rotation import matrix_to_quat

NS = 1_000_000_000


def _history(traj, t0_ns: int = 0) -> CommandHistory:
    hist = CommandHistory(keep=len(traj.t) + 1)
    for t, q, R in zip(traj.t, traj.q, traj.R, strict=True):
        hist.append(t0_ns + int(round(t * NS)), (*q, *matrix_to_quat(R)))
    return hist


def _odoms(mech: Mechanism, traj, k: int, offsets_s=(0.0, 0.0, 0.0)) -> list[Odometry]:
    """The three odometries of sample k, AGV i reporting offsets_s[i] earlier (its point and
    velocity at that time, from the IK of the interpolated trajectory)."""
    out = []
    for i, dt in enumerate(offsets_s):
        t = traj.t[k] - dt
        j = int(np.searchsorted(traj.t, t))
        ik = platform_ik(mech, traj.q[j], traj.R[j], traj.q_dot[j], traj.omega[j])
        out.append(Odometry(int(round(traj.t[j] * NS)), ik.b[i], ik.b_dot[i]))
    return out


def _rot_err(Ra, Rb) -> float:
    return float(np.linalg.norm(matrix_to_rotvec(Ra @ Rb.T)))


def test_history_interpolates_and_refuses() -> None:
    hist = CommandHistory(keep=2, hold_s=1.0)
    R1 = rotvec_to_matrix(np.array([0.0, 0.0, 0.4]))
    assert hist.at(0) is None
    assert hist.append(1 * NS, (0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 1.0))
    assert not hist.append(1 * NS, (9.0, 9.0, 9.0, 0.0, 0.0, 0.0, 1.0))   # stamp repeated
    assert hist.append(2 * NS, (1.0, -2.0, 0.2, *matrix_to_quat(R1)))
    q, R = hist.at(int(1.25 * NS))
    np.testing.assert_allclose(q, [0.25, -0.5, 0.125], atol=1e-15)
    np.testing.assert_allclose(matrix_to_rotvec(R), [0.0, 0.0, 0.1], atol=1e-15)
    assert hist.at(int(0.5 * NS)) is None                  # before the stream
    assert hist.at(int(2.5 * NS))[0][0] == 1.0             # newest, within hold_s
    assert hist.at(int(3.5 * NS)) is None                  # newest, too old
    hist.append(3 * NS, (np.nan, 0.0, 0.1, 0.0, 0.0, 0.0, 1.0))
    assert hist.at(int(2.5 * NS)) is None                  # next to an invalid command
    assert hist.newest_valid()[0][0] == 1.0
    hist.append(4 * NS, (0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0))   # zero quaternion: invalid
    assert len(hist) == 2 and hist.stamps == [3 * NS, 4 * NS]   # trimmed to keep
    assert hist.newest_valid() is None


@pytest.mark.parametrize('layout', ['ball_top', 'ball_bottom'])
@pytest.mark.parametrize('maneuver', [paper_maneuver_1, paper_maneuver_2])
def test_realized_pose_tracks_the_maneuver(layout, maneuver) -> None:
    mech = Mechanism.default(layout)
    traj = maneuver(mech, rate_hz=200.0)
    hist, tracker = _history(traj), PoseTracker(mech)
    worst_q = worst_r = 0.0
    for k in range(10, len(traj.t), 3):
        # the three drivers' odometries from instants up to 15 ms apart
        got = tracker.update(_odoms(mech, traj, k, (0.0, 0.005, 0.015)), hist)
        assert got is not None and got.seed == 'command'
        assert got.stamp_ns == int(round(traj.t[k] * NS))
        assert got.command is not None and np.array_equal(got.command[0],
                                                          hist.at(got.stamp_ns)[0])
        worst_q = max(worst_q, float(np.linalg.norm(got.q - traj.q[k])))
        worst_r = max(worst_r, _rot_err(got.R, traj.R[k]))
    # the extrapolation over 15 ms with the AGV velocity: second-order error only
    assert worst_q < 2e-3 and worst_r < 5e-3
    assert worst_q > 0.0        # (the extrapolation is not exact: the test sees it)
    # from simultaneous odometries the pose is exact
    k = len(traj.t) // 2
    got = tracker.update(_odoms(mech, traj, k), hist)
    assert np.linalg.norm(got.q - traj.q[k]) < 1e-10 and _rot_err(got.R, traj.R[k]) < 1e-10


def _wrong_mode(mech: Mechanism, b, q, R):
    """A solution of the forward kinematics for the AGV points b other than (q, R) that the
    IK maps back to b (found by Newton from seeded far-off starts)."""
    rng = np.random.default_rng(7)
    n = 400
    fk = forward_kinematics(mech, b, q + rng.uniform(-0.3, 0.3, (n, 3)),
                            rotvec_to_matrix(rng.normal(size=(n, 3)) * 0.8))
    back = platform_ik(mech, fk.q, fk.R).b
    on_branch = np.all(np.abs(back - b) < 1e-9, axis=(-1, -2))
    far = np.linalg.norm(fk.q - q, axis=-1) > 0.01
    pick = np.flatnonzero(fk.converged & on_branch & far)
    assert pick.size > 0
    return fk.q[pick[0]], fk.R[pick[0]]


@pytest.mark.parametrize('layout', ['ball_top', 'ball_bottom'])
def test_a_wrong_assembly_mode_does_not_stick(layout) -> None:
    """After a bad tick the previous solution can be another assembly mode of the same AGV
    points; the command at the odometry time brings the tracker back at once."""
    mech = Mechanism.default(layout)
    traj = paper_maneuver_1(mech, rate_hz=200.0)
    hist, tracker = _history(traj), PoseTracker(mech)
    k = 300
    odoms = _odoms(mech, traj, k)
    b = np.array([o.position for o in odoms])
    q_wrong, R_wrong = _wrong_mode(mech, b, traj.q[k], traj.R[k])
    # what seeding from the previous solution alone gives: the wrong mode, again and again
    stuck = forward_kinematics(mech, b, q_wrong, R_wrong)
    assert bool(stuck.converged) and np.linalg.norm(stuck.q - traj.q[k]) > 0.01
    tracker.previous = (q_wrong, R_wrong)
    got = tracker.update(odoms, hist)
    assert got is not None and got.seed == 'command'
    assert np.linalg.norm(got.q - traj.q[k]) < 1e-10 and _rot_err(got.R, traj.R[k]) < 1e-10
    # without a command at that time the previous solution is the start, and says so
    got = tracker.update(odoms, CommandHistory())
    assert got is not None and got.seed == 'previous' and got.command is None


def test_odometries_far_apart_give_no_pose() -> None:
    mech = Mechanism.default('ball_top')
    traj = paper_maneuver_1(mech, rate_hz=200.0)
    hist, tracker = _history(traj), PoseTracker(mech, max_spread_s=0.2)
    # at rest (t = 0.5 s) a stale odometry would still give the right pose, but it is what a
    # dead driver leaves behind for good: no pose from it
    k = 100
    assert tracker.update(_odoms(mech, traj, k, (0.0, 0.0, 0.25)), hist) is None
    assert tracker.update(_odoms(mech, traj, k, (0.0, 0.19, 0.0)), hist) is not None
    k = 300                                   # mid-move: 0.25 s of extrapolation is far off
    assert tracker.update(_odoms(mech, traj, k, (0.25, 0.0, 0.0)), hist) is None
    with pytest.raises(ValueError):
        PoseTracker(mech, max_spread_s=0.0)


def test_seeds_and_refusals() -> None:
    mech = Mechanism.default('ball_top')
    traj = paper_maneuver_1(mech, rate_hz=200.0)
    tracker = PoseTracker(mech)
    odoms = _odoms(mech, traj, 0)
    # nothing to start from: no pose
    assert tracker.update(odoms, CommandHistory()) is None
    # odometry from before the first command: the newest command is the start
    later = CommandHistory()
    later.append(odoms[0].stamp_ns + NS, (*traj.q[0], *matrix_to_quat(traj.R[0])))
    got = tracker.update(odoms, later)
    assert got is not None and got.seed == 'newest command'
    assert np.linalg.norm(got.q - traj.q[0]) < 1e-10
    # AGV points no pose of the platform reaches (legs too short for them): no pose
    far = [Odometry(o.stamp_ns, o.position * 5.0, o.velocity) for o in odoms]
    assert PoseTracker(mech).update(far, _history(traj)) is None
    # a converged solution off the IK's branch (the platform mirrored below the floor) is
    # refused: the seed is that mirror image, and the command is missing
    q_m = traj.q[0] * np.array([1.0, 1.0, -1.0])
    R_m = np.diag([1.0, -1.0, -1.0]) @ traj.R[0]             # a proper rotation, upside down
    mirror = forward_kinematics(mech, np.array([o.position for o in odoms]), q_m, R_m)
    assert bool(mirror.converged) and mirror.q[2] < 0.0
    alone = PoseTracker(mech)
    alone.previous = (np.asarray(mirror.q), np.asarray(mirror.R))
    assert alone.update(odoms, CommandHistory()) is None


def test_interpolated_rotation_is_the_geodesic() -> None:
    """slerp of the quaternions equals exp(s log(R1 R0^T)) R0, also for quaternions of
    opposite sign (the same rotation) and for nearly equal rotations."""
    rng = np.random.default_rng(3)
    worst = 0.0
    for k in range(300):
        R0 = rotvec_to_matrix(rng.normal(size=3))
        step = rng.normal(size=3)
        step *= (1e-4 if k % 3 == 0 else rng.uniform(0.0, 3.0)) / np.linalg.norm(step)
        R1 = rotvec_to_matrix(step) @ R0
        quat1 = matrix_to_quat(R1) * (-1.0 if k % 2 else 1.0)
        hist = CommandHistory()
        hist.append(0, (0.0, 0.0, 0.1, *matrix_to_quat(R0)))
        hist.append(NS, (1.0, 0.0, 0.1, *quat1))
        t_ns = int(rng.uniform() * NS)
        s = t_ns / NS
        q, R = hist.at(t_ns)
        want = rotvec_to_matrix(s * matrix_to_rotvec(R1 @ R0.T)) @ R0
        worst = max(worst, _rot_err(R, want))
        assert abs(q[0] - s) < 1e-9
    assert worst < 1e-12, worst
