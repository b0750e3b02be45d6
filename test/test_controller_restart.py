"""A controller SIGKILLed mid-maneuver and restarted starts from where the AGVs stopped.

The launcher (``--respawn controller``) runs the controller, the three drivers and the
observer; a :class:`~test_rejections.Bench` in the test process plays paper maneuver 1 back and
forth at 100 Hz and keeps its clock through the fault. At top speed of the second move the
test SIGKILLs the controller; the drivers stop on their setpoint watchdog, the launcher starts a
new controller, which must start from the pose measured from the drivers' odometry (forward
kinematics, see :mod:`agvpm_bringup.safety`) and blend into the command stream. The commands
due while no controller runs are dropped, and the stream resumes (mid-maneuver, wherever its
clock is) once the test sees the new controller's setpoint writers and the controller's
/diagnostics report every AGV link OK: a volatile reader misses what a writer publishes
before the two are matched, and the check is on the very first setpoints; and a controller
that gets commands before any odometry cannot tell a restart from a fresh start (the
drivers publish no odometry before they home), so it starts as on a fresh start (see the
README's limits: command a restarted controller once its AGV links are OK). Checked, from the
messages the bench received:

* the new controller's first setpoint of every AGV lies within
  :data:`agvpm_bringup.safety.START_TOLERANCE` of the AGV's last odometry before it (before
  the fix: 0.3-1.4 m away);
* the new setpoint stream keeps the setpoint limits (:func:`test_rejections.step_ratios`,
  from the published fields and stamps alone);
* the AGVs follow their setpoints within ``TRACKING_TOLERANCE`` at once, and the base is back
  in TRACK (status OK, code '') within ``TRACK_WITHIN`` of the restart (before the fix:
  14-35 s until the AGVs followed their setpoints again).

The numbers are printed (``pytest -s``).
"""

from __future__ import annotations

import math
import os
import re
import signal
import threading
import time

import numpy as np
import pytest

from agvpm_testing import Procs
from test_rejections import AGVS, Bench, assert_smooth, commands, config, step_ratios

pytestmark = [pytest.mark.system, pytest.mark.slow]

RESPAWN_DELAY = 0.3  # s, the launcher's first restart delay
RESTART_WITHIN = 15.0  # s, the new controller publishes setpoints by then (two loaded cores)
TRACKING_TOLERANCE = 0.005  # m, median odometry-to-setpoint distance of a tracking AGV
# s from the new controller's first setpoint until the base is back in TRACK. The blend
# closes the distance from where the AGVs stopped to the command stream at up to
# blend_max_speed (0.2 m/s) relative speed while the stream itself moves, back and forth;
# a blend sample on top of the command's acceleration may need too much friction, be refused
# and start again after a brake (measured: 1.1-7.1 s).
TRACK_WITHIN = 15.0
SETPOINTS_CHECKED = 8.0  # s of new setpoints checked against the limits
MANEUVER_REPEAT = 6  # plays of paper maneuver 1 (4 s each), forward and back


def _topics() -> dict[str, type]:
    from agvpm_msgs.msg import AgvSetpoint, MotionBaseStatus, PlatformCommand
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry

    topics: dict[str, type] = {'/platform/status': MotionBaseStatus,
                               '/platform/command': PlatformCommand,  # (the bench's own)
                               '/diagnostics': DiagnosticArray}
    for i in AGVS:
        topics[f'/agv{i}/setpoint'] = AgvSetpoint
        topics[f'/agv{i}/odom'] = Odometry
    return topics


def _pids(log: str) -> list[int]:
    return [int(p) for p in re.findall(r'started controller \(pid (\d+)\)', log)]


def _stamp_pause(received: list[tuple[float, object]], until: float) -> float:
    """Largest step [s] between the header stamps of the messages received before
    ``until`` (monotonic receive time): how long their publisher published nothing."""
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9  # type: ignore[attr-defined]
              for t, m in received if t < until]
    return float(np.max(np.diff(stamps))) if len(stamps) > 1 else 0.0


def _speed(sp: object) -> float:
    v = sp.velocity  # type: ignore[attr-defined]
    return math.hypot(v.x, v.y)


