"""``agvpm record``: record topics to a rosbag2 bag (MCAP storage), like ``ros2 bag record``.

Usage: ``agvpm record [-o DIR] [--all | TOPIC ...] [--split-size MB] [--split-duration S]
[--queue-depth N]``. Without topics it records every topic of the suite contract that appears
in the graph; with ``--all`` every (non-hidden) topic. Types and offered QoS come from the
graph, which is polled every 0.2 s for topics that appear later. The bag is
``DIR/<name of DIR>_<i>.mcap`` plus ``DIR/metadata.yaml`` (default ``DIR``:
``runs/<UTC time>/bag``); see :mod:`agvpm_bringup.tools.bagio` for the format.

Each subscription matches the offers (reliable if every publisher is, transient-local if every
one is) with a keep-last history of ``--queue-depth`` messages (default 5000, 5 s of a 1 kHz
topic), so that a recorder starved of CPU falls behind instead of losing messages. What it
cannot help is a publisher whose own history is shallower than a stall of the whole recorder
process (DDS threads included) is long: a reliable keep-last writer drops what the reader has
not acknowledged once it is ``depth`` messages behind.

Ctrl-C or SIGTERM writes what is still queued and finishes the bag, within 10 s (a second
signal cuts it short; shortly after a stall it waits 3.5 s for the publishers' repairs). After
a SIGKILL or a power loss at most the last 0.5 s of what had been taken are lost, and
``agvpm bag recover DIR`` makes the file complete again.

Times: log time = receive time (the DDS reception timestamp, system clock); publish time =
``header.stamp`` for types whose first field is a ``std_msgs/Header`` with a non-zero stamp
(read straight from the CDR bytes), else the DDS source timestamp (what rosbag2 stores as
send time), else the receive time.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import datetime
import math
import pathlib
import signal
import struct
import sys
import threading
import time
from collections.abc import Callable
from types import FrameType
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
from rclpy.signals import SignalHandlerOptions
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden

from agvpm_bringup.tools.bagio import BagError, msgdef, qos as bagqos
from agvpm_bringup.tools.bagio.metadata import TopicMeta
from agvpm_bringup.tools.bagio.writer import BagWriter
from agvpm_bringup.tools.rosutil import RECORDER_NAME, message_class

# Every topic of the suite contract (suite.md), recorded by default when it appears.
SUITE_TOPICS = (
    '/platform/command', '/platform/pose', '/platform/status', '/platform/markers',
    '/platform/realized', '/platform/tracking_error', '/diagnostics', '/clock',
    *(f'/agv{i}/{name}' for i in (1, 2, 3)
      for name in ('setpoint', 'torque', 'leg_load', 'odom', 'joint_states')),
)
DISCOVERY_PERIOD = 0.2  # s
WAIT_TIMEOUT_NS = 100_000_000  # longest wait for messages before chunk and signal checks
# Reader-side history per topic [messages]: 5 s of a 1 kHz topic. What arrives while the
# recorder's Python thread does not run (its DDS threads receive and acknowledge it) waits
# here until the next take; a shallower history drops the oldest once the thread is that long
# without CPU, or when a transport hands over a stall's worth at once. 5000 is also the most
# Fast DDS keeps whatever the depth (its default resource limit max_samples; beyond it the
# reader refuses samples, which a keep-last publisher then drops once they leave its history).
SUBSCRIPTION_DEPTH = 5000
PASS_PERIOD = 0.005  # s, shortest time between passes: messages are taken in batches
TICK_EVERY = 512  # messages written between chunk-age checks within one pass
WRITE_SLICE = 0.02  # s, longest writing between two takes while a backlog is written
# Messages taken but not yet written, at most: ~20 s of the suite at 1 kHz, ~100 MB.
MAX_BACKLOG = 250_000
# s, longest time spent writing the queued messages after a stop: below the launcher's 10 s
# between SIGINT and SIGTERM, so that closing the bag starts before a SIGTERM comes (a
# publisher that goes on, one the launcher does not stop, keeps the final drain busy)
FINISH_TIMEOUT = 6.0
FINISH_IDLE_NS = 50_000_000  # a stop's final drain ends after this long without a message...
# ... or, within REPAIR_WINDOW [s] of a stall (the process did not run for STALL_GAP [s]), this
# long: what a reliable publisher sent while the recorder did not run comes again only after
# its next heartbeat (Fast DDS: every 3 s) once the publisher has gone quiet.
REPAIR_IDLE_NS = 3_500_000_000
GIVE_UP_SLICE = 0.1  # s, longest wait or write of the final drain between two checks
REPAIR_WINDOW = 10.0
STALL_GAP = 0.25


def profile_dict(p: QoSProfile) -> dict[str, Any]:
    """An rclpy QoS profile as rosbag2 stores it (see :mod:`agvpm_bringup.tools.bagio.qos`)."""
    return bagqos.profile(
        history=p.history.name.lower(), depth=p.depth,
        reliability=p.reliability.name.lower(), durability=p.durability.name.lower(),
        deadline_ns=p.deadline.nanoseconds, lifespan_ns=p.lifespan.nanoseconds,
        liveliness=p.liveliness.name.lower(),
        liveliness_lease_duration_ns=p.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=p.avoid_ros_namespace_conventions)


def request_qos(offers: list[QoSProfile], depth: int = SUBSCRIPTION_DEPTH) -> QoSProfile:
    """The subscription QoS that matches every offer (rosbag2's ``adapt_request_to_offers``):
    reliable only if all publishers are, transient-local only if all are; keep-last, deep."""
    reliable = bool(offers) and all(p.reliability == ReliabilityPolicy.RELIABLE for p in offers)
    latched = bool(offers) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


@dataclasses.dataclass
class _Recorded:
    topic: str
    topic_id: int
    cls: Any
    subscription: Any
    has_header: bool


class Recorder:
    """Subscribes (raw) to the selected topics as they appear and writes what arrives.

    The messages are taken straight from the subscriptions (``take_message`` in a loop until
    each is empty, the mechanism of ``rclpy.wait_for_message``) instead of through an rclpy
    executor, whose per-message dispatch (a Python task and callback per message) cost several
    times the CPU of this loop in ``bench/bench_recorder.py`` (1 kHz x 11 topics). A pass
    takes everything queued (about 6 us a message), sorts it by receive time onto an
    in-memory backlog, and then writes from the backlog for at most ``WRITE_SLICE`` (writing
    costs two to three times what taking does); the wait set is used only when there is
    nothing to take or write, and the main loop leaves at least ``PASS_PERIOD`` between busy
    passes, so the fixed cost of a pass is shared by tens of messages.

    What a starved recorder falls behind by is therefore held, taken and acknowledged, in its
    own memory (up to ``MAX_BACKLOG`` messages) rather than in the DDS histories, which Fast
    DDS caps at 5000 samples per subscription: the subscriptions only have to hold what
    arrives between two takes. The DDS threads receive and acknowledge meanwhile; only a stall
    of the whole process, DDS threads included, that outlasts a publisher's own history loses
    messages.

    Parameters
    ----------
    node : rclpy.node.Node
        The recorder node.
    writer : BagWriter
        Open bag.
    topics : list of str or None
        Topic names to record; None: every non-hidden topic.
    depth : int
        History depth of each subscription [messages].
    """

    def __init__(self, node: Node, writer: BagWriter, topics: list[str] | None,
                 depth: int = SUBSCRIPTION_DEPTH) -> None:
        self.node = node
        self.depth = depth
        self.writer = writer
        self.wanted = None if topics is None else set(topics)
        self.recorded: list[_Recorded] = []
        self.skipped: set[str] = set()
        self._wait_set: Any = None
        self._takers: list[tuple[Any, Any, int, bool]] = []
        # Taken, not yet written: (log time, topic id, data, publish time, sequence).
        self.backlog: collections.deque[tuple[int, int, bytes, int, int]] = collections.deque()
        self.max_backlog = MAX_BACKLOG
        self.stall_watch: StallWatch | None = None
        self._header = struct.Struct('<iI')
        self._header_be = struct.Struct('>iI')

    def discover(self) -> None:
        """Subscribe to every wanted topic that has a publisher and is not recorded yet."""
        known = {r.topic for r in self.recorded} | self.skipped
        for name, types in self.node.get_topic_names_and_types():
            if name in known or not types:
                continue
            if self.wanted is None:
                if topic_or_service_is_hidden(name):
                    continue
            elif name not in self.wanted:
                continue
            publishers = self.node.get_publishers_info_by_topic(name)
            if not publishers:
                continue  # only subscribers so far: no offer to adapt to yet
            self._add(name, str(types[0]), publishers, len(types))

    def _add(self, name: str, type_name: str, publishers: list[Any], n_types: int) -> None:
        log = self.node.get_logger()
        if n_types > 1:
            log.warning(f'{name} has several types; recording it as {type_name}')
        try:
            cls = message_class(type_name)
            definition = msgdef.full_definition(type_name)
        except (ValueError, LookupError) as exc:
            log.error(f'not recording {name}: {exc}')
            self.skipped.add(name)
            return
        offers = [p.qos_profile for p in publishers if p.topic_type == type_name]
        type_hash = next((str(p.topic_type_hash) for p in publishers
                          if p.topic_type == type_name and str(p.topic_type_hash)), '')
        try:
            sub = self.node.create_subscription(
                cls, name, _ignore, request_qos(offers, self.depth), raw=True)
        except Exception as exc:  # noqa: BLE001  (rclpy raises several kinds here)
            log.error(f'not recording {name}: cannot subscribe ({exc})')
            self.skipped.add(name)
            return
        topic_id = self.writer.add_topic(TopicMeta(
            name, type_name, definition, [profile_dict(p) for p in offers],
            type_hash or msgdef.type_hash(type_name)))
        fields = cls.get_fields_and_field_types()
        has_header = next(iter(fields.values()), '') == 'std_msgs/Header'
        self.recorded.append(_Recorded(name, topic_id, cls, sub, has_header))
        self._wait_set = None
        log.info(f'recording {name} [{type_name}]')

    def _take_all(self, now: int) -> int:
        """Move everything the subscriptions hold to the backlog, as ``(log time, topic id,
        data, publish time, sequence)`` sorted by log time; returns how many."""
        if len(self.backlog) >= self.max_backlog:
            return 0  # let the subscription histories fill (and then push back) instead
        batch: list[tuple[int, int, bytes, int, int]] = []
        append = batch.append
        header, header_be = self._header.unpack_from, self._header_be.unpack_from
        for take, cls, topic_id, has_header in self._takers:
            while (taken := take(cls, True)) is not None:
                data, info = taken
                log_time = info['received_timestamp'] or now
                stamp = 0
                if has_header and len(data) >= 12:
                    sec, nsec = (header if data[1] == 1 else header_be)(data, 4)
                    if sec >= 0:
                        stamp = sec * 1_000_000_000 + nsec
                append((log_time, topic_id, data, stamp or info['source_timestamp'] or log_time,
                        info['publication_sequence_number']))
        batch.sort(key=_first)
        self.backlog.extend(batch)
        return len(batch)

    def _write(self, budget: float) -> int:
        """Write from the backlog, oldest first, for about ``budget`` [s]; returns how many."""
        backlog, write, tick = self.backlog, self.writer.write, self.writer.tick
        deadline = time.monotonic() + budget
        n = 0
        while backlog:
            log_time, topic_id, data, publish_time, sequence = backlog.popleft()
            write(topic_id, log_time, publish_time, data, sequence)
            n += 1
            if not n % TICK_EVERY:
                tick()  # a long backlog takes a while: chunks still close in time
                if time.monotonic() >= deadline:
                    break
        return n

    def drain(self, timeout_ns: int = WAIT_TIMEOUT_NS, budget: float = WRITE_SLICE) -> int:
        """One pass: take every message the subscriptions hold (when there is none and no
        backlog, wait up to ``timeout_ns`` for one first), then write from the backlog for
        about ``budget`` [s]. Returns how many were written."""
        if not self.recorded:
            time.sleep(timeout_ns * 1e-9)
            return 0
        if self._wait_set is None:
            self._wait_set = _rclpy.WaitSet(len(self.recorded), 0, 0, 0, 0, 0,
                                            self.node.context.handle)
            self._takers = [(r.subscription.handle.take_message, r.cls, r.topic_id,
                             r.has_header) for r in self.recorded]
        if not self._take_all(time.time_ns()) and not self.backlog and timeout_ns > 0:
            ws = self._wait_set
            ws.clear_entities()
            for rec in self.recorded:
                ws.add_subscription(rec.subscription.handle)
            ws.wait(timeout_ns)
            self._take_all(time.time_ns())
        return self._write(budget)

    def finish(self, timeout: float = FINISH_TIMEOUT,
               give_up: Callable[[], bool] = lambda: False) -> int:
        """Write the backlog and what is still queued (the last messages before a stop),
        waiting for more while it keeps coming (and, shortly after a stall, for the
        publishers' repairs), at most ``timeout`` [s] and until ``give_up()`` (checked at
        least every GIVE_UP_SLICE s); returns how many were written."""
        start = time.monotonic()
        deadline = start + timeout
        stalled = self.stall_watch is not None and \
            start - self.stall_watch.last_stall < REPAIR_WINDOW
        idle = (REPAIR_IDLE_NS if stalled else FINISH_IDLE_NS) * 1e-9
        total = 0
        last = start   # when something was last written
        while not give_up():
            now = time.monotonic()
            if now >= deadline or now - last >= idle:
                break
            n = self.drain(int(min(idle - (now - last), GIVE_UP_SLICE) * 1e9),
                           min(GIVE_UP_SLICE, deadline - now))
            self.writer.tick()
            if n:
                total += n
                last = time.monotonic()
        if self.backlog:
            self.node.get_logger().error(
                f'stopped with {len(self.backlog)} messages not written (no time left)')
        return total


class StallWatch:
    """A helper thread that notices when the process did not run: it sleeps ``period`` [s] at
    a time, and a wake-up more than ``gap`` [s] late is a stall (``last_stall``, monotonic
    [s]). It holds the GIL only for a moment, so a long pass of the main thread does not count
    as a stall, while a starved or stopped process does."""

    def __init__(self, period: float = 0.05, gap: float = STALL_GAP) -> None:
        self.period = period
        self.gap = gap
        self.last_stall = -math.inf
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='record-stall', daemon=True)
        self._thread.start()

    def _run(self) -> None:
        before = time.monotonic()
        while not self._stop.wait(self.period):
            now = time.monotonic()
            if now - before > self.period + self.gap:
                self.last_stall = now
            before = now

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)


def _first(item: tuple[int, int, bytes, int, int]) -> int:
    return item[0]


def _ignore(_msg: object) -> None:
    """Callback of the raw subscriptions; never called (the recorder takes messages itself)."""


def default_output(now: datetime.datetime | None = None) -> pathlib.Path:
    """``runs/<UTC time>/bag`` relative to the working directory."""
    now = now or datetime.datetime.now(datetime.UTC)
    return pathlib.Path('runs') / now.strftime('%Y%m%dT%H%M%SZ') / 'bag'


def _topic_name(name: str) -> str:
    return name if name.startswith('/') else '/' + name


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='agvpm record', description=__doc__.splitlines()[0])
    parser.add_argument('topics', nargs='*',
                        help='topics to record (default: every topic of the suite contract)')
    parser.add_argument('-o', '--output', help='bag directory (default: runs/<UTC time>/bag)')
    parser.add_argument('-a', '--all', action='store_true', help='record every topic')
    parser.add_argument('--split-size', type=float, default=0.0,
                        help='start a new file after this many MB (10^6 bytes; 0: never)')
    parser.add_argument('--split-duration', type=float, default=0.0,
                        help='start a new file after this many seconds (0: never)')
    parser.add_argument('--chunk-interval', type=float, default=0.5,
                        help='close a chunk (and fsync) at least this often [s]')
    parser.add_argument('--queue-depth', type=int, default=SUBSCRIPTION_DEPTH,
                        help='history depth of each subscription [messages]')
    args = parser.parse_args(argv)
    if args.all and args.topics:
        parser.error('give topics or --all, not both')
    if args.split_size < 0 or args.split_duration < 0 or args.chunk_interval <= 0:
        parser.error('--split-size and --split-duration must be >= 0, --chunk-interval > 0')
    topics = None if args.all else [_topic_name(t) for t in args.topics] or list(SUITE_TOPICS)
    output = pathlib.Path(args.output) if args.output else default_output()
    try:
        writer = BagWriter(output, split_size=int(args.split_size * 1e6),
                           split_duration=args.split_duration,
                           chunk_interval=args.chunk_interval)
    except BagError as exc:
        print(f'agvpm record: {exc}', file=sys.stderr)
        return 2

    # SIGINT/SIGTERM only set a flag: the loop then stops at a message boundary and finishes
    # the file, instead of a KeyboardInterrupt landing in the middle of a write. A second one
    # gives up waiting for the last messages (within GIVE_UP_SLICE); none interrupts writing
    # or closing the file (SIGKILL ends the process, leaving what `agvpm bag recover` reads).
    stop = {'signal': 0, 'give_up': False}

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        if stop['signal']:
            stop['give_up'] = True  # a second signal: stop waiting for the last messages
        stop['signal'] = signum

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = Node(RECORDER_NAME)
    recorder = Recorder(node, writer, topics, args.queue_depth)
    recorder.stall_watch = StallWatch()
    print(f'agvpm record: writing {output}', file=sys.stderr, flush=True)
    status = 0
    try:
        next_discovery = 0.0
        while not stop['signal'] and rclpy.ok():
            started = time.monotonic()
            if started >= next_discovery:
                recorder.discover()
                next_discovery = time.monotonic() + DISCOVERY_PERIOD
            if recorder.drain() and not recorder.backlog:
                # Busy: let messages gather for a few ms, so that the cost of a pass is
                # shared by many (the subscriptions' histories hold them meanwhile).
                time.sleep(max(0.0, started + PASS_PERIOD - time.monotonic()))
            writer.tick()
        recorder.finish(give_up=lambda: stop['give_up'])
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (OSError, BagError) as exc:
        print(f'agvpm record: {exc}', file=sys.stderr)
        status = 1
    finally:
        try:
            writer.close()
        except (OSError, BagError) as exc:
            print(f'agvpm record: could not finish {output}: {exc}', file=sys.stderr)
            status = 1
        # the bag is whole: a later signal has nothing left to stop (and must not turn a
        # finished recording into a killed process at interpreter exit)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        recorder.stall_watch.stop()
        node.destroy_node()
        rclpy.try_shutdown()
    print(f'agvpm record: {writer.message_count} messages on {len(recorder.recorded)} topics '
          f'in {output}', file=sys.stderr)
    return status


if __name__ == '__main__':
    sys.exit(main())
