"""Soft stop and resume through the running suite.

``/platform/stop`` (std_srvs/Trigger) at the top speed of a long move brings the AGVs to
rest at the soft-stop deceleration (the closed-form S-curve time and distance), commands
sent meanwhile are ignored with ``stop_requested``; ``/platform/resume`` while the stream
still moves blends back into it: the setpoints stay within the setpoint limits (no velocity
or acceleration step), the blend ends in TRACK, and the realised pose (the observer's
forward kinematics of the AGVs' odometry) converges onto the command without a velocity
step. After a command timeout the stream, when it comes back, is blended into the same way
without a service call.
"""

from __future__ import annotations

import math
import os
import threading
import time

import numpy as np
import pytest

from agvpm_testing import stamp_ns
from test_rejections import (AGVS, Bench, Suite, assert_smooth, commands, config, held_pose,
                             move, nonfinite, s_curve, start_pose, step_ratios, window)

pytestmark = pytest.mark.system

TOP = 0.6  # m/s, top speed of the move (at its middle)
DURATION = 6.0  # s, the move: 1.8 m along x, cycloidal
REST = 0.3  # s at rest before it


def _play_async(bench: Bench, msgs: list, start: float, times: np.ndarray,  # type: ignore[type-arg]
                pause: tuple[int, float] | None = None,
                sent: list[float] | None = None) -> threading.Thread:
    """Publish msgs[k] at start + times[k] in a thread (``pause``: (k, s) -- before k, s
    seconds of silence, however late the thread runs; the schedule then resumes from there
    and the stamps go on). ``sent`` gets the monotonic time after each publish [s]."""
    def run() -> None:
        shift = 0.0
        for k, (msg, t) in enumerate(zip(msgs, times, strict=True)):
            if pause is not None and k == pause[0]:
                time.sleep(pause[1])
                shift = time.monotonic() - start - float(t)
            delay = start + float(t) + shift - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            bench.pub.publish(msg)
            if sent is not None:
                sent.append(time.monotonic())
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def _publisher_stall(sent: list[float], pause_at: int) -> float:
    """The longest time between two publishes of the test's own stream, but for the planned
    silence before sample ``pause_at`` [s]: a stall of the test process, not the suite."""
    gaps = np.diff(np.asarray(sent))
    if 0 < pause_at <= len(gaps):
        gaps = np.delete(gaps, pause_at - 1)
    return float(gaps.max(initial=0.0))


def _gap_timeout(statuses: list, good_stamp: int) -> int | None:  # type: ignore[type-arg]
    """Index of the command timeout of the silence after the command stamped ``good_stamp``
    [ns] (its last command stamp is that one). A status of the hold before the stream,
    still ``command_timeout`` from the episode before, is not that timeout."""
    return next((j for j, (_, c, _, _, s) in enumerate(statuses)
                 if c == 'command_timeout' and s >= good_stamp * 1e-9 - 1e-6), None)


def _after_gap(statuses: list, good_stamp: int) -> list[str]:  # type: ignore[type-arg]
    """The status codes from :func:`_gap_timeout` on, without the stale commands (the
    stream comes back on its own clock, 1.5 s late: its samples stamped before the end of
    the brake, the base's clock, are skipped as stale, then it is blended into)."""
    at = _gap_timeout(statuses, good_stamp)
    if at is None:
        return []
    return [c for _, c, _, _, _ in statuses[at:] if c != 'stale_command']


def _status_times(bench: Bench, since: float) -> list[tuple[float, str, int, str, float]]:
    """(receive time, code, state, reason, last command stamp [s]) at each change of the
    live status after ``since``."""
    out: list[tuple[float, str, int, str, float]] = []
    for t, m in bench.received('/platform/status', since):
        if not out or out[-1][1:3] != (m.code, m.state):  # type: ignore[attr-defined]
            out.append((t, m.code, m.state, m.reason,  # type: ignore[attr-defined]
                        stamp_ns(m.last_command_stamp) * 1e-9))  # type: ignore[attr-defined]
    return out


def _settled(bench: Bench) -> bool:
    """Every AGV's odometry slower than 2 mm/s."""
    odom = [bench.last(f'/agv{i}/odom') for i in AGVS]
    return all(o is not None and math.hypot(o.twist.twist.linear.x,  # type: ignore[attr-defined]
                                            o.twist.twist.linear.y) < 2e-3 for o in odom)


