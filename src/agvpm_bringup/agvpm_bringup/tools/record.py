"""``agvpm record``: record topics to a rosbag2 bag (MCAP storage), like ``ros2 bag record``.

Usage: ``agvpm record [-o DIR] [--all | TOPIC ...] [--split-size MB] [--split-duration S]``.
Without topics it records every topic of the suite contract that appears in the graph; with
``--all`` every (non-hidden) topic. Types and offered QoS come from the graph, which is polled
every 0.5 s for topics that appear later. The bag is ``DIR/<name of DIR>_<i>.mcap`` plus
``DIR/metadata.yaml`` (default ``DIR``: ``runs/<UTC time>/bag``); see
:mod:`agvpm_bringup.tools.bagio` for the format. Ctrl-C or SIGTERM finishes the bag; after a
SIGKILL or a power loss at most the last 0.5 s are lost, and ``agvpm bag recover DIR`` makes
the file complete again.

Times: log time = receive time (the DDS reception timestamp, system clock); publish time =
``header.stamp`` for types whose first field is a ``std_msgs/Header`` with a non-zero stamp
(read straight from the CDR bytes), else the DDS source timestamp (what rosbag2 stores as
send time), else the receive time.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import pathlib
import signal
import struct
import sys
import time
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
from agvpm_bringup.tools.rosutil import message_class

# Every topic of the suite contract (suite.md), recorded by default when it appears.
SUITE_TOPICS = (
    '/platform/command', '/platform/pose', '/platform/status', '/platform/markers',
    '/platform/realized', '/platform/tracking_error', '/diagnostics', '/clock',
    *(f'/agv{i}/{name}' for i in (1, 2, 3)
      for name in ('setpoint', 'torque', 'leg_load', 'odom', 'joint_states')),
)
DISCOVERY_PERIOD = 0.5  # s
WAIT_TIMEOUT_NS = 100_000_000  # longest wait for messages before chunk and signal checks
SUBSCRIPTION_DEPTH = 1000  # reader-side history: absorbs ~1 s of a 1 kHz topic during a stall


def profile_dict(p: QoSProfile) -> dict[str, Any]:
    """An rclpy QoS profile as rosbag2 stores it (see :mod:`agvpm_bringup.tools.bagio.qos`)."""
    return bagqos.profile(
        history=p.history.name.lower(), depth=p.depth,
        reliability=p.reliability.name.lower(), durability=p.durability.name.lower(),
        deadline_ns=p.deadline.nanoseconds, lifespan_ns=p.lifespan.nanoseconds,
        liveliness=p.liveliness.name.lower(),
        liveliness_lease_duration_ns=p.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=p.avoid_ros_namespace_conventions)


def request_qos(offers: list[QoSProfile]) -> QoSProfile:
    """The subscription QoS that matches every offer (rosbag2's ``adapt_request_to_offers``):
    reliable only if all publishers are, transient-local only if all are; keep-last, deep."""
    reliable = bool(offers) and all(p.reliability == ReliabilityPolicy.RELIABLE for p in offers)
    latched = bool(offers) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=SUBSCRIPTION_DEPTH,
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

    The messages are taken straight from the subscriptions' wait set, every ready subscription
    drained in one pass, instead of through an rclpy executor: the executor's per-message
    dispatch (a Python task and callback per message) cost about twice the CPU of this loop in
    a 1 kHz x 11 topic trial, and that margin is what keeps a two-core machine from dropping
    messages. It is the mechanism of ``rclpy.wait_for_message`` (``_rclpy.WaitSet``,
    ``take_message``).

    Parameters
    ----------
    node : rclpy.node.Node
        The recorder node.
    writer : BagWriter
        Open bag.
    topics : list of str or None
        Topic names to record; None: every non-hidden topic.
    """

    def __init__(self, node: Node, writer: BagWriter, topics: list[str] | None) -> None:
        self.node = node
        self.writer = writer
        self.wanted = None if topics is None else set(topics)
        self.recorded: list[_Recorded] = []
        self.skipped: set[str] = set()
        self._wait_set: Any = None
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
            sub = self.node.create_subscription(cls, name, _ignore, request_qos(offers),
                                                raw=True)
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

    def _publish_time(self, rec: _Recorded, data: bytes, info: dict[str, Any], now: int) -> int:
        if rec.has_header and len(data) >= 12:
            sec, nsec = (self._header if data[1] == 1 else self._header_be).unpack_from(data, 4)
            if sec > 0 or (sec == 0 and nsec > 0):
                return sec * 1_000_000_000 + nsec
        return int(info.get('source_timestamp') or now)

    def drain(self, timeout_ns: int = WAIT_TIMEOUT_NS) -> int:
        """Wait up to ``timeout_ns`` for messages, write all that are there; returns how many."""
        if not self.recorded:
            time.sleep(timeout_ns * 1e-9)
            return 0
        if self._wait_set is None:
            self._wait_set = _rclpy.WaitSet(len(self.recorded), 0, 0, 0, 0, 0,
                                            self.node.context.handle)
        ws = self._wait_set
        ws.clear_entities()
        for rec in self.recorded:
            ws.add_subscription(rec.subscription.handle)
        ws.wait(timeout_ns)
        ready = set(ws.get_ready_entities('subscription'))
        batch = []
        for rec in self.recorded:
            handle = rec.subscription.handle
            if handle.pointer not in ready:
                continue
            while (taken := handle.take_message(rec.cls, True)) is not None:
                data, info = taken
                now = time.time_ns()
                log_time = int(info.get('received_timestamp') or now)
                batch.append((log_time, rec, data, info, now))
        batch.sort(key=lambda item: item[0])
        write = self.writer.write
        for log_time, rec, data, info, now in batch:
            write(rec.topic_id, log_time, self._publish_time(rec, data, info, now), data,
                  int(info.get('publication_sequence_number') or 0))
        return len(batch)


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
    # the file, instead of a KeyboardInterrupt landing in the middle of a write.
    stop = {'signal': 0}

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        if stop['signal']:
            raise KeyboardInterrupt  # second signal: give up waiting
        stop['signal'] = signum

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = Node('agvpm_recorder')
    recorder = Recorder(node, writer, topics)
    print(f'agvpm record: writing {output}', file=sys.stderr, flush=True)
    status = 0
    try:
        next_discovery = 0.0
        while not stop['signal'] and rclpy.ok():
            if time.monotonic() >= next_discovery:
                recorder.discover()
                next_discovery = time.monotonic() + DISCOVERY_PERIOD
            recorder.drain()
            writer.tick()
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
        node.destroy_node()
        rclpy.try_shutdown()
    print(f'agvpm record: {writer.message_count} messages on {len(recorder.recorded)} topics '
          f'in {output}', file=sys.stderr)
    return status


if __name__ == '__main__':
    sys.exit(main())
