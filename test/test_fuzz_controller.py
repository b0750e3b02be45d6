"""Fuzz of the running controller: 10,500 seeded commands, valid motion mixed with garbage.

The launcher starts the real controller and the recorder (``--only controller,recorder``:
the drivers' simulation is not needed to judge what the controller publishes, and the two
shared cores go to the controller). The test sends, paced by the controller's own status
(at most ``WINDOW`` commands unanswered), a random chain of cycloidal moves (translation,
yaw and tilt, within the workspace) sampled at the send time and stamped with the ROS time,
and in place of three commands in ten a bad one: NaN or infinite fields, huge values, zero and
non-unit quaternions, unreachable heights, a leg angle below the minimum, AGV speeds beyond
the limit, position jumps, repeated, backward, future and gap stamps. Commands go back to
back (bursts, as fast as the controller answers) with stretches at a steady 250 Hz; now and
then a gap (a command timeout), a stop or a resume.

From the recording it proves: the controller never died; every command got its status
(commands_received counts all of them); every refusal has a code and a reason, and each
invalid command was refused with its own code; no command that had to be refused was
executed; no published value on any topic is non-finite; the AGV setpoints keep the
setpoint limits throughout (test_rejections.step_ratios).
"""

from __future__ import annotations

import collections
import math
import time

import numpy as np
import pytest

from agvpm_testing import stamp_ns
from test_rejections import AGVS, Suite, assert_smooth, config, nonfinite, start_pose, step_ratios

pytestmark = pytest.mark.system

N_COMMANDS = 10_500
SEED = 20261213
WINDOW = 40  # commands sent and not yet answered by a status
P_BAD = 0.3

#: kinds refused by validation in any mode, and their codes
INVALID = {'nan': 'non_finite', 'inf': 'non_finite', 'huge': 'out_of_range',
           'zero_quat': 'bad_quaternion', 'skew_quat': 'bad_quaternion',
           'repeat': 'stamp_not_increasing', 'back': 'stamp_not_increasing',
           'future': 'stamp_in_future'}
#: kinds refused by the chain whenever the base would execute them (skipped while braking,
#: stopped or holding an older time), and their codes
INFEASIBLE = {'high': 'unreachable', 'big_z': 'unreachable', 'low': 'leg_angle_limit',
              'fast': 'agv_speed_limit'}
STAMP_CODES = ('stamp_not_increasing', 'stamp_gap')
#: kinds that may or may not be executable (the base must stay smooth either way)
OTHER = ('jump', 'soon')
KINDS = (*INVALID, *INFEASIBLE, *OTHER)


class Stream:
    """A random chain of cycloidal moves from rest to rest, evaluated at any time."""

    def __init__(self, rng: np.random.Generator, q0: np.ndarray, R0: np.ndarray) -> None:
        self.rng = rng
        self.moves: list[tuple[float, float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self.end = 0.0
        self.q, self.R = q0, R0

    def _extend(self, t: float) -> None:
        from agvpm_kinematics.rotation import rotvec_to_matrix
        while self.end <= t:
            rng = self.rng
            start = self.end + rng.uniform(0.0, 0.4)
            duration = rng.uniform(0.8, 2.0)
            dxy = rng.normal(size=2)
            dxy *= rng.uniform(0.0, 0.35) / np.linalg.norm(dxy)
            z = np.clip(self.q[2] + rng.uniform(-0.008, 0.008), 0.147, 0.165)
            dq = np.array([dxy[0], dxy[1], z - self.q[2]])
            rotvec = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03),
                               rng.uniform(-0.35, 0.35)])
            # keep the tilt small: undo it when it grows
            tilt = self.R[:2, 2]
            rotvec[0] += float(tilt[1]) * 0.8
            rotvec[1] -= float(tilt[0]) * 0.8
            self.moves.append((start, start + duration, self.q, self.R, dq, rotvec))
            self.q, self.R = self.q + dq, rotvec_to_matrix(rotvec) @ self.R
            self.end = start + duration

    def sample(self, t: float):  # type: ignore[no-untyped-def]
        from agvpm_bringup.governor import PlatformMotion
        from agvpm_kinematics.maneuvers import segment
        self._extend(t)
        t0, t1, q0, R0, dq, rotvec = next(
            (m for m in reversed(self.moves) if m[0] <= t), self.moves[0])
        tr = segment(np.array([t]), t0, t1, q0, R0, dq, rotvec)
        return PlatformMotion(t, tr.q[0], tr.R[0], tr.q_dot[0], tr.omega[0], tr.q_ddot[0],
                              tr.omega_dot[0], tr.q_dddot[0], tr.omega_ddot[0])