def _tracking(bench: Bench) -> bool:
    st = bench.last('/platform/status')
    return st is not None and st.code in ('', 'command_timeout')  # type: ignore[attr-defined]


def _service_episode(bench: Bench, q0, R0, tracking) -> dict:  # type: ignore[no-untyped-def,type-arg]
    """Stop at the top speed, resume while the stream still moves at half of it."""
    traj = move(q0, R0, (TOP * DURATION / 2, 0.0, 0.0), DURATION, rest=REST, tail=5.0)
    ep: dict[str, object] = {'traj': traj}
    ep['stream_ns'] = bench.now_ns()
    msgs = commands(traj, ep['stream_ns'])
    ep['start_ns'] = bench.now_ns()
    t0 = time.monotonic()
    thread = _play_async(bench, msgs, t0, traj.t)
    k_stop = int(round((REST + DURATION / 2) * 100))
    time.sleep(max(0.0, t0 + float(traj.t[k_stop]) - time.monotonic()))
    ep['stop_wall'] = time.monotonic()
    ep['stop_reply'] = bench.call('stop')
    k_resume = int(round((REST + 0.75 * DURATION) * 100))  # stream at TOP / 2
    time.sleep(max(0.0, t0 + float(traj.t[k_resume]) - time.monotonic()))
    ep['resume_wall'] = time.monotonic()
    ep['resume_reply'] = bench.call('resume')
    thread.join()
    ep['tracked'] = bench.wait_for(lambda: tracking(bench), 10.0)
    bench.wait_for(lambda: _settled(bench), 5.0)  # the AGVs reach the last pose
    time.sleep(0.3)  # the observer follows
    ep['end_ns'] = bench.now_ns()
    ep['statuses'] = _status_times(bench, t0)
    return ep


def _timeout_episode(bench: Bench, q0, R0, tracking) -> dict:  # type: ignore[no-untyped-def,type-arg]
    """A silence of 1.5 s at the top speed (command timeout), then the stream again."""
    back = move(q0, R0, (-TOP * DURATION / 4, 0.0, 0.0), DURATION / 2, rest=REST, tail=3.5)
    ep: dict[str, object] = {'traj': back}
    ep['stream_ns'] = bench.now_ns()
    msgs = commands(back, ep['stream_ns'])
    ep['start_ns'] = bench.now_ns()
    t0 = time.monotonic()
    k_gap = int(round((REST + DURATION / 4) * 100)) + 1
    ep['good_stamp'] = stamp_ns(msgs[k_gap - 1].header.stamp)
    sent: list[float] = []
    thread = _play_async(bench, msgs, t0, back.t, pause=(k_gap, 1.5), sent=sent)
    thread.join()
    ep['publisher_stall'] = _publisher_stall(sent, k_gap)
    ep['tracked'] = bench.wait_for(lambda: tracking(bench), 10.0)
    bench.wait_for(lambda: _settled(bench), 5.0)
    time.sleep(0.3)
    ep['end_ns'] = bench.now_ns()
    ep['statuses'] = _status_times(bench, t0)
    return ep


