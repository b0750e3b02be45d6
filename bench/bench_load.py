"""Load benchmark of the running suite: commands at a high rate for a long time, recording on.

The suite is started with ``agvpm launch`` (controller, three drivers, observer, recorder) on
a ROS domain of its own. A command source (a separate process) publishes
``/platform/command`` at ``--rate`` Hz for ``--duration`` s: a back-and-forth of the paper's
maneuver-1 move (1 m, 1 m, 0.04 m in 2 s with 0.5 s rests, period 6 s), command k stamped
with its due time t0 + k / rate on the system clock and sent at that time (the send time is
noted too: a late source shows as lateness, the stamps stay regular as the move's samples).
A probe (another process) takes the three ``/agv<i>/setpoint``, ``/platform/command`` and
``/platform/status`` raw from a wait set and keeps, per message, the header stamp and the DDS
reception time. The benchmark itself only watches: every
``--sample-period`` s it reads each process's RSS and CPU time (psutil).

Reported:

* drops -- commands published vs received by the controller (its ``/platform/status``
  counter) vs setpoints of those commands at the probe vs setpoints and commands in the bag;
* memory -- RSS of every process at the start (after ``--warmup`` s) and at the end;
* latency -- from the command stamp to the arrival of the last of its three setpoints at the
  probe: median, p99 and max over the run and p99 per ``--window`` (default one minute); and
  the same from the command's send time (the suite alone, without the source's lateness);
* CPU -- per process, percent of one core over the run.

Usage: ``python bench/bench_load.py [--rate 1000] [--duration 600] [--no-record]
[--json FILE] [--keep DIR]``. The roles ``--role source`` and ``--role probe`` are the two
helper processes (started by the benchmark itself). :func:`run_suite` is shared with
``bench/bench_latency.py`` and ``test/test_load_smoke.py``.
"""

from __future__ import annotations

import argparse
import array
import dataclasses
import json
import math
import os
import pathlib
import re
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from typing import IO, Any

import numpy as np

AGVS = (1, 2, 3)
SETPOINTS = tuple(f'/agv{i}/setpoint' for i in AGVS)
COMMAND = '/platform/command'
STATUS = '/platform/status'
PERIOD = 6.0  # s, one back-and-forth of the benchmark move
READY = 'agvpm-bench ready'
SUITE = ('controller', 'agv1', 'agv2', 'agv3', 'observer', 'recorder')
_HEADER = struct.Struct('<iI')
_HEADER_BE = struct.Struct('>iI')


# -- helper processes ----------------------------------------------------------------------

def _stamp_of(data: bytes) -> int:
    """``header.stamp`` [ns] of a CDR message whose first field is a std_msgs/Header."""
    sec, nsec = (_HEADER if data[1] == 1 else _HEADER_BE).unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


def bench_trajectory(rate_hz: float) -> Any:
    """One period (PERIOD s, the last sample left out) of the benchmark move at ``rate_hz``.

    Returns an ``agvpm_kinematics.Trajectory``: the paper's maneuver-1 translation (1, 1,
    0.04) m from the paper's start pose in 2 s after 0.5 s at rest, 0.5 s at rest, then the
    same backwards; ending where it starts, so that periods can follow each other.
    """
    import agvpm_kinematics as kin
    from agvpm_bringup.config import SuiteConfig, default_params_file
    from agvpm_bringup.nodes.maneuver import back_and_forth

    mech = SuiteConfig.from_yaml(default_params_file()).chain.mechanism
    q0 = (0.0, 0.0, kin.height_for_leg_angle(mech))
    half = PERIOD / 2
    t = kin.sample_times(rate_hz, half)
    forward = kin.segment(t, 0.5, half - 0.5, q0, np.eye(3), (1.0, 1.0, 0.04), (0.0, 0.0, 0.0))
    both = back_and_forth(forward, 2)
    n = len(both.t) - 1
    return dataclasses.replace(both, **{f.name: getattr(both, f.name)[:n]
                                        for f in dataclasses.fields(both)})