def test_a_restarted_controller_starts_from_where_the_agvs_stopped() -> None:
    from agvpm_bringup.nodes.maneuver import back_and_forth
    from agvpm_bringup.safety import START_TOLERANCE
    from agvpm_kinematics import paper_maneuver_1

    cfg = config()
    procs = Procs()
    bench = None
    try:
        launch = procs.python('agvpm_bringup.tools.launch', '--no-record', '--color', 'never',
                              '--respawn', 'controller', '--respawn-delay', str(RESPAWN_DELAY))
        bench = Bench(_topics(), name='agvpm_restart_bench')
        node = bench.node

        def log() -> str:
            return procs.log(launch)

        assert bench.wait_for(lambda: node.count_subscribers('/platform/command') >= 1
                              and all(node.count_subscribers(f'/agv{i}/setpoint') >= 2
                                      for i in AGVS), 60.0), log()

        def writers() -> list[set[bytes]]:
            """The controller's endpoints as the bench sees them: setpoint writers, odometry
            readers (gids)."""
            return [{bytes(info.endpoint_gid) for info in
                     node.get_publishers_info_by_topic(f'/agv{i}/setpoint')} for i in AGVS] + [
                {bytes(info.endpoint_gid) for info in
                 node.get_subscriptions_info_by_topic(f'/agv{i}/odom')} for i in AGVS]

        # the command stream: paper maneuver 1 back and forth, from a thread, on its own clock
        traj = back_and_forth(paper_maneuver_1(cfg.chain.mechanism, rate_hz=100.0),
                              MANEUVER_REPEAT)
        msgs = commands(traj, bench.now_ns() + 500_000_000)
        gate, done = threading.Event(), threading.Event()
        gate.set()
        t_start = time.monotonic() + 0.5

        def stream() -> None:
            for msg, t in zip(msgs, traj.t.tolist(), strict=True):
                delay = t_start + t - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                if done.is_set():
                    return
                if gate.is_set():
                    bench.pub.publish(msg)
        thread = threading.Thread(target=stream, daemon=True)
        thread.start()

        # at top speed of the second move (maneuver time 6 s), SIGKILL the controller
        old_writers = writers()
        time.sleep(max(0.0, t_start + 6.0 - time.monotonic()))
        (old,) = _pids(log())
        last = bench.last('/agv1/setpoint')
        speed_at_kill = _speed(last) if last is not None else math.nan
        t_kill = time.monotonic()
        os.kill(old, signal.SIGKILL)
        gate.clear()
        assert bench.wait_for(lambda: all(w - o for w, o in zip(writers(), old_writers,
                                                                 strict=True)),
                              RESTART_WITHIN), log()[-4000:]
        t_found = time.monotonic()

        def links_ok() -> bool:
            """The new controller's /diagnostics show every AGV link OK (odometry received)."""
            for _t, arr in bench.received('/diagnostics', t_found):
                names = {st.name: st.level for st in arr.status}  # type: ignore[attr-defined]
                if 'agvpm: motion_base_controller' in names and all(
                        names.get(f'agvpm: agv{i} link') == b'\x00' for i in AGVS):
                    return True
            return False
        assert bench.wait_for(links_ok, RESTART_WITHIN), log()[-4000:]
        t_open = time.monotonic()
        gate.set()

        def new(i: int, since: float = t_open) -> list[tuple[float, object]]:
            return bench.received(f'/agv{i}/setpoint', max(since, t_open))
        assert bench.wait_for(lambda: all(new(i) for i in AGVS), RESTART_WITHIN), log()[-4000:]
        assert len(_pids(log())) == 2
        t_restart = min(new(i)[0][0] for i in AGVS)

        # 1. the first new setpoints are where the AGVs stand
        gaps, stop_speeds, first_at_rest = [], [], []
        for i in AGVS:
            t_sp, first = new(i)[0]
            first_at_rest.append(first.drive_rate == 0.0  # type: ignore[attr-defined]
                                 and first.steer_rate == 0.0)  # type: ignore[attr-defined]
            odom = [m for t, m in bench.received(f'/agv{i}/odom', t_kill) if t < t_sp]
            assert odom, f'agv{i}: no odometry between the kill and the restart'
            p = odom[-1].pose.pose.position  # type: ignore[attr-defined]
            v = odom[-1].twist.twist.linear  # type: ignore[attr-defined]
            gaps.append(math.hypot(first.position.x - p.x,  # type: ignore[attr-defined]
                                   first.position.y - p.y))  # type: ignore[attr-defined]
            stop_speeds.append(math.hypot(v.x, v.y))

        # 2. the base tracks again: AGVs on their setpoints, then the blend converged
        def tracking_error(i: int, start: float, end: float, floor: float = t_open
                           ) -> list[float]:
            setpoints = bench.received(f'/agv{i}/setpoint', max(start - 1.0, floor))
            times = np.array([t for t, _ in setpoints])
            errors = []
            for t, m in bench.received(f'/agv{i}/odom', start):
                k = int(np.searchsorted(times, t)) - 1
                if t < end and k >= 0:
                    sp, p = setpoints[k][1], m.pose.pose.position  # type: ignore[attr-defined]
                    errors.append(math.hypot(p.x - sp.position.x,  # type: ignore[attr-defined]
                                             p.y - sp.position.y))  # type: ignore[attr-defined]
            return errors

        def status_ok(since: float) -> float:
            for t, st in bench.received('/platform/status', since):
                if st.state == st.OK and st.code == '':  # type: ignore[attr-defined]
                    return t
            return math.nan

        bench.wait_for(lambda: not math.isnan(status_ok(t_restart)), TRACK_WITHIN + 5.0)
        t_track = status_ok(t_restart) - t_restart
        bench.wait_for(lambda: False, max(0.0, t_restart + SETPOINTS_CHECKED + 0.5
                                          - time.monotonic()))
        t_end = t_restart + SETPOINTS_CHECKED
        codes = sorted({st.code for _t, st in bench.received('/platform/status', t_restart)  # type: ignore[attr-defined]
                        if _t < t_end})
        # first 0.3 s window in which every AGV's median error is within tolerance
        t_on = math.nan
        for w in np.arange(t_restart, t_end, 0.1):
            errs = [tracking_error(i, w, w + 0.3) for i in AGVS]
            if all(len(e) >= 5 and float(np.median(e)) < TRACKING_TOLERANCE for e in errs):
                t_on = float(w - t_restart)
                break
        # the median odometry-to-setpoint distance of the worst AGV, per 0.5 s window (at
        # least 3 pairs: a base holding at rest publishes its setpoints at 10 Hz only)
        medians = [max(float(np.median(e)) if len(e) >= 3 else math.inf
                       for e in (tracking_error(i, w, w + 0.5) for i in AGVS))
                   for w in np.arange(t_restart, t_end - 0.49, 0.5)]
        worst_error = max(medians)
        # the same before the fault, for comparison (moves of the same maneuver)
        baseline = [max(float(np.median(e)) if len(e) >= 5 else math.inf
                        for e in (tracking_error(i, w, w + 0.5, -math.inf) for i in AGVS))
                    for w in np.arange(t_start + 1.0, t_kill - 0.49, 0.5)]

        # 3. the new setpoint stream keeps the limits
        worst: dict[str, float] = {}
        for i in AGVS:
            stream = [m for t, m in new(i) if t < t_end]
            for k, v in step_ratios(stream, cfg).items():
                worst[k] = max(worst.get(k, 0.0), v)

        before = [(round(t - t_kill, 2), st.code) for t, st in  # type: ignore[attr-defined]
                  bench.received('/platform/status', t_kill) if t < t_restart]
        print('\nstatus before the first new setpoint:', before[:3], '...', before[-3:])
        print(f'controller killed at {speed_at_kill:.2f} m/s (agv1 setpoint speed); first new '
              f'setpoint {t_restart - t_kill:.2f} s after the kill')
        print('first new setpoint to the AGV\'s odometry: '
              + ', '.join(f'{g * 1e3:.2f} mm' for g in gaps)
              + ' (AGV speeds ' + ', '.join(f'{s * 1e3:.2f}' for s in stop_speeds) + ' mm/s)')
        print(f'AGVs on their setpoints (median < {TRACKING_TOLERANCE * 1e3:g} mm) '
              f'{t_on:.2f} s after the restart; median odometry-to-setpoint distance of the '
              f'worst AGV per 0.5 s over {SETPOINTS_CHECKED:g} s [mm]: '
              + ', '.join(f'{m * 1e3:.1f}' for m in medians)
              + '; before the fault: ' + ', '.join(f'{m * 1e3:.1f}' for m in baseline))
        print(f'status OK (TRACK) {t_track:.2f} s after the restart; codes seen {codes}')
        print('worst setpoint step ratios after the restart: '
              + ', '.join(f'{k} {v:.3f}' for k, v in worst.items()))

        done.set()
        assert all(first_at_rest), 'the bench missed the first setpoints of the new controller'
        assert max(gaps) <= START_TOLERANCE, gaps
        assert_smooth(worst, 'after the restart')
        # On their first setpoints at once. The measure compares each odometry with the
        # setpoint last received before it, so it grows with speed times the transport
        # delay: on the shared VM (agvpm_testing.CpuSteal) 2-94 mm per 0.5 s window before
        # the fault, 5-18 mm in the first window after the restart while the blend speeds
        # up, and 1-5.5 s until every AGV was within 5 mm (before the fix: first setpoints
        # 0.3-1.4 m away, 14-35 s until the AGVs followed).
        stall = max(_stamp_pause(bench.received(f'/agv{i}/odom', t_restart), t_restart + 0.5)
                    for i in AGVS)
        print(f'largest pause of the drivers\' odometry (as stamped) in the first 0.5 s: '
              f'{stall * 1e3:.0f} ms')
        # Where the AGVs tracked within START_TOLERANCE before the fault (a machine that ran
        # the processes on time), they do so at once after it and within 5 mm within 1 s;
        # elsewhere, no worse than before the fault, and within 5 mm before TRACK_WITHIN.
        quiet = max(baseline) <= START_TOLERANCE
        print(f'before the fault the AGVs tracked within {max(baseline) * 1e3:.1f} mm: '
              + ('the tight bounds apply' if quiet else 'the bounds of a starved machine'))
        assert medians[0] <= max(START_TOLERANCE, max(baseline)), (medians, baseline)
        assert t_on <= (1.0 if quiet else TRACK_WITHIN), (t_on, baseline)
        assert t_track <= TRACK_WITHIN, (t_track, codes)
    finally:
        if 'done' in locals():
            done.set()
        if bench is not None:
            bench.close()
        procs.stop_all()