@pytest.fixture(scope='module')
def runs(tmp_path_factory):  # type: ignore[no-untyped-def]
    cfg = config()
    suite = Suite(['/platform/status'] + [f'/agv{i}/{t}' for i in AGVS
                                          for t in ('setpoint', 'odom')],
                  tmp_path_factory.mktemp('runs'))
    bench = suite.bench
    out: dict[str, dict] = {}  # type: ignore[type-arg]
    try:
        q0, R0 = start_pose(cfg)
        tracking = _tracking
        for attempt in (1, 2):
            out['service'] = _service_episode(bench, q0, R0, tracking)
            out['service']['attempt'] = attempt
            codes = [c for _, c, _, _, _ in out['service']['statuses']]
            stop = codes.index('stop_requested') if 'stop_requested' in codes else -1
            # the stop must land while the base tracks the stream: not braking on a timeout,
            # and not still blending into a stream whose start the controller missed (heard
            # first when already moving, it blends in from rest, and the blend, catching up,
            # runs faster than the stream: the brake then starts from the blend, not from
            # the command)
            if stop > 0 and 'command_timeout' not in codes[:stop] and \
                    codes[stop - 1] != 'blending' and \
                    codes[stop:][:4] == ['stop_requested', 'resume_requested', 'blending', '']:
                break  # else a load spike (a stall of the test's publisher): once more
            bench.wait_for(lambda: _settled(bench), 10.0)
            q0, R0 = held_pose(bench, cfg, q0, R0)
        q0, R0 = held_pose(bench, cfg, q0, R0)
        stalls = []
        for attempt in (1, 2, 3):
            out['timeout'] = _timeout_episode(bench, q0, R0, tracking)
            out['timeout']['attempt'] = attempt
            good = out['timeout']['good_stamp']
            sps = [m for _, m in bench.received('/agv1/setpoint')]
            at = next((m for m in sps if stamp_ns(m.header.stamp) == good), None)  # type: ignore[attr-defined]
            after = next((m for m in sps if stamp_ns(m.header.stamp) > good), None)  # type: ignore[attr-defined]
            # tracking the stream at the gap: the setpoint is the command's own (a blend's
            # would differ), at the top speed
            k_good = int(round((REST + DURATION / 4) * 100))
            commanded = float(np.linalg.norm(out['timeout']['traj'].q_dot[k_good]))
            speed_at = (math.nan if at is None
                        else abs(at.drive_rate) * cfg.chain.agv.wheel_radius)  # type: ignore[attr-defined]
            tracked_at_gap = abs(speed_at - commanded) < 1e-9 and abs(commanded - TOP) < 0.01
            stalls.append(out['timeout']['publisher_stall'])
            out['timeout']['stalls'] = stalls
            # one timeout, then blend and track: a second timeout in the blend means the
            # stream paused again for longer than the timeout (a stall of the test's
            # publisher under load, or of the suite: the attempt's stall says which)
            if tracked_at_gap and after is not None and after.mode == after.MODE_STOP and \
                    out['timeout']['tracked'] and \
                    _after_gap(out['timeout']['statuses'], good)[:3] == [
                        'command_timeout', 'blending', '']:
                break  # else a load spike (the controller lagged through the silence, ...)
            bench.wait_for(lambda: _settled(bench), 10.0)
            q0, R0 = held_pose(bench, cfg, q0, R0)
        alive, log = suite.alive(), suite.log()
        recorded = suite.stop()
        if os.environ.get('AGVPM_DEBUG_DUMP'):
            import pickle

            from agvpm_bringup.tools.rosutil import message_to_dict
            with open(os.environ['AGVPM_DEBUG_DUMP'], 'wb') as fh:
                pickle.dump({'out': {k: {kk: vv for kk, vv in v.items() if kk != 'traj'}
                                     for k, v in out.items()},
                             'rec': {t: [(n, message_to_dict(m)) for n, m in msgs]
                                     for t, msgs in recorded.items()
                                     if t in ('/platform/realized', '/platform/status',
                                              '/platform/tracking_error', '/agv1/setpoint',
                                              '/agv1/odom')}}, fh)
    finally:
        suite.close()
    yield out, recorded, alive, log, cfg