def source_main(rate_hz: float, duration: float, out: pathlib.Path, wait: float,
                expect: int) -> int:
    """Publish commands at ``rate_hz`` for ``duration`` s (whole periods of the move), after
    ``expect`` subscriptions have matched (at most ``wait`` s); save the stamps to ``out``
    (.npy, int64 ns); print a JSON summary."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from agvpm_bringup.nodes.maneuver import trajectory_to_commands
    from agvpm_msgs.msg import PlatformCommand

    traj = bench_trajectory(rate_hz)
    msgs = trajectory_to_commands(traj, 0)
    periods = max(1, math.ceil(duration / PERIOD - 1e-9))
    count = periods * len(msgs)
    rclpy.init()
    node = rclpy.create_node('agvpm_bench_source')
    pub = node.create_publisher(PlatformCommand, COMMAND,
                                QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
    # every subscriber (controller, observer, probe, recorder) matched before the first
    deadline = time.monotonic() + wait
    while time.monotonic() < deadline and pub.get_subscription_count() < expect:
        time.sleep(0.05)
    time.sleep(1.0)
    stamps = array.array('q')
    sent = array.array('q')
    period_ns = 1e9 / rate_hz
    # the stamp of command k is its due time t0 + k / rate on the system clock (as the
    # maneuver publisher's); a late command keeps its stamp, its send time is noted apart
    t0 = time.monotonic_ns() + 100_000_000
    t0_wall = time.time_ns() + 100_000_000
    try:
        for k in range(count):
            offset = round(k * period_ns)
            due = t0 + offset
            while (remaining := due - time.monotonic_ns()) > 0:
                time.sleep(min(remaining * 1e-9, 0.05))
            msg = msgs[k % len(msgs)]
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t0_wall + offset,
                                                                    1_000_000_000)
            pub.publish(msg)
            stamps.append(t0_wall + offset)
            sent.append(time.time_ns())
    except KeyboardInterrupt:
        pass
    st = np.frombuffer(stamps, dtype=np.int64)
    np.save(out, np.stack([st, np.frombuffer(sent, dtype=np.int64)]))
    late = (np.frombuffer(sent, dtype=np.int64) - st) * 1e-9
    print(json.dumps({'published': len(stamps), 'planned': count,
                      'lateness_p99': float(np.percentile(late, 99)) if len(late) else 0.0,
                      'lateness_max': float(late.max()) if len(late) else 0.0}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def probe_main(out: pathlib.Path) -> int:
    """Take the setpoints and commands raw until SIGINT; save stamp and reception time of
    each (``out`` .npz: ``<topic>_stamp``, ``<topic>_recv`` [ns])."""
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    from agvpm_msgs.msg import AgvSetpoint, MotionBaseStatus, PlatformCommand

    stop = {'now': False}

    def on_signal(_signum: int, _frame: object) -> None:
        stop['now'] = True

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = rclpy.create_node('agvpm_bench_probe')
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10000,
                     reliability=ReliabilityPolicy.RELIABLE)
    topics = {**{t: AgvSetpoint for t in SETPOINTS}, COMMAND: PlatformCommand,
              STATUS: MotionBaseStatus}
    subs = {t: node.create_subscription(cls, t, lambda _m: None, qos, raw=True)
            for t, cls in topics.items()}
    data = {t: (array.array('q'), array.array('q')) for t in topics}
    statuses, status_ends = bytearray(), array.array('q')  # the raw status messages
    ws = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0, node.context.handle)
    print(READY, flush=True)
    while not stop['now']:
        ws.clear_entities()
        for sub in subs.values():
            ws.add_subscription(sub.handle)
        ws.wait(100_000_000)
        ready = set(ws.get_ready_entities('subscription'))
        for topic, sub in subs.items():
            if sub.handle.pointer not in ready:
                continue
            stamps, recv = data[topic]
            while (taken := sub.handle.take_message(topics[topic], True)) is not None:
                raw, info = taken
                stamps.append(_stamp_of(raw))
                recv.append(int(info.get('received_timestamp') or time.time_ns()))
                if topic == STATUS:
                    statuses.extend(raw)
                    status_ends.append(len(statuses))
    np.savez(out, status_raw=np.frombuffer(bytes(statuses), dtype=np.uint8),
             status_ends=np.frombuffer(status_ends, dtype=np.int64),
             **{f'{t}_{k}': np.frombuffer(a, dtype=np.int64)
                for t, (s, r) in data.items() for k, a in (('stamp', s), ('recv', r))})
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# -- processes of a run ----------------------------------------------------------------------

class Proc:
    """A child process in its own session, output to a log file."""

    def __init__(self, name: str, args: Sequence[str], log: pathlib.Path,
                 env: dict[str, str]) -> None:
        self.name = name
        self.log_path = log
        self._log: IO[str] = open(log, 'w')  # noqa: SIM115 -- closed in stop()
        self.popen = subprocess.Popen(list(args), stdout=self._log, stderr=subprocess.STDOUT,
                                      text=True, start_new_session=True, env=env)

    def log(self) -> str:
        return self.log_path.read_text(errors='replace')

    def wait_for(self, text: str, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.log():
                return True
            if self.popen.poll() is not None:
                return False
            time.sleep(0.1)
        return text in self.log()

    def stop(self, timeout: float = 30.0) -> int:
        if self.popen.poll() is None:
            try:
                os.killpg(self.popen.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
            try:
                self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait()
        self._log.close()
        return int(self.popen.returncode)


@dataclasses.dataclass
class Sample:
    """psutil readings of one process at one time."""

    t: float  # monotonic [s]
    rss: int  # [B]
    cpu: float  # user + system [s]


class Watcher:
    """psutil readings of named processes (``name -> pid``) on request."""

    def __init__(self) -> None:
        import psutil

        self._psutil = psutil
        self.procs: dict[str, Any] = {}
        self.samples: dict[str, list[Sample]] = {}

    def add(self, name: str, pid: int) -> None:
        try:
            self.procs[name] = self._psutil.Process(pid)
        except self._psutil.NoSuchProcess:
            return
        self.samples.setdefault(name, [])

    def sample(self) -> None:
        now = time.monotonic()
        for name, p in self.procs.items():
            try:
                with p.oneshot():
                    t = p.cpu_times()
                    self.samples[name].append(Sample(now, p.memory_info().rss,
                                                     t.user + t.system))
            except self._psutil.NoSuchProcess:
                pass

    def cpu_percent(self, name: str, start: float, end: float) -> float:
        """Percent of one core used by ``name`` between the samples nearest start and end."""
        s = self.samples.get(name, [])
        if len(s) < 2:
            return math.nan
        a = min(s, key=lambda x: abs(x.t - start))
        b = min(s, key=lambda x: abs(x.t - end))
        return 100.0 * (b.cpu - a.cpu) / (b.t - a.t) if b.t > a.t else math.nan

    def rss_at(self, name: str, t: float) -> float:
        s = self.samples.get(name, [])
        return min(s, key=lambda x: abs(x.t - t)).rss / 2**20 if s else math.nan


class Run:
    """The suite, the probe and the watcher of one benchmark run (a context manager)."""

    def __init__(self, workdir: pathlib.Path, *, record: bool, domain_id: int,
                 fastdds_profile: str | None = None, params: str | None = None) -> None:
        self.dir = workdir
        self.params = params
        self.record = record
        self.env = dict(os.environ)
        self.env['ROS_DOMAIN_ID'] = str(domain_id)
        self.env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        if fastdds_profile:
            # Fast DDS ignores a profile's transports with the LOCALHOST range; a profile
            # limited to the loopback interface with SUBNET and the static peer 127.0.0.1 keeps
            # the traffic on this machine all the same
            self.env.update(FASTRTPS_DEFAULT_PROFILES_FILE=str(fastdds_profile),
                            ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET', ROS_STATIC_PEERS='127.0.0.1')
        self.env['PYTHONUNBUFFERED'] = '1'
        self.procs: dict[str, Proc] = {}
        self.watcher = Watcher()
        self.sources: list[dict[str, Any]] = []

    def __enter__(self) -> Run:
        args = [sys.executable, '-m', 'agvpm_bringup.tools.launch', '--color', 'never',
                '--runs-dir', str(self.dir / 'runs')]
        if not self.record:
            args.append('--no-record')
        if self.params:
            args += ['--params', str(self.params)]
        self.procs['launch'] = Proc('launch', args, self.dir / 'launch.log', self.env)
        names = [n for n in SUITE if self.record or n != 'recorder']
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            pids = self.pids()
            if (all(n in pids for n in names)
                    and self.launch_log().count('waiting for setpoints') >= len(AGVS)
                    # the controller subscribes once its compiled chain is ready (numba's
                    # cache may be cold: up to a minute)
                    and 'waiting for /platform/command' in self.launch_log()):
                break
            if self.procs['launch'].popen.poll() is not None:
                raise RuntimeError('the launch ended:\n' + self.launch_log()[-3000:])
            time.sleep(0.2)
        else:
            raise RuntimeError('the suite did not come up in 120 s:\n'
                               + self.launch_log()[-3000:])
        self.probe = Proc('probe', [sys.executable, __file__, '--role', 'probe', '--out',
                                    str(self.dir / 'probe.npz')],
                          self.dir / 'probe.log', self.env)
        if not self.probe.wait_for(READY, 60):
            raise RuntimeError('the probe did not start:\n' + self.probe.log())
        self.procs['probe'] = self.probe
        for name, pid in self.pids().items():
            self.watcher.add(name, pid)
        self.watcher.add('launch', self.procs['launch'].popen.pid)
        self.watcher.add('probe', self.probe.popen.pid)
        time.sleep(2.0)  # discovery settles
        self.watcher.sample()
        return self

    def launch_log(self) -> str:
        return self.procs['launch'].log()

    def pids(self) -> dict[str, int]:
        return {n: int(p) for n, p in re.findall(r'started (\S+) \(pid (\d+)\)',
                                                 self.launch_log())}

    def commands(self, rate_hz: float, duration: float, sample_period: float,
                 on_sample: Callable[[], None] | None = None) -> dict[str, Any]:
        """Run the command source; sample the processes meanwhile. The source's summary with
        ``start``/``end`` (monotonic) and ``stamps`` (int64 ns) added."""
        k = len(self.sources)
        out = self.dir / f'stamps_{k}.npy'
        # the controller, the observer and the probe subscribe, and the recorder
        expect = 3 + int(self.record)
        src = Proc(f'source{k}', [sys.executable, __file__, '--role', 'source', '--rate',
                                  str(rate_hz), '--duration', str(duration), '--out', str(out),
                                  '--expect', str(expect)],
                   self.dir / f'source_{k}.log', self.env)
        self.watcher.add('source', src.popen.pid)
        self.watcher.sample()
        start = time.monotonic()
        next_sample = start + sample_period
        while src.popen.poll() is None:
            time.sleep(0.2)
            if time.monotonic() >= next_sample:
                self.watcher.sample()
                next_sample += sample_period
                if on_sample is not None:
                    on_sample()
            if self.procs['launch'].popen.poll() is not None:
                src.stop()
                raise RuntimeError('the suite died:\n' + self.launch_log()[-3000:])
        self.watcher.sample()
        end = time.monotonic()
        src.stop()
        lines = [ln for ln in src.log().splitlines() if ln.startswith('{')]
        if src.popen.returncode != 0 or not lines:
            raise RuntimeError('the command source failed:\n' + src.log()[-3000:])
        summary: dict[str, Any] = json.loads(lines[-1])
        both = np.load(out)
        summary.update(rate=rate_hz, start=start, end=end, stamps=both[0], sent=both[1])
        self.sources.append(summary)
        return summary

    def __exit__(self, *exc: object) -> None:
        self.probe_data = {}
        if 'probe' in self.procs:
            self.procs['probe'].stop()
            path = self.dir / 'probe.npz'
            if path.exists():
                with np.load(path) as z:
                    self.probe_data = {k: z[k] for k in z.files}
        if 'launch' in self.procs:
            self.procs['launch'].stop(timeout=60)

    def bag(self) -> pathlib.Path | None:
        bags = sorted((self.dir / 'runs').glob('*/bag'))
        return bags[-1] if bags else None


# -- analysis ----------------------------------------------------------------------------

def latencies(probe: dict[str, np.ndarray], stamps: np.ndarray, sent: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[int]]:
    """Per command (``stamps``, sent at ``sent`` [ns]) whose three setpoints reached the
    probe: its stamp and the latencies from the stamp and from the send time to the last of
    the three [s]; and the count of setpoints per AGV at the probe."""
    last = np.full(len(stamps), -1, dtype=np.int64)
    have = np.zeros(len(stamps), dtype=np.int64)
    counts = []
    order = np.argsort(stamps)
    sorted_stamps = stamps[order]
    for topic in SETPOINTS:
        st, rv = probe.get(f'{topic}_stamp', np.empty(0, np.int64)), probe.get(
            f'{topic}_recv', np.empty(0, np.int64))
        st, first = np.unique(st, return_index=True)
        rv = rv[first]
        k = np.searchsorted(sorted_stamps, st)
        ok = (k < len(sorted_stamps)) & (sorted_stamps[np.minimum(k, len(stamps) - 1)] == st)
        idx = order[k[ok]]
        counts.append(int(ok.sum()))
        have[idx] += 1
        last[idx] = np.maximum(last[idx], rv[ok])
    full = have == len(SETPOINTS)
    return (stamps[full], (last[full] - stamps[full]) * 1e-9, (last[full] - sent[full]) * 1e-9,
            counts)


def controller_counts(probe: dict[str, np.ndarray], start_ns: int, end_ns: int
                      ) -> tuple[int, int]:
    """Commands the controller received and rejected between two system times, from the
    ``commands_received``/``commands_rejected`` counters of the statuses at the probe."""
    from rclpy.serialization import deserialize_message

    from agvpm_msgs.msg import MotionBaseStatus

    stamps = probe.get(f'{STATUS}_stamp', np.empty(0, np.int64))
    ends = probe.get('status_ends', np.empty(0, np.int64))
    raw = probe.get('status_raw', np.empty(0, np.uint8)).tobytes()

    def counters_at(t_ns: int) -> tuple[int, int]:
        k = int(np.searchsorted(stamps, t_ns, side='right')) - 1
        if k < 0:
            return 0, 0
        begin = int(ends[k - 1]) if k > 0 else 0
        status = deserialize_message(raw[begin:int(ends[k])], MotionBaseStatus)
        return int(status.commands_received), int(status.commands_rejected)

    (r0, j0), (r1, j1) = counters_at(start_ns), counters_at(end_ns)
    return r1 - r0, j1 - j0


def bag_counts(bag: pathlib.Path, stamps: np.ndarray) -> dict[str, int]:
    """Messages of COMMAND and SETPOINTS in the bag stamped like one of ``stamps``."""
    from agvpm_bringup.tools.bagio.reader import Bag

    found: dict[str, list[int]] = {t: [] for t in (COMMAND, *SETPOINTS)}
    for topic, _log, _pub, data in Bag(bag).messages([COMMAND, *SETPOINTS]):
        found[topic].append(_stamp_of(data))
    return {t: int(np.isin(np.unique(np.array(v, dtype=np.int64)), stamps).sum())
            for t, v in found.items()}


def percentiles(x: np.ndarray) -> dict[str, float]:
    if len(x) == 0:
        return {'median': math.nan, 'p99': math.nan, 'max': math.nan}
    return {'median': float(np.median(x)), 'p99': float(np.percentile(x, 99)),
            'max': float(x.max())}


def _ms(x: float) -> str:
    return f'{x * 1e3:8.2f}'


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rate', type=float, default=1000.0, help='command rate [Hz]')
    parser.add_argument('--duration', type=float, default=600.0,
                        help='length [s], rounded up to whole periods of the move (6 s)')
    parser.add_argument('--window', type=float, default=60.0,
                        help='latency p99 per window of this length [s]')
    parser.add_argument('--warmup', type=float, default=10.0,
                        help='RSS at the start: this long after the first command [s]')
    parser.add_argument('--sample-period', type=float, default=5.0,
                        help='psutil readings every this many seconds [s]')
    parser.add_argument('--no-record', action='store_true', help='run without the recorder')
    parser.add_argument('--domain-id', type=int, default=1 + os.getpid() % 101)
    parser.add_argument('--json', metavar='FILE', help='write the results as JSON')
    parser.add_argument('--keep', metavar='DIR',
                        help='work in DIR and keep it (logs, bag, probe data)')
    parser.add_argument('--role', choices=('source', 'probe'), help=argparse.SUPPRESS)
    parser.add_argument('--out', help=argparse.SUPPRESS)
    parser.add_argument('--wait', type=float, default=30.0, help=argparse.SUPPRESS)
    parser.add_argument('--expect', type=int, default=1, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role == 'source':
        return source_main(args.rate, args.duration, pathlib.Path(args.out), args.wait,
                           args.expect)
    if args.role == 'probe':
        return probe_main(pathlib.Path(args.out))

    workdir = pathlib.Path(args.keep or tempfile.mkdtemp(prefix='agvpm_bench_load_'))
    workdir.mkdir(parents=True, exist_ok=True)
    try:
        results = run_load(workdir, args.rate, args.duration, record=not args.no_record,
                           window=args.window, warmup=args.warmup,
                           sample_period=args.sample_period, domain_id=args.domain_id)
    finally:
        if not args.keep:
            shutil.rmtree(workdir, ignore_errors=True)
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


def run_load(workdir: pathlib.Path, rate: float, duration: float, *, record: bool,
             window: float, warmup: float, sample_period: float, domain_id: int
             ) -> dict[str, Any]:
    """One load run; prints the tables and returns the results (JSON-ready)."""
    with Run(workdir, record=record, domain_id=domain_id) as run:
        print(f'load: {rate:g} Hz for {duration:g} s (whole {PERIOD:g} s periods), recording '
              f'{"on" if record else "off"}, ROS domain {domain_id}; work dir {workdir}',
              flush=True)
        src = run.commands(rate, duration, sample_period)
        time.sleep(2.0)  # the last setpoints arrive
    stamps = src['stamps']
    cmd_t, lat, lat_sent, at_probe = latencies(run.probe_data, stamps, src['sent'])
    bag = run.bag()
    recorded = bag_counts(bag, stamps) if bag is not None else {}
    published = int(src['published'])
    received, rejected = controller_counts(run.probe_data, int(stamps[0]) - 500_000_000,
                                           int(stamps[-1]) + 1_000_000_000)
    counts = {'published': published, 'controller_received': received,
              'controller_rejected': rejected,
              'commands_at_probe': int(np.isin(np.unique(run.probe_data.get(
                  f'{COMMAND}_stamp', np.empty(0, np.int64))), stamps).sum()),
              **{f'setpoints_at_probe_agv{i}': c for i, c in zip(AGVS, at_probe, strict=True)},
              'commands_recorded': recorded.get(COMMAND, -1),
              **{f'setpoints_recorded_agv{i}': recorded.get(t, -1)
                 for i, t in zip(AGVS, SETPOINTS, strict=True)}}
    # latency per window of command time
    t_rel = (cmd_t - stamps[0]) * 1e-9
    windows = []
    for w in range(max(1, math.ceil((stamps[-1] - stamps[0]) * 1e-9 / window))):
        sel = (t_rel >= w * window) & (t_rel < (w + 1) * window)
        windows.append({'start': w * window, 'n': int(sel.sum()), **percentiles(lat[sel])})
    # memory and CPU
    w = run.watcher
    t_start = src['start'] + warmup
    memory = {name: {'start_MiB': w.rss_at(name, t_start), 'end_MiB': w.rss_at(name, src['end'])}
              for name in w.samples if name != 'source'}
    cpu = {name: w.cpu_percent(name, src['start'], src['end']) for name in w.samples}
    results = {'rate': rate, 'duration': (stamps[-1] - stamps[0]) * 1e-9, 'record': record,
               'counts': counts, 'latency': percentiles(lat),
               'latency_from_send': percentiles(lat_sent), 'windows': windows,
               'memory': memory, 'cpu_percent': cpu,
               'source_lateness_p99': src['lateness_p99'],
               'source_lateness_max': src['lateness_max'], 'load_average': os.getloadavg()}
    print_load(results)
    return results


def print_load(r: dict[str, Any]) -> None:
    c = r['counts']
    print(f'\nrun: {r["rate"]:g} Hz, {r["duration"]:.1f} s of commands, recording '
          f'{"on" if r["record"] else "off"}; load average at the end '
          + ', '.join(f'{x:.2f}' for x in r['load_average']))
    print('counts (messages stamped like a published command):')
    for key, value in c.items():
        drop = '' if key in ('published', 'controller_rejected') or value < 0 else \
            f'   ({c["published"] - value} fewer than published)'
        print(f'  {key:<26} {value:9d}{drop}')
    lat = r['latency']
    print(f'latency command stamp -> last of the 3 setpoints at the probe [ms]: median '
          f'{_ms(lat["median"])}, p99 {_ms(lat["p99"])}, max {_ms(lat["max"])}')
    ls = r['latency_from_send']
    print(f'        command sent  -> last of the 3 setpoints at the probe [ms]: median '
          f'{_ms(ls["median"])}, p99 {_ms(ls["p99"])}, max {_ms(ls["max"])}')
    print('  per window:   start [s]       n   median      p99      max   [ms]')
    for win in r['windows']:
        print(f'              {win["start"]:9.0f} {win["n"]:7d} {_ms(win["median"])} '
              f'{_ms(win["p99"])} {_ms(win["max"])}')
    print('memory RSS [MiB] at the start and the end, CPU [% of one core]:')
    for name in sorted(r['cpu_percent']):
        m = r['memory'].get(name, {'start_MiB': math.nan, 'end_MiB': math.nan})
        print(f'  {name:<11} {m["start_MiB"]:8.1f} {m["end_MiB"]:8.1f} '
              f'({m["end_MiB"] - m["start_MiB"]:+6.1f})   CPU {r["cpu_percent"][name]:6.1f}')
    print(f'command source lateness: p99 {r["source_lateness_p99"] * 1e3:.2f} ms, max '
          f'{r["source_lateness_max"] * 1e3:.2f} ms', flush=True)


if __name__ == '__main__':
    sys.exit(main())