def _garble(kind: str, msg, rng: np.random.Generator, previous_ns: int, cfg):  # type: ignore[no-untyped-def]
    from agvpm_bringup.conversions import ns_to_stamp
    from agvpm_kinematics.maneuvers import height_for_leg_angle
    vectors = [msg.twist.linear, msg.twist.angular, msg.accel.linear, msg.accel.angular,
               msg.pose.position]
    if kind in ('nan', 'inf', 'huge'):
        target = vectors[int(rng.integers(len(vectors)))]
        value = {'nan': math.nan, 'inf': -math.inf if rng.random() < 0.5 else math.inf,
                 'huge': 1e300 if rng.random() < 0.5 else -2e6}[kind]
        setattr(target, 'xyz'[int(rng.integers(3))], value)
    elif kind == 'zero_quat':
        msg.pose.orientation.x = msg.pose.orientation.y = 0.0
        msg.pose.orientation.z = msg.pose.orientation.w = 0.0
    elif kind == 'skew_quat':
        msg.pose.orientation.w *= 1.05
    elif kind == 'repeat':
        msg.header.stamp = ns_to_stamp(previous_ns)
    elif kind == 'back':
        msg.header.stamp = ns_to_stamp(previous_ns - int(rng.integers(1, 500)) * 1_000_000)
    elif kind == 'future':
        msg.header.stamp = ns_to_stamp(stamp_ns(msg.header.stamp) + 3600 * 10 ** 9)
    elif kind == 'soon':
        msg.header.stamp = ns_to_stamp(stamp_ns(msg.header.stamp) + 400_000_000)
    elif kind == 'high':
        msg.pose.position.z += 0.1
    elif kind == 'big_z':
        msg.pose.position.z = 1e4
    elif kind == 'low':
        msg.pose.position.z = height_for_leg_angle(cfg.chain.mechanism, math.radians(43.0))
    elif kind == 'fast':
        msg.twist.linear.x = 3.0
    elif kind == 'jump':
        msg.pose.position.x += 0.1
    return msg