def _stop_checks(sps: list, good: int, mode: int, cfg, traj, start_ns: int  # type: ignore[no-untyped-def,type-arg]
                 ) -> tuple[float, float]:
    """The brake from the setpoint stamped ``good`` on: mode, monotonic fall at the soft-stop
    deceleration to rest at the closed-form time and distance (from the speed and the
    acceleration of the command executed last, sample ``good`` of ``traj`` stamped from
    ``start_ns``). Returns (time, distance)."""
    gov = cfg.governor
    r = cfg.chain.agv.wheel_radius
    i0 = next(j for j, m in enumerate(sps) if stamp_ns(m.header.stamp) >= good)
    v = np.array([abs(m.drive_rate) * r for m in sps[i0:]])
    rest = i0 + int(np.argmax(v == 0.0))
    brake = sps[i0:rest + 1]
    assert all(m.mode == mode for m in brake[1:]), [m.mode for m in brake]
    v = np.array([abs(m.drive_rate) * r for m in brake])
    t = np.array([stamp_ns(m.header.stamp) for m in brake]) * 1e-9
    k = int(np.argmin(np.abs(start_ns + np.round(traj.t * 1e9) - good)))
    speed = float(np.linalg.norm(traj.q_dot[k]))
    a0 = float(traj.q_ddot[k] @ traj.q_dot[k]) / speed
    # (the stop request lands where the controller is in the stream, near the top speed)
    # the brake starts from the command executed last, unchanged (TRACK: the setpoint is the
    # library's for that command, so its AGV speed is the platform's in a pure translation)
    assert v[-1] == 0.0 and abs(v[0] - speed) < 1e-9 and speed > TOP / 2, (v[0], speed)
    # speeding up only while a positive a0 is ramped out: by a0^2 / (2 jerk)
    assert v.max() <= v[0] + max(a0, 0.0) ** 2 / (2 * gov.stop_jerk) + 1e-9
    assert np.all(-np.diff(v) <= gov.stop_deceleration * (np.diff(t) + 2 * math.ulp(t[0])))
    stop_time, stop_distance = s_curve(speed, gov.stop_deceleration, gov.stop_jerk, a0)
    t_rest = t[-1] - t[0]
    d_rest = math.hypot(brake[-1].position.x - brake[0].position.x,
                        brake[-1].position.y - brake[0].position.y)
    assert stop_time - 1e-9 <= t_rest <= stop_time + t[-1] - t[-2] + 1e-9, (t_rest, stop_time)
    assert abs(d_rest - stop_distance) <= 3e-4, (d_rest, stop_distance)
    return t_rest, d_rest


def _realized(rec, since_ns: int, bin_s: float = 0.1):  # type: ignore[no-untyped-def]
    """The observer's realised pose after ``since_ns``: the 90th percentile and the largest
    acceleration of its mass centre from 0.1 s bins (mean position per bin, velocity and
    acceleration by differences of the bins: the forward kinematics of three odometries at
    50 Hz is noisy at 20 ms, more so when the drivers are starved of CPU) [m/s^2], and the
    last position [m]."""
    samples = [(stamp_ns(m.header.stamp) * 1e-9,
                np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z]))
               for n, m in rec['/platform/realized'] if n >= since_ns]
    t = np.array([s for s, _ in samples])
    q = np.array([p for _, p in samples])
    bins = np.floor((t - t[0]) / bin_s).astype(int)
    means = np.array([q[bins == b].mean(axis=0) for b in range(bins.max() + 1)
                      if np.any(bins == b)])
    acc = np.linalg.norm(np.diff(means, n=2, axis=0), axis=1) / bin_s ** 2
    return float(np.percentile(acc, 90)), float(acc.max()), q[-1]


def _after(statuses: list, since: float, code: str) -> tuple[float, float]:  # type: ignore[type-arg]
    """(receive time, last command stamp [s]) of the first status change to ``code`` after
    receive time ``since``."""
    return next((t, s) for t, c, _, _, s in statuses if t > since and c == code)


