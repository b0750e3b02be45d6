"""Helpers for the agvpm system tests: an isolated ROS domain per test run and managed
subprocesses that are always cleaned up.

The test process and every process it starts use the DDS transport ``agvpm launch`` gives
the suite (:func:`agvpm_bringup.tools.launch.dds_environment`): UDP on the loopback interface
only, without Fast DDS's shared memory, unless ``AGVPM_DDS_TRANSPORT=shm``.
"""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping

ROOT = pathlib.Path(__file__).resolve().parents[1]

# One ROS domain per pytest run (two runs on one machine never hear each other), and only
# loopback discovery; the suite's DDS transport (set before any participant of this process
# exists: Fast DDS reads its profile once per process).
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 101))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


def _dds_environment(env: Mapping[str, str]) -> dict[str, str]:
    from agvpm_bringup.tools.launch import dds_environment
    return dds_environment(env)[0]


os.environ.update(_dds_environment(os.environ))


class Procs:
    """Start processes in their own process group; kill every one at teardown.

    By default a process's output goes to a log file (a pipe nobody reads would fill up and
    block a long-running process); :meth:`log` reads it back.
    """

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen[str]] = []
        self.logs: dict[int, pathlib.Path] = {}
        self.tmp = pathlib.Path(tempfile.mkdtemp(prefix='agvpm_test_'))

    def start(self, args: list[str], **kw: object) -> subprocess.Popen[str]:
        log = None
        if 'stdout' not in kw:
            log = self.tmp / f'{len(self.procs)}_{pathlib.Path(args[-1]).name[:40]}.log'
            kw['stdout'] = open(log, 'w')  # noqa: SIM115 -- closed with the process
        kw.setdefault('stderr', subprocess.STDOUT)
        if kw.get('env') is not None:
            # an environment of the caller's, e.g. a copy of this one with other transport or
            # discovery settings: the suite's DDS transport derived again for it
            kw['env'] = _dds_environment(kw['env'])  # type: ignore[arg-type]
        proc = subprocess.Popen(args, text=True, start_new_session=True, **kw)  # type: ignore[call-overload]
        self.procs.append(proc)
        if log is not None:
            self.logs[proc.pid] = log
        return proc

    def log(self, proc: subprocess.Popen[str]) -> str:
        """Everything the process has printed so far (when it logs to a file)."""
        path = self.logs.get(proc.pid)
        return path.read_text(errors='replace') if path else ''

    def python(self, module: str, *args: str, **kw: object) -> subprocess.Popen[str]:
        return self.start([sys.executable, '-m', module, *args], **kw)

    def stop_all(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 5.0
        for proc in self.procs:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                proc.wait()


class CpuSteal:
    """Share of this machine's CPU time the hypervisor gave to others (``steal`` in
    /proc/stat) since construction: ``CpuSteal().fraction()`` after a run. On the shared
    virtual machines the tests run on it reaches 30-50 % while the suite is busy, and a
    process then loses the CPU for up to about a second, which no code of ours can prevent."""

    def __init__(self) -> None:
        self.start = self._read()

    @staticmethod
    def _read() -> tuple[int, int]:
        try:
            with open('/proc/stat') as fh:
                fields = [int(v) for v in fh.readline().split()[1:]]
        except (OSError, ValueError):
            return 0, 0
        steal = fields[7] if len(fields) > 7 else 0
        return steal, sum(fields[:8])

    def fraction(self) -> float:
        steal, total = self._read()
        d_total = total - self.start[1]
        return (steal - self.start[0]) / d_total if d_total > 0 else 0.0


class RosProbe:
    """A node in the test process that records messages of given topics (spun in a thread).

    ``probe.messages[topic]`` is the list of (receive time [s], message) in arrival order.
    """

    def __init__(self, topics: dict[str, type], name: str = 'agvpm_test_probe') -> None:
        import threading

        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.messages: dict[str, list[tuple[float, object]]] = {t: [] for t in topics}
        self.lock = threading.Lock()
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.subscriptions = {
            topic: self.node.create_subscription(cls, topic, self._cb(topic), qos)
            for topic, cls in topics.items()}
        # the suite's executor (agvpm_agv.nodes.common.make_executor): several times cheaper
        # per message than the SingleThreadedExecutor, so that a probe in a test process
        # that shares two loaded cores keeps up with the suite's topics
        if os.environ.get('AGVPM_EXECUTOR', 'events').strip().lower() == 'single':
            self.executor = SingleThreadedExecutor(context=self.context)
        else:
            from rclpy.experimental import EventsExecutor
            self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.running = True
        self.thread.start()

    def _cb(self, topic: str):  # type: ignore[no-untyped-def]
        def on_msg(msg: object) -> None:
            with self.lock:
                self.messages[topic].append((time.monotonic(), msg))
        return on_msg

    def _spin(self) -> None:
        while self.running:
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 -- context shut down while spinning
                if not self.running:
                    return
                raise

    def count(self, topic: str) -> int:
        with self.lock:
            return len(self.messages[topic])

    def get(self, topic: str) -> list[object]:
        with self.lock:
            return [m for _, m in self.messages[topic]]

    def wait_for(self, predicate, timeout: float) -> bool:  # type: ignore[no-untyped-def]
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.05)
        return bool(predicate())

    def wait_matched(self, topics, timeout: float) -> bool:  # type: ignore[no-untyped-def]
        """Wait until each of ``topics`` has a publisher matched with the probe's reader.

        The DDS match, not the ROS graph: a publisher the graph already lists may not be
        matched yet, and what it publishes before the match never reaches the probe (a
        maneuver started then loses the first setpoints of some topics)."""
        subs = [self.subscriptions[t] for t in topics]
        return self.wait_for(lambda: all(s.get_publisher_count() > 0 for s in subs), timeout)

    def close(self) -> None:
        import rclpy
        self.running = False
        self.thread.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def stamp_ns(stamp: object) -> int:
    """builtin_interfaces/Time -> ns."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)  # type: ignore[attr-defined]