def test_fuzz_controller(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from agvpm_bringup.conversions import motion_command
    rng = np.random.default_rng(SEED)
    cfg = config()
    suite = Suite(['/platform/status'], tmp_path / 'runs', only='controller,recorder')
    bench = suite.bench
    sent: list[tuple[str, int]] = []  # (kind, stamp) of command k + 1
    events = collections.Counter()
    try:
        stream = Stream(rng, *start_pose(cfg))
        t0_ns = bench.now_ns()
        last_ns = t0_ns
        # handshake: commands at rest until the controller answers one (those published
        # before the DDS match are lost: the first ``lost`` of them; its status comes once a
        # second before the first command too)
        def answered_one() -> bool:
            st = bench.last('/platform/status')
            return st is not None and st.commands_received > 0  # type: ignore[attr-defined]

        while not answered_one():
            last_ns = bench.now_ns()
            bench.pub.publish(motion_command(stream.sample(0.0), last_ns))
            sent.append(('valid', last_ns))
            assert len(sent) < 200, 'the controller does not answer:\n' + suite.log()[-3000:]
            bench.wait_for(answered_one, 0.2)
        time.sleep(0.3)
        lost = len(sent) - bench.last('/platform/status').commands_received  # type: ignore[union-attr]
        assert 0 <= lost < len(sent)
        del sent[:lost]
        paced = resume_in = 0
        started = time.monotonic()
        while len(sent) < N_COMMANDS:
            # flow control: at most WINDOW commands without their status
            def answered() -> bool:
                st = bench.last('/platform/status')
                return len(sent) - (st.commands_received if st else 0) < WINDOW  # type: ignore[attr-defined]
            assert bench.wait_for(answered, 30.0), ('the controller stopped answering:\n'
                                                    + suite.log()[-3000:])
            if resume_in > 0:
                resume_in -= 1
                if resume_in == 0:
                    assert bench.call('resume').success  # type: ignore[attr-defined]
                    events['resume'] += 1
            if paced > 0:  # a stretch at a steady rate
                paced -= 1
                time.sleep(0.004)
            else:  # back to back, as fast as the controller answers
                roll = rng.random()
                if roll < 0.003:
                    paced = int(rng.integers(20, 100))
                    events['paced'] += 1
                elif roll < 0.0042:
                    time.sleep(rng.uniform(0.3, 0.45))  # a command timeout
                    events['gap'] += 1
                elif roll < 0.0048 and resume_in == 0:
                    assert bench.call('stop').success  # type: ignore[attr-defined]
                    events['stop'] += 1
                    resume_in = int(rng.integers(50, 200))
                elif roll < 0.0051:
                    assert bench.call('resume').success  # type: ignore[attr-defined]
                    events['resume'] += 1
            now_ns = max(bench.now_ns(), last_ns + 1000)
            last_ns = now_ns
            msg = motion_command(stream.sample((now_ns - t0_ns) * 1e-9), now_ns)
            kind = 'valid' if rng.random() >= P_BAD else KINDS[int(rng.integers(len(KINDS)))]
            if kind != 'valid':
                previous = next((st for kd, st in reversed(sent) if kd == 'valid'),
                                now_ns - 10_000_000)
                msg = _garble(kind, msg, rng, previous, cfg)
            bench.pub.publish(msg)
            sent.append((kind, stamp_ns(msg.header.stamp)))
        assert bench.wait_for(lambda: getattr(bench.last('/platform/status'),
                                              'commands_received', 0) >= N_COMMANDS, 30.0)
        elapsed = time.monotonic() - started
        time.sleep(1.0)  # the last brake ends
        alive, log = suite.alive(), suite.log()
        recorded = suite.stop()
    finally:
        suite.close()
    assert alive, 'the controller died:\n' + log[-3000:]
    t_read = time.monotonic()

    # every refusal has its status, published at once (the others come at status_rate_hz):
    # between two statuses at most one command was refused, the last one they count
    statuses = sorted((m for _, m in recorded['/platform/status']),
                      key=lambda m: m.commands_received)  # type: ignore[attr-defined]
    refused: dict[int, object] = {}
    rejected = 0
    for m in statuses:
        delta = m.commands_rejected - rejected  # type: ignore[attr-defined]
        assert delta in (0, 1), (m.commands_received, delta)  # type: ignore[attr-defined]
        if delta:
            refused[m.commands_received] = m  # type: ignore[attr-defined]
        rejected = m.commands_rejected  # type: ignore[attr-defined]
    assert statuses[-1].commands_received == N_COMMANDS  # type: ignore[attr-defined]
    refusals = collections.Counter()
    executed_bad = []
    bad_stamps: set[int] = set()
    accepted_ns = -1  # stamp of the last command not refused (the stamp check's reference)
    for k, (kind, stamp) in enumerate(sent, start=1):
        delta = int(k in refused)
        if delta:
            st = refused[k]
            refusals[st.code] += 1  # type: ignore[attr-defined]
            assert st.state == st.REJECTED and st.code and st.reason, (k, st)  # type: ignore[attr-defined]
        if kind in ('repeat', 'back') and stamp > accepted_ns:
            kind = 'valid'  # it repeated a refused command's stamp: a fresh stamp
        if kind in INVALID or kind in INFEASIBLE:
            bad_stamps.add(stamp)
        if not delta:
            accepted_ns = stamp
        if kind in INVALID:
            assert delta == 1 and st.code == INVALID[kind], (k, kind, st.code, st.reason)  # type: ignore[attr-defined]
        if kind in INFEASIBLE and delta:
            # refused for what it is, or already by a stamp check (after an early stamp)
            assert st.code in (INFEASIBLE[kind], *STAMP_CODES), (k, kind, st.code, st.reason)  # type: ignore[attr-defined]
    # no command that had to be refused was executed (no setpoint carries its stamp)
    bad_stamps -= {s for kind, s in sent if kind == 'valid' or kind in OTHER}
    for i in AGVS:
        executed_bad += [stamp_ns(m.header.stamp) for _, m in recorded[f'/agv{i}/setpoint']
                         if stamp_ns(m.header.stamp) in bad_stamps]
    assert not executed_bad, executed_bad[:5]

    t_checks = time.monotonic()
    # nothing non-finite anywhere
    bad = nonfinite(recorded)
    assert not bad, bad
    t_finite = time.monotonic()

    # the setpoints keep the limits throughout
    worst: dict[str, float] = {}
    setpoints = 0
    for i in AGVS:
        sps = [m for _, m in recorded[f'/agv{i}/setpoint']]
        setpoints += len(sps)
        ratios = step_ratios(sps, cfg)
        assert_smooth(ratios, f'fuzz, agv{i}')
        for key, value in ratios.items():
            worst[key] = max(worst.get(key, 0.0), value)
    kinds = collections.Counter(kind for kind, _ in sent)
    messages = sum(len(v) for v in recorded.values())
    print(f'\nfuzz: {len(sent)} commands in {elapsed:.1f} s ({len(sent) / elapsed:.0f}/s), '
          f'{dict(kinds)}; events {dict(events)}; refusals {dict(refusals)}; '
          f'{setpoints} setpoints, {messages} messages checked finite; worst setpoint step / '
          f'limit: ' + ', '.join(f'{k} {v:.3f}' for k, v in worst.items() if k != 'presteer')
          + f'; largest presteer {worst.get("presteer", 0.0):.3f} rad; times: statuses '
          f'{t_checks - t_read:.1f} s, finite {t_finite - t_checks:.1f} s, steps '
          f'{time.monotonic() - t_finite:.1f} s')
