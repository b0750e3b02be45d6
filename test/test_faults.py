"""Process faults during a maneuver: SIGKILL of each AGV driver, of the controller and of the
recorder while the paper's maneuver 1 is played back and forth.

One scenario (module fixture, about a minute) and several checks of it. The launcher
(``--respawn``) restarts the drivers and the controller; the recorder is restarted by the
test into a fresh bag directory (the launcher's own respawn of the recorder, into ``bag.1``
beside ``bag``, is ``test_launcher_respawns_the_recorder_into_a_new_bag``). For every fault
the scenario
measures, from the SIGKILL:

* the report -- the controller's ``agvpm: agv<i> link`` status going ERROR on /diagnostics and
  its /rosout error (driver killed); the drivers' ``agvpm: agv<i> driver`` status going WARN
  and their /rosout warning of the setpoint timeout (controller killed); timed by the
  messages' stamps, when the reporting process made them (this test's process, starved of
  CPU on the shared VM, took them up to 1.5 s later at times; that delay is noted);
* the recovery -- the new process's first log line (restarted); the new driver's odometry, the
  new controller's setpoints, the new recorder's first message (resumed); /diagnostics OK again
  (healthy); the AGVs following their setpoints again (tracking);
* whether the rest kept running: pids of the others, no other link reported lost (unless that
  driver itself published no odometry for ``STARVED`` s: the report is then true), no AGV that
  was not hit stopping on its setpoint timeout, the pauses of the other streams (as the probe
  in this process and as the recorder, another process, received them).

The killed recorder's bag is repaired with ``agvpm bag recover`` and read with ``rosbags`` (an
independent reader); it is compared message by message with what the probe received.

Measured on the shared two-core machine: a SIGKILL sometimes stalls every process that was
exchanging data with the killed one over Fast DDS's shared-memory transport, for 1.5-3 s (3
of 16 recorder kills and 2 of 8 driver kills in trials), and then the AGVs that were not hit
stop on their 0.5 s setpoint timeout. With UDP as the only transport no such stall was seen
(0 of 6 recorder kills in a network namespace of their own; 0 of 6 on the loopback interface
with a UDP-only Fast DDS profile). The suite and these tests therefore run with the
launcher's default DDS transport, UDP on the loopback interface without shared memory
(``agvpm_bringup/config/fastdds_udp_loopback.xml``, see ``agvpm_testing``);
``AGVPM_DDS_TRANSPORT=shm`` runs the scenario on shared memory again. Measured so (three
scenarios at load 4-8 on the two cores): no stall of seconds in the setpoint and command
streams (the largest pause of one, as the recorder received it, 0.65 s); but a pause of
0.5-0.65 s of every stream when a killed process is started again (a new Python process
takes most of a core for a second) still tripped the drivers' 0.5 s watchdog in one of the
five faults of two of the scenarios (none in the third): hence
``test_no_other_agv_stops_during_a_fault`` stays an expected failure. (One scenario on
shared memory at load 7-10, for comparison: AGVs stopped in 4 of 5 faults, setpoints paused
1.5-2.75 s.)
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from agvpm_testing import Procs, RosProbe, stamp_ns

pytestmark = [pytest.mark.system, pytest.mark.slow]

AGVS = (1, 2, 3)
COMMAND = '/platform/command'
DRIVERS = tuple(f'agv{i}' for i in AGVS)
RESPAWN_DELAY = 0.3  # s, first restart delay given to the launcher
REPORT_WITHIN = 1.0  # s, a fault must be on /diagnostics (or /rosout) within this
SETPOINT_TIMEOUT = 0.5  # s, the drivers' setpoint_timeout of the parameter file
# s, a driver that publishes odometry at 50 Hz and published none for this long was not
# running (its process waited for the CPU); the controller's report of its link (after 0.5 s
# without odometry) is then true and not the fault of another process spreading
STARVED = 0.4
CHUNK_INTERVAL = 0.5  # s, the recorder's default chunk interval
RECORDER_WAIT = 0.1  # s, the recorder's longest wait between chunk checks
# s, give up waiting for a restart after this: a restarted process has resumed within 1-6 s
# on the two shared cores, once (the hypervisor taking 40 % of the CPU) 10.5 s: the new
# driver logged after 2.4 s and homed on its first setpoint 8 s later (its reader matched the
# controller's setpoint writer that late)
RECOVER_WITHIN = 15.0
TRACKING_TOLERANCE = 0.005  # m, median odometry-to-setpoint distance of a tracking AGV
# A restarted driver starts at rest; its cross-track error is only corrected while the AGV
# moves (see the driver), so it may take until the end of the next move of the maneuver, or
# the one after on a loaded machine (measured after a controller restart: 5-23 s) [s].
TRACK_WITHIN = 30.0
# A reader matches a new writer some time after the writer's first message: a volatile
# subscriber (the recorder, as rosbag2's, and the probe) misses what comes before. Accepted for
# this long: a process that missed the first announcements of another finds it at the next
# periodic one (Fast DDS: every 3 s) [s].
DISCOVERY_GRACE = 3.5
# Writers keep the last 100 messages (1 s at 100 Hz): a subscriber that stalls longer loses
# what it had not acknowledged, silently. On the loaded two-core test machine that happens to
# the recorder or the probe now and then (measured: 27 of 2649 setpoints once, in one burst);
# such losses are printed and tolerated up to this fraction of a topic's messages.
LOSS_TOLERANCE = 0.02
MANEUVER_REPEAT = 40  # plays of paper maneuver 1 (4 s each), forward and back; stopped early
OK, WARN, ERROR = b'\x00', b'\x01', b'\x02'  # diagnostic_msgs/DiagnosticStatus levels
_ROS_LOG_TIME = re.compile(r'\[(?:INFO|WARN|ERROR)\] \[(\d+\.\d+)\]')


def _topics() -> dict[str, type]:
    from agvpm_msgs.msg import AgvSetpoint, PlatformCommand
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from rcl_interfaces.msg import Log

    topics: dict[str, type] = {'/platform/command': PlatformCommand,
                               '/diagnostics': DiagnosticArray, '/rosout': Log}
    for i in AGVS:
        topics[f'/agv{i}/setpoint'] = AgvSetpoint
        topics[f'/agv{i}/odom'] = Odometry
    return topics


@dataclasses.dataclass
class Fault:
    """What was measured for one SIGKILL (times in s from the kill; nan: not seen)."""

    name: str
    t0: float = math.nan  # monotonic time of the kill
    t0_wall: float = math.nan  # system time of the kill
    end: float = math.nan  # monotonic time the recovery was complete
    reported: float = math.nan  # /diagnostics shows the fault
    logged: float = math.nan  # /rosout shows the fault
    restarted: float = math.nan  # the new process's first log line
    resumed: float = math.nan  # its output flows again
    healthy: float = math.nan  # /diagnostics OK again
    tracking: float = math.nan  # the affected AGVs follow their setpoints again
    others_restarted: bool = False  # a process that was not killed has a new pid
    links_lost: list[str] = dataclasses.field(default_factory=list)  # of AGVs not hit
    stopped: list[str] = dataclasses.field(default_factory=list)  # setpoint timeouts
    gaps: dict[str, float] = dataclasses.field(default_factory=dict)  # probe's view [s]
    bag_gaps: dict[str, float] = dataclasses.field(default_factory=dict)  # recorder's [s]
    notes: list[str] = dataclasses.field(default_factory=list)


@dataclasses.dataclass
class Scenario:
    """Everything the checks look at."""

    faults: dict[str, Fault]
    old_bag: dict[str, list[tuple[int, int]]]  # killed recorder, repaired
    new_bag: dict[str, list[tuple[int, int]]]  # restarted recorder
    recover_output: str
    old_bag_has_metadata: bool  # before the repair
    received: dict[str, list[tuple[float, object]]]  # the probe's messages
    notes: list[str]


class Suite:
    """The launched suite, a recorder, a probe and the maneuver, with helpers to find pids,
    kill processes and read the probe."""

    def __init__(self, procs: Procs, tmp: pathlib.Path) -> None:
        from agvpm_bringup.config import default_params_file

        self.procs = procs
        self.tmp = tmp
        self.params = str(default_params_file())
        self.bags: list[pathlib.Path] = []
        self.recorder = self.start_recorder()
        self.launch = procs.python(
            'agvpm_bringup.tools.launch', '--no-record', '--color', 'never',
            '--respawn', 'agv1,agv2,agv3,controller', '--respawn-delay', str(RESPAWN_DELAY))
        self.probe = RosProbe(_topics(), name='agvpm_fault_probe')
        self.maneuver: subprocess.Popen[str] | None = None
        self.wall_minus_mono = time.time() - time.monotonic()

    # processes ---------------------------------------------------------------------------
    def start_recorder(self) -> subprocess.Popen[str]:
        bag = self.tmp / f'bag_{len(self.bags)}'
        self.bags.append(bag)
        return self.procs.python('agvpm_bringup.tools.record', '-o', str(bag))

    def start_maneuver(self, repeat: int) -> None:
        self.maneuver = self.procs.python(
            'agvpm_bringup.nodes.maneuver', '--ros-args', '--params-file', self.params,
            '-p', 'maneuver:=paper1', '-p', 'rate_hz:=100.0', '-p', f'repeat:={repeat}',
            '-p', 'wait_for_subscribers:=60.0')

    def log(self) -> str:
        return self.procs.log(self.launch)

    def pids(self, name: str) -> list[int]:
        """Every pid the launcher has started ``name`` with, in order."""
        return [int(p) for p in re.findall(rf'started {name} \(pid (\d+)\)', self.log())]

    def homed(self, i: int) -> int:
        """How often driver i has reported homing."""
        return len(re.findall(rf'\[agv{i}\].*agv{i}: homed at', self.log()))

    def log_line_time(self, name: str, text: str, after_wall: float) -> float:
        """System time of the first ROS log line of process ``name`` (as the launcher shows
        it) that contains ``text`` and was logged after ``after_wall``; nan if none."""
        for line in self.log().splitlines():
            if line.startswith(f'[{name}]') and text in line:
                m = _ROS_LOG_TIME.search(line)
                if m and float(m.group(1)) > after_wall:
                    return float(m.group(1))
        return math.nan

    def wait(self, predicate: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            if self.launch.poll() is not None:
                raise AssertionError('the launcher ended:\n' + self.log()[-5000:])
            time.sleep(0.05)
        return predicate()

    def kill(self, f: Fault, pid: int) -> None:
        """SIGKILL one process (a child of the launcher or of the test), noting the time."""
        f.t0, f.t0_wall = time.monotonic(), time.time()
        os.kill(pid, signal.SIGKILL)

    # probe -------------------------------------------------------------------------------
    def received(self, topic: str) -> list[tuple[float, object]]:
        with self.probe.lock:
            return list(self.probe.messages[topic])

    def first(self, topic: str, after: float,
              test: Callable[[object], bool] = lambda _m: True) -> float:
        """Receive time of the first message of ``topic`` after ``after`` passing ``test``."""
        for t, msg in self.received(topic):
            if t > after and test(msg):
                return t
        return math.nan

    def first_message(self, topic: str, after: float,
                      test: Callable[[object], bool]) -> tuple[float, object] | None:
        """(receive time, message) of the first message of ``topic`` after ``after``
        passing ``test``."""
        return next(((t, m) for t, m in self.received(topic) if t > after and test(m)), None)

    def stamped_after(self, topic: str, f: Fault, test: Callable[[object], bool]) -> float:
        """Seconds from the kill (system time) to the stamp of the first message of
        ``topic`` received after it that passes ``test``: when its publisher made it."""
        found = self.first_message(topic, f.t0, test)
        if found is None:
            return math.nan
        msg = found[1]
        st = msg.header.stamp if hasattr(msg, 'header') else msg.stamp  # type: ignore[attr-defined]
        return st.sec + st.nanosec * 1e-9 - f.t0_wall

    def published_pause(self, topic: str, at_ns: int) -> float:
        """How long [s] the publisher of ``topic`` had published nothing at system time
        ``at_ns``, going by the header stamps (the publisher's clock, not arrival): the step
        from the last stamp before ``at_ns`` to the next one."""
        stamps = sorted(stamp_ns(m.header.stamp) for _, m in self.received(topic))  # type: ignore[attr-defined]
        before = [x for x in stamps if x <= at_ns]
        after = [x for x in stamps if x > at_ns]
        if not before or not after:
            return 0.0
        return (after[0] - before[-1]) * 1e-9

    def wait_first(self, topic: str, after: float, test: Callable[[object], bool],
                   timeout: float = RECOVER_WITHIN) -> float:
        """:meth:`first`, waiting up to ``timeout`` for it; seconds from ``after``."""
        self.wait(lambda: not math.isnan(self.first(topic, after, test)), timeout)
        return self.first(topic, after, test) - after

    def status(self, name: str, levels: tuple[bytes, ...]) -> Callable[[object], bool]:
        """Test of a DiagnosticArray: it holds status ``name`` at one of ``levels``."""
        return lambda arr: any(st.name == name and st.level in levels
                               for st in arr.status)  # type: ignore[attr-defined]

    def logged(self, text: str, after: float, before: float = math.inf) -> list[str]:
        """/rosout lines containing ``text`` received in (after, before)."""
        return [m.msg for t, m in self.received('/rosout')  # type: ignore[attr-defined]
                if after < t < before and text in m.msg]  # type: ignore[attr-defined]

    def tracking_error(self, i: int, window: float = 0.3) -> float:
        """Median distance of AGV i's odometry from the setpoint in force at its arrival, over
        the last ``window`` s [m] (inf without odometry)."""
        now = time.monotonic()
        setpoints = [(t, m) for t, m in self.received(f'/agv{i}/setpoint') if t > now - 2.0]
        odom = [(t, m) for t, m in self.received(f'/agv{i}/odom') if t > now - window]
        times = np.array([t for t, _ in setpoints])
        errors = []
        for t, m in odom:
            k = int(np.searchsorted(times, t)) - 1
            if k >= 0:
                sp, p = setpoints[k][1], m.pose.pose.position  # type: ignore[attr-defined]
                errors.append(math.hypot(p.x - sp.position.x, p.y - sp.position.y))  # type: ignore[attr-defined]
        return float(np.median(errors)) if len(errors) >= 5 else math.inf

    def wait_tracking(self, agvs: tuple[int, ...], t0: float) -> float:
        """Wait until every AGV of ``agvs`` follows its setpoints within TRACKING_TOLERANCE;
        seconds from ``t0``."""
        ok = self.wait(lambda: all(self.tracking_error(i) < TRACKING_TOLERANCE for i in agvs),
                       TRACK_WITHIN)
        return time.monotonic() - t0 if ok else math.nan

    def largest_gap(self, topic: str, start: float, end: float) -> float:
        """Largest time between messages of ``topic`` the probe received in [start, end]."""
        times = [start] + [t for t, _ in self.received(topic) if start < t < end] + [end]
        return float(np.max(np.diff(times)))

    def finish(self, f: Fault, topics: list[str], others: dict[str, list[int]]) -> None:
        """Note the end of the recovery and what the processes that were not hit did."""
        f.end = time.monotonic()
        f.gaps = {topic: self.largest_gap(topic, f.t0, f.end) for topic in topics}
        f.others_restarted = {n: self.pids(n) for n in others} != others
        f.stopped = self.logged('no setpoint for', f.t0, f.end)


def _driver_fault(s: Suite, i: int) -> Fault:
    name, link = f'agv{i}', f'agvpm: agv{i} link'
    f = Fault(name)
    (old,) = s.pids(name)
    homed = s.homed(i)
    others = {n: s.pids(n) for n in ('controller', *DRIVERS) if n != name}
    s.kill(f, old)
    seen = s.wait_first('/diagnostics', f.t0, s.status(link, (ERROR,)))
    seen_log = s.wait_first('/rosout', f.t0, lambda m: f'{name} driver lost'
                            in m.msg, 3.0)  # type: ignore[attr-defined]
    # when the controller reported it (the messages' stamps), not when this process, which
    # may itself wait for the CPU, took them
    f.reported = s.stamped_after('/diagnostics', f, s.status(link, (ERROR,)))
    f.logged = s.stamped_after('/rosout', f, lambda m: f'{name} driver lost'
                               in m.msg)  # type: ignore[attr-defined]
    f.notes.append(f'{name} killed: the link ERROR and the log line reached this process '
                   f'{seen:.2f} and {seen_log:.2f} s after the kill')
    s.wait(lambda: len(s.pids(name)) == 2 and s.homed(i) > homed, RECOVER_WITHIN)
    f.restarted = s.log_line_time(name, f'{name}: hardware', f.t0_wall) - f.t0_wall
    # odometry of the new process: after its first log line (the old process's last
    # messages may still be arriving a while after the kill on a loaded machine)
    after = f.restarted if f.restarted > 0.1 else 0.1
    f.resumed = s.wait_first(f'/agv{i}/odom', f.t0 + after, lambda _m: True) + after
    f.healthy = s.wait_first('/diagnostics', f.t0 + f.resumed, s.status(link, (OK,)), 3.0) \
        + f.resumed
    f.tracking = s.wait_tracking((i,), f.t0)
    s.finish(f, ['/platform/command', *(f'/agv{k}/setpoint' for k in AGVS),
                 *(f'/agv{k}/odom' for k in AGVS if k != i)], others)
    for k in AGVS:
        if k == i:
            continue
        report = s.first_message('/diagnostics', f.t0, s.status(f'agvpm: agv{k} link', (ERROR,)))
        if report is None or report[0] >= f.end:
            continue
        pause = s.published_pause(f'/agv{k}/odom', stamp_ns(report[1].header.stamp))
        if pause >= STARVED:
            # a true report: the driver itself published nothing for that long (its process
            # waited for the CPU, see agvpm_testing.CpuSteal), which is not the fault spreading
            f.notes.append(f'{name} killed: agv{k} link reported lost, and its driver had '
                           f'published no odometry for {pause:.2f} s (starved of CPU)')
        else:
            f.links_lost.append(f'agv{k}')
            f.notes.append(f'{name} killed: agv{k} link reported lost while its driver '
                           f'published (largest pause {pause:.2f} s)')
    return f


def _controller_fault(s: Suite) -> Fault:
    f = Fault('controller')
    (old,) = s.pids('controller')
    others = {n: s.pids(n) for n in DRIVERS}
    s.kill(f, old)
    warn = {i: s.status(f'agvpm: agv{i} driver', (WARN,)) for i in AGVS}
    for i in AGVS:
        s.wait_first('/diagnostics', f.t0, warn[i])
        s.wait_first('/rosout', f.t0, lambda m, i=i: f'agv{i}: no setpoint for'  # type: ignore[misc]
                     in m.msg)  # type: ignore[attr-defined]
    # when the drivers reported it (stamps; see _driver_fault)
    reported = [s.stamped_after('/diagnostics', f, warn[i]) for i in AGVS]
    logged = [s.stamped_after('/rosout', f, lambda m, i=i: f'agv{i}: no setpoint for'  # type: ignore[misc]
                              in m.msg) for i in AGVS]  # type: ignore[attr-defined]
    f.reported, f.logged = max(reported), max(logged)
    f.notes.append('controller killed: driver WARN on /diagnostics after '
                   + ', '.join(f'{r:.2f}' for r in reported) + ' s, setpoint-timeout warning '
                   'on /rosout after ' + ', '.join(f'{r:.2f}' for r in logged) + ' s')
    s.wait(lambda: len(s.pids('controller')) == 2, RECOVER_WITHIN)
    s.wait(lambda: not math.isnan(s.log_line_time(
        'controller', 'waiting for /platform/command', f.t0_wall)), RECOVER_WITHIN)
    f.restarted = s.log_line_time('controller', 'waiting for /platform/command',
                                  f.t0_wall) - f.t0_wall
    # setpoints of the new controller: after its first log line
    after = f.restarted if f.restarted > 0.1 else 0.1
    f.resumed = max(s.wait_first(f'/agv{i}/setpoint', f.t0 + after, lambda _m: True) + after
                    for i in AGVS)
    f.healthy = max(s.wait_first('/diagnostics', f.t0 + f.resumed,
                                 s.status(f'agvpm: agv{i} driver', (OK,)), 3.0)
                    for i in AGVS) + f.resumed
    resumed = [s.wait_first('/rosout', f.t0, lambda m, i=i: f'agv{i}: setpoints resumed'  # type: ignore[misc]
                            in m.msg, 3.0) for i in AGVS]  # type: ignore[attr-defined]
    if any(math.isnan(t) for t in resumed):
        f.notes.append('controller killed: a driver did not log that setpoints resumed')
        f.healthy = math.nan
    for i in AGVS:  # how far the stopped AGVs were from the new controller's first setpoints
        first_sp = next(m for t, m in s.received(f'/agv{i}/setpoint') if t > f.t0 + after)
        odom = [m for t, m in s.received(f'/agv{i}/odom') if t < f.t0 + f.resumed][-1]
        jump = math.hypot(first_sp.position.x - odom.pose.pose.position.x,  # type: ignore[attr-defined]
                          first_sp.position.y - odom.pose.pose.position.y)  # type: ignore[attr-defined]
        f.notes.append(f'controller restarted: its first setpoint for agv{i} is '
                       f'{jump * 1e3:.0f} mm from where the AGV had stopped')
    f.tracking = s.wait_tracking(AGVS, f.t0)
    s.finish(f, ['/platform/command', *(f'/agv{k}/odom' for k in AGVS)], others)
    f.stopped = []  # the drivers are expected to stop when the controller dies
    return f


def _recorder_fault(s: Suite) -> Fault:
    f = Fault('recorder')
    others = {n: s.pids(n) for n in ('controller', *DRIVERS)}
    s.kill(f, s.recorder.pid)
    s.recorder.wait(timeout=10)
    s.recorder = s.start_recorder()
    f.restarted = time.monotonic() - f.t0  # started by the test itself
    bag = s.bags[-1] / f'{s.bags[-1].name}_0.mcap'
    # the new recorder subscribes, then closes its first chunk within the chunk interval;
    # ``resumed`` is refined from the new bag at the end
    s.wait(lambda: bag.exists() and bag.stat().st_size > 20_000, RECOVER_WITHIN)
    f.resumed = time.monotonic() - f.t0
    time.sleep(3.0)  # a stretch of recording to compare with the probe
    s.finish(f, ['/platform/command', *(f'/agv{k}/setpoint' for k in AGVS),
                 *(f'/agv{k}/odom' for k in AGVS)], others)
    return f


def _bag_messages(bag: pathlib.Path) -> dict[str, list[tuple[int, int]]]:
    """topic -> [(log time [ns], header stamp [ns] or 0)] of a bag, read with rosbags."""
    from rosbags.highlevel import AnyReader
    from test_bag_support import typestore

    out: dict[str, list[tuple[int, int]]] = {}
    with AnyReader([bag], default_typestore=typestore()) as reader:
        for conn, log_time, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            header = getattr(msg, 'header', None)
            stamp = (header.stamp.sec * 1_000_000_000 + header.stamp.nanosec
                     if header is not None else 0)
            out.setdefault(conn.topic, []).append((log_time, stamp))
    return out


def _bag_gap(rows: list[tuple[int, int]], start_wall: float, end_wall: float) -> float:
    """Largest gap between log times [s] of a bag topic in the wall-clock window."""
    times = np.array([t for t, _ in rows]) * 1e-9
    times = times[(times > start_wall) & (times < end_wall)]
    return float(np.max(np.diff(np.concatenate([[start_wall], times, [end_wall]]))))


def _print_table(faults: dict[str, Fault], notes: list[str]) -> None:
    print('\nfault       reported  logged  restarted  resumed  healthy  tracking  '
          '[s from SIGKILL]')
    for f in faults.values():
        print(f'{f.name:<11} {f.reported:8.2f} {f.logged:7.2f} {f.restarted:10.2f} '
              f'{f.resumed:8.2f} {f.healthy:8.2f} {f.tracking:9.2f}')
    print('largest pause of the streams of the others during each fault [s] '
          '(probe | recorder); AGVs stopped on their setpoint timeout:')
    for f in faults.values():
        worst = max(f.gaps, key=lambda k: f.gaps[k])
        line = f'  {f.name:<11} {f.gaps[worst]:.3f} ({worst})'
        if f.bag_gaps:
            bw = max(f.bag_gaps, key=lambda k: f.bag_gaps[k])
            line += f' | {f.bag_gaps[bw]:.3f} ({bw})'
        print(line + f'; {len(f.stopped)} stopped')
    print('\n'.join(notes))


@pytest.fixture(scope='module')
def scenario() -> Iterator[Scenario]:
    from test_bag_support import run_tool

    procs = Procs()
    tmp = pathlib.Path(tempfile.mkdtemp(prefix='agvpm_faults_'))
    s = Suite(procs, tmp)
    try:
        # all up: three drivers waiting, the controller subscribed; then a long maneuver
        assert s.wait(lambda: all(len(s.pids(n)) == 1 for n in ('controller', *DRIVERS)), 30.0)
        s.start_maneuver(repeat=MANEUVER_REPEAT)
        assert s.wait(lambda: all(s.homed(i) == 1 for i in AGVS), 60.0), s.log()[-3000:]
        assert s.wait(lambda: all(not math.isnan(s.first(
            '/diagnostics', 0.0, s.status(f'agvpm: agv{i} link', (OK,)))) for i in AGVS), 5.0)
        time.sleep(1.0)
        faults = {}
        for i in AGVS:
            faults[f'agv{i}'] = _driver_fault(s, i)
            time.sleep(0.5)
        faults['controller'] = _controller_fault(s)
        time.sleep(0.5)
        faults['recorder'] = _recorder_fault(s)
        assert s.maneuver is not None
        assert s.maneuver.poll() is None, 'the maneuver ended before the last fault'
        # stop the maneuver and the new recorder (it finishes its bag)
        s.maneuver.send_signal(signal.SIGINT)
        s.maneuver.wait(timeout=20)
        time.sleep(0.5)
        s.recorder.send_signal(signal.SIGINT)
        assert s.recorder.wait(timeout=20) == 0, procs.log(s.recorder)
        assert s.launch.poll() is None, 'the suite died:\n' + s.log()[-5000:]
        received = {topic: s.received(topic) for topic in _topics()}
    finally:
        s.probe.close()
        procs.stop_all()

    has_metadata = (s.bags[0] / 'metadata.yaml').exists()
    res = run_tool('agvpm_bringup.tools.bag', 'recover', str(s.bags[0]))
    old_bag = _bag_messages(s.bags[0]) if res.returncode == 0 else {}
    new_bag = _bag_messages(s.bags[1])
    notes = [n for f in faults.values() for n in f.notes]
    for f in list(faults.values())[:4]:  # the streams as the recorder received them
        f.bag_gaps = {topic: _bag_gap(old_bag[topic], f.t0 + s.wall_minus_mono,
                                      f.end + s.wall_minus_mono)
                      for topic in f.gaps if topic in old_bag}
    rec = faults['recorder']
    if new_bag:
        first_new = min(t for rows in new_bag.values() for t, _ in rows) * 1e-9 - rec.t0_wall
        every = max(min(t for t, _ in rows) for rows in new_bag.values()) * 1e-9 - rec.t0_wall
        rec.resumed = first_new
        notes.append(f'new recorder: first message logged {first_new:.2f} s after the kill, '
                     f'one of every recorded topic by {every:.2f} s')
    _print_table(faults, notes)
    yield Scenario(faults, old_bag, new_bag, res.stdout + res.stderr, has_metadata, received,
                   notes)


def _compare_bag(sc: Scenario, got: dict[str, list[tuple[int, int]]], what: str
                 ) -> list[str]:
    """A bag against the probe: between its first and last message of a topic it holds every
    message the probe received, except the first ones of a restarted publisher (see
    DISCOVERY_GRACE), and nothing else; the problems found."""
    problems = []
    publisher = {'/platform/command': 'maneuver',
                 **{f'/agv{i}/setpoint': 'controller' for i in AGVS},
                 **{f'/agv{i}/odom': f'agv{i}' for i in AGVS}}
    for topic, who in publisher.items():
        if topic not in got:
            problems.append(f'{what}: {topic} not recorded')
            continue
        in_bag = [st for _, st in got[topic]]
        if len(in_bag) != len(set(in_bag)):
            problems.append(f'{what}: {topic}: a message recorded twice')
        received = sc.received[topic]
        probe = {stamp_ns(m.header.stamp) for _, m in received}  # type: ignore[attr-defined]
        want = {st for st in probe if max(min(in_bag), min(probe)) <= st <= max(in_bag)}
        missing = want - set(in_bag)
        extra = {st for st in in_bag if st >= min(probe)} - probe
        f = sc.faults.get(who)
        if f is not None:
            # the restarted publisher's first DISCOVERY_GRACE seconds: the bag and the probe
            # each miss what came before they matched it
            first = min((st for st in in_bag + list(probe) if st > (f.t0_wall + 0.1) * 1e9),
                        default=None)
            for name, lost in (('bag', missing), ('probe', extra)):
                early = {st for st in lost
                         if first is not None and first <= st <= first + DISCOVERY_GRACE * 1e9}
                if early:
                    print(f'{what}: the first {len(early)} messages of the restarted {who} on '
                          f'{topic} did not reach the {name} (matched late)')
                lost -= early
        for lost, where in ((missing, 'the bag'), (extra, 'the probe')):
            if not lost:
                continue
            start = min(in_bag)
            line = (f'{what}: {topic}: {len(lost)} of {len(want)} messages missing in {where}, '
                    f'{(min(lost) - start) * 1e-9:.3f} to {(max(lost) - start) * 1e-9:.3f} s '
                    'after its first')
            print(line)
            if len(lost) > LOSS_TOLERANCE * len(want):
                problems.append(line)
    return problems


def test_faults_are_reported_within_one_second(scenario: Scenario) -> None:
    problems = []
    for name in DRIVERS:  # the controller's link status and its log
        f = scenario.faults[name]
        if not (f.reported <= REPORT_WITHIN and f.logged <= REPORT_WITHIN):
            problems.append(f'{name} killed: link ERROR after {f.reported:.2f} s, '
                            f'logged after {f.logged:.2f} s')
    ctrl = scenario.faults['controller']
    if not ctrl.logged <= REPORT_WITHIN:
        problems.append(f'controller killed: the drivers logged it after {ctrl.logged:.2f} s')
    assert not problems, '\n'.join(problems)


def test_controller_fault_is_on_diagnostics_within_one_second(scenario: Scenario) -> None:
    # each driver publishes its WARN at once when its setpoint watchdog fires (0.5 s after
    # the last setpoint), not on its 1 Hz diagnostics timer: the slowest of the three counts
    ctrl = scenario.faults['controller']
    assert SETPOINT_TIMEOUT - 0.05 <= ctrl.reported <= REPORT_WITHIN, ctrl.notes


def test_killed_processes_restart_and_resume(scenario: Scenario) -> None:
    problems = []
    for f in scenario.faults.values():
        if not (f.restarted < RECOVER_WITHIN and f.resumed < RECOVER_WITHIN):
            problems.append(f'{f.name}: restarted {f.restarted:.2f} s, resumed {f.resumed:.2f}')
        if f.name != 'recorder' and not (f.healthy < RECOVER_WITHIN
                                         and f.tracking < TRACK_WITHIN):
            problems.append(f'{f.name}: healthy {f.healthy:.2f} s, tracking {f.tracking:.2f} s')
    assert not problems, '\n'.join(problems)


def test_the_others_keep_running(scenario: Scenario) -> None:
    problems = []
    for f in scenario.faults.values():
        if f.others_restarted:
            problems.append(f'{f.name} killed: another process got a new pid')
        if f.links_lost:
            problems.append(f'{f.name} killed: links of {f.links_lost} reported lost')
    assert not problems, '\n'.join(problems)


@pytest.mark.xfail(strict=False, reason='on two loaded cores, the restart of a killed process '
                   'starves the others for 0.5-0.65 s now and then (the 0.5 s setpoint watchdog '
                   'then stops an AGV); the seconds-long stall of Fast DDS shared memory is gone '
                   'with the UDP transport (see the module)')
def test_no_other_agv_stops_during_a_fault(scenario: Scenario) -> None:
    problems = []
    for f in scenario.faults.values():
        if f.stopped:
            problems.append(f'{f.name} killed: {f.stopped}')
        # the streams that keep the other AGVs moving, as the recorder received them
        for topic, gap in f.bag_gaps.items():
            if (topic == COMMAND or topic.endswith('/setpoint')) and not gap < SETPOINT_TIMEOUT:
                problems.append(f'{f.name} killed: {topic} paused {gap:.3f} s')
    assert not problems, '\n'.join(problems)


def test_killed_recorders_bag_keeps_all_but_its_last_chunk(scenario: Scenario) -> None:
    assert not scenario.old_bag_has_metadata, 'a killed recorder cannot have finished its bag'
    assert scenario.old_bag, f'agvpm bag recover failed: {scenario.recover_output}'
    rec = scenario.faults['recorder']
    end_ns = max(t for rows in scenario.old_bag.values() for t, _ in rows)
    lost = rec.t0_wall - end_ns * 1e-9
    print(f'\nkilled recorder: {sum(map(len, scenario.old_bag.values()))} messages on '
          f'{len(scenario.old_bag)} topics kept; the last {lost:.3f} s before the kill lost')
    assert 0.0 <= lost <= CHUNK_INTERVAL + RECORDER_WAIT + 0.2
    problems = _compare_bag(scenario, scenario.old_bag, 'killed recorder')
    assert not problems, '\n'.join(problems)


def test_restarted_recorder_records(scenario: Scenario) -> None:
    problems = _compare_bag(scenario, scenario.new_bag, 'new recorder')
    assert not problems, '\n'.join(problems)


def test_launcher_respawns_the_recorder_into_a_new_bag(procs: Procs, tmp_path: pathlib.Path
                                                        ) -> None:
    """``agvpm launch --respawn recorder``: SIGKILL of the recorder, the launcher restarts it
    into ``<run>/bag.1`` (the writer refuses the old directory), the new one records, and the
    killed one's bag is left to ``agvpm bag recover`` (read back with rosbags)."""
    from test_bag_support import run_tool
    launch = procs.python('agvpm_bringup.tools.launch', '--only', 'recorder', '--respawn',
                          'recorder', '--respawn-delay', '0.2', '--runs-dir', str(tmp_path),
                          '--color', 'never')
    # something for both recorders to record (a suite topic, 50 Hz)
    procs.python('agvpm_bringup.tools.pub', '/platform/status', 'agvpm_msgs/msg/MotionBaseStatus',
                 '{}', '--rate', '50', '--wait-subscribers', '30')

    def pids() -> list[int]:
        return [int(p) for p in re.findall(r'started recorder \(pid (\d+)\)',
                                           procs.log(launch))]

    def size(pattern: str) -> int:
        return sum(p.stat().st_size for p in tmp_path.glob(pattern))

    # the first recorder has closed a chunk or two of /platform/status
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and size('*/bag/*.mcap') < 4_000:
        time.sleep(0.05)
    assert size('*/bag/*.mcap') >= 4_000, procs.log(launch)
    os.kill(pids()[0], signal.SIGKILL)
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and len(pids()) < 2:
        time.sleep(0.05)
    # the new recorder records (python starts slowly on two loaded cores), and goes on
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and size('*/bag.1/*.mcap') < 4_000:
        time.sleep(0.05)
    time.sleep(1.0)  # a recorder that failed at start would have exited by now
    log = procs.log(launch)
    assert len(pids()) == 2, log
    assert 'exited (code' not in log, log
    (run,) = tmp_path.iterdir()
    assert sorted(p.relative_to(run).as_posix() for p in run.glob('*/*.mcap')) == [
        'bag.1/bag.1_0.mcap', 'bag/bag_0.mcap'], log
    assert f'-o {run / "bag.1"}' in log, log
    # the new recorder finishes its bag on a stop; the killed one's is recovered
    launch.send_signal(signal.SIGINT)
    assert launch.wait(timeout=30) == 0, procs.log(launch)
    assert (run / 'bag.1' / 'metadata.yaml').exists(), procs.log(launch)
    assert not (run / 'bag' / 'metadata.yaml').exists()
    res = run_tool('agvpm_bringup.tools.bag', 'recover', str(run / 'bag'))
    assert res.returncode == 0, res.stdout + res.stderr
    for bag in ('bag', 'bag.1'):  # read with rosbags, an independent reader
        assert _bag_messages(run / bag).get('/platform/status'), f'{bag}: nothing recorded'


if __name__ == '__main__':
    sys.exit(subprocess.call([sys.executable, '-m', 'pytest', '-s', __file__]))