def test_stop_service_brakes_and_resume_blends_back(runs) -> None:  # type: ignore[no-untyped-def]
    out, recorded, alive, log, cfg = runs
    assert alive, log[-3000:]
    ep = out['service']
    assert ep['stop_reply'].success and ep['resume_reply'].success
    rec = window(recorded, ep['start_ns'], ep['end_ns'])
    assert not nonfinite(rec), nonfinite(rec)
    codes = [c for _, c, _, _, _ in ep['statuses']]
    # tracking when the stop lands; stop -> ignored commands -> resume -> blend -> track,
    # nothing refused
    stop = codes.index('stop_requested')
    assert stop > 0 and codes[stop - 1] not in ('blending', 'command_timeout'), ep['statuses']
    assert codes[stop:][:4] == [
        'stop_requested', 'resume_requested', 'blending', ''], ep['statuses']
    statuses = [m for _, m in rec['/platform/status']]
    assert statuses[-1].commands_rejected == 0
    assert ep['tracked'], codes
    # in the stream's time (the statuses' last command stamps): from the first command
    # blended to the one that switched to TRACK
    blending = _after(ep['statuses'], ep['resume_wall'], 'blending')
    blend_time = _after(ep['statuses'], blending[0], '')[1] - blending[1]
    traj = ep['traj']
    stop_stamp = None
    report = []
    for i in AGVS:
        sps = [m for _, m in rec[f'/agv{i}/setpoint']]
        worst = step_ratios(sps, cfg)
        assert_smooth(worst, f'stop/resume, agv{i}')
        # the stop: the last TRACK setpoint before the STOP ones
        first_stop = next(j for j, m in enumerate(sps) if m.mode == m.MODE_STOP)
        stop_stamp = stamp_ns(sps[first_stop - 1].header.stamp)
        t_rest, d_rest = _stop_checks(sps, stop_stamp, sps[first_stop].MODE_STOP, cfg, traj,
                                      ep['stream_ns'])
        report.append(f'agv{i}: stop {t_rest:.3f} s / {d_rest * 1e3:.1f} mm, worst step '
                      f'{max(v for k, v in worst.items() if k != "presteer"):.3f}')
    assert stop_stamp is not None
    acc, acc_max, q_end = _realized(rec, ep['start_ns'])
    err = float(np.linalg.norm(q_end - traj.q[-1]))
    t_stream = (stop_stamp - ep['stream_ns']) * 1e-9
    print(f'\nstop at {t_stream:.2f} s of the stream; blend to TRACK in {blend_time:.2f} s; '
          f'realised acceleration {acc:.2f} (90 %) / {acc_max:.2f} m/s^2 (max, 0.1 s bins); '
          f'final realised pose {err * 1e3:.2f} mm from the command; attempt '
          f'{ep["attempt"]}; ' + '; '.join(report))
    assert blend_time < 8.0
    # the setpoints proved it has no velocity step; the realised platform follows within
    # the AGVs' acceleration limit (90 % of the 0.1 s bins: the drivers' simulation jitters
    # when starved of CPU) and it ends on the command
    assert acc <= cfg.chain.agv_limits.max_acceleration, acc
    assert err < 3e-3


def test_timeout_stops_and_the_stream_blends_back(runs) -> None:  # type: ignore[no-untyped-def]
    out, recorded, alive, log, cfg = runs
    assert alive, log[-3000:]
    ep = out['timeout']
    rec = window(recorded, ep['start_ns'], ep['end_ns'])
    assert not nonfinite(rec), nonfinite(rec)
    codes = [c for _, c, _, _, _ in ep['statuses']]
    assert 'command_timeout' in codes, codes
    # (the longest pause of the test's publisher in each attempt, but for the planned one)
    stalls = ', '.join(f'{s * 1e3:.0f} ms' for s in ep['stalls'])
    assert _after_gap(ep['statuses'], ep['good_stamp'])[:3] == [
        'command_timeout', 'blending', ''], \
        (f'publisher stalls {stalls} (command timeout '
         f'{cfg.governor.command_timeout * 1e3:.0f} ms)', ep['statuses'])
    assert ep['tracked'], codes
    report = []
    for i in AGVS:
        sps = [m for _, m in rec[f'/agv{i}/setpoint']]
        worst = step_ratios(sps, cfg)
        assert_smooth(worst, f'timeout, agv{i}')
        t_rest, d_rest = _stop_checks(sps, ep['good_stamp'], sps[0].MODE_STOP, cfg,
                                      ep['traj'], ep['stream_ns'])
        report.append(f'agv{i}: stop {t_rest:.3f} s / {d_rest * 1e3:.1f} mm, worst step '
                      f'{max(v for k, v in worst.items() if k != "presteer"):.3f}')
    acc, acc_max, q_end = _realized(rec, ep['start_ns'])
    err = float(np.linalg.norm(q_end - ep['traj'].q[-1]))
    at = _gap_timeout(ep['statuses'], ep['good_stamp'])
    assert at is not None
    blending = _after(ep['statuses'], ep['statuses'][at][0], 'blending')
    blend_time = _after(ep['statuses'], blending[0], '')[1] - blending[1]
    print(f'\ntimeout: blend to TRACK in {blend_time:.2f} s; realised acceleration '
          f'{acc:.2f} (90 %) / {acc_max:.2f} m/s^2 (max, 0.1 s bins); final realised pose '
          f'{err * 1e3:.2f} mm from the command; attempt {ep["attempt"]} (publisher stalls '
          f'{stalls}); ' + '; '.join(report))
    assert acc <= cfg.chain.agv_limits.max_acceleration, acc
    assert err < 3e-3
