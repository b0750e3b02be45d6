"""``agvpm play``: replay a bag (rosbag2 directory with MCAP storage, or a ``.mcap`` file).

Usage: ``agvpm play BAG [--rate X] [--start-offset S] [--loop] [--topics T ...]
[--remap FROM:=TO ...] [--clock [HZ]] [--original-stamps] [--wait-subscribers S]
[--settle S] [--wait-nodes [NODE ...]]``.
Without ``--topics`` it replays the suite's input topics ``/platform/command``
(agvpm_msgs/msg/PlatformCommand) and ``/platform/pose`` (geometry_msgs/msg/PoseStamped) that
the bag holds. Messages go out with their original spacing: each one at
``t0 + (log_time - first log_time) / rate`` on the monotonic clock (an absolute schedule, so
sleep overshoot does not accumulate), ``t0`` shifted by the time spent paused. The recorded
bytes are published as they are, after checking that the recorded definition has the layout
of the installed type, except for ``header.stamp``: shifted so that the first message of the
replay is stamped with the current system time and the rest keep the recorded spacing (divided
by ``--rate``, later by the time spent paused; a loop's next pass starts from the current time
again). The controller refuses stamps that do not increase, so a bag replayed as recorded is
executed once per controller lifetime; ``--original-stamps`` publishes the recorded stamps
(also the default with ``--clock``, which publishes the bag time on ``/clock``,
rosgraph_msgs/msg/Clock, default 40 Hz, for nodes on ``use_sim_time``). When stdin is a
terminal, the space bar pauses and resumes.

Bags of this suite's recorder, of rosbag2 (mcap storage) and of ``rosbags`` are read; a
missing, empty, truncated, corrupt or wrong-type bag ends with a one-line error and status 1.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import os
import select
import struct
import sys
import time
from collections.abc import Iterator
from typing import Any

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from agvpm_bringup.tools.bagio import BagError, msgdef
from agvpm_bringup.tools.bagio.reader import Bag
from agvpm_bringup.tools.rosutil import (add_wait_arguments, message_class,
                                          wait_before_publishing)

# The suite's input topics (suite.md: published by "user / player") and their types.
DEFAULT_TOPICS = {
    '/platform/command': 'agvpm_msgs/msg/PlatformCommand',
    '/platform/pose': 'geometry_msgs/msg/PoseStamped',
}
PUBLISHER_DEPTH = 5000


@dataclasses.dataclass
class PlayTopic:
    """One topic to replay: where it was recorded, where it goes, its type and QoS offers."""

    topic: str
    target: str
    type_name: str
    cls: Any
    qos: list[dict[str, Any]]
    count: int
    has_header: bool
    publisher: Any = None


def _topic_name(name: str) -> str:
    return name if name.startswith('/') else '/' + name


def parse_remaps(items: list[str]) -> dict[str, str]:
    """``['/a:=/b', ...]`` -> ``{'/a': '/b'}``; ValueError on a malformed item."""
    out = {}
    for item in items:
        src, sep, dst = item.partition(':=')
        if not sep or not src or not dst:
            raise ValueError(f'--remap wants FROM:=TO, got {item!r}')
        out[_topic_name(src)] = _topic_name(dst)
    return out


def plan(bag: Bag, topics: list[str] | None, remaps: dict[str, str]) -> list[PlayTopic]:
    """Check the bag against the installed types and pick the topics to replay.

    Raises
    ------
    BagError
        Topic not in the bag, no messages, wrong or unknown type, recorded definition that
        does not serialize like the installed one, non-CDR encoding.
    """
    if topics is None:
        names = [t for t in DEFAULT_TOPICS if t in bag.topics]
        if not names:
            have = ', '.join(sorted(bag.topics)) or 'none'
            raise BagError(f'{bag.path}: none of {", ".join(DEFAULT_TOPICS)} in the bag '
                           f'(topics: {have}); give --topics')
    else:
        names = topics
        missing = [t for t in names if t not in bag.topics]
        if missing:
            have = ', '.join(sorted(bag.topics)) or 'none'
            raise BagError(f'{bag.path}: {", ".join(missing)} not in the bag (topics: {have})')
    out = []
    for name in names:
        info = bag.topics[name]
        meta = info.meta
        if info.conflict:
            raise BagError(f'{bag.path}: {name} {info.conflict}')
        target = remaps.get(name, name)
        expected = DEFAULT_TOPICS.get(target)
        if expected and meta.type != expected:
            raise BagError(f'{bag.path}: wrong type: {name} is {meta.type or "untyped"} in the '
                           f'bag, the suite expects {expected} on {target}')
        if meta.encoding != 'cdr':
            raise BagError(f'{bag.path}: {name} is encoded as {meta.encoding!r}, not cdr')
        try:
            cls = message_class(meta.type)
        except ValueError:
            raise BagError(f'{bag.path}: {name}: type {meta.type or "(none)"} is not '
                           'installed') from None
        if meta.schema_encoding == 'ros2msg' and meta.definition:
            try:
                same = msgdef.layout(meta.definition, meta.type) == \
                    msgdef.installed_layout(meta.type)
            except (ValueError, LookupError) as exc:
                raise BagError(f'{bag.path}: {name}: cannot check the recorded definition of '
                               f'{meta.type}: {exc}') from None
            if not same:
                raise BagError(f'{bag.path}: wrong type: the recorded definition of '
                               f'{meta.type} ({name}) differs from the installed one')
        else:
            print(f'agvpm play: warning: {name}: no ros2msg definition recorded; assuming it '
                  f'matches the installed {meta.type}', file=sys.stderr)
        fields = cls.get_fields_and_field_types()
        out.append(PlayTopic(name, target, meta.type, cls, meta.qos,
                             info.count, next(iter(fields.values()), '') == 'std_msgs/Header'))
    if sum(t.count for t in out) == 0:
        raise BagError(f'{bag.path}: no messages on {", ".join(t.topic for t in out)}')
    return out


def offer_qos(offers: list[dict[str, Any]]) -> QoSProfile:
    """Publisher QoS for a replayed topic: the recorded offers' reliability and durability when
    all publishers agreed (rosbag2's ``adapt_offer_to_recorded_offers``), else the suite's
    reliable/volatile; keep-last ``PUBLISHER_DEPTH``."""
    best_effort = bool(offers) and all(o.get('reliability') == 'best_effort' for o in offers)
    latched = bool(offers) and all(o.get('durability') == 'transient_local' for o in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=PUBLISHER_DEPTH,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class _Keyboard:
    """Space toggles pause when stdin is a terminal (cbreak mode, restored on exit)."""

    def __init__(self) -> None:
        self.enabled = False
        self._saved: Any = None
        try:
            if sys.stdin.isatty():
                import termios
                import tty

                self._saved = termios.tcgetattr(sys.stdin.fileno())
                tty.setcbreak(sys.stdin.fileno())
                self.enabled = True
        except (OSError, ValueError, ImportError):
            self.enabled = False

    def space_pressed(self) -> bool:
        if not self.enabled:
            return False
        pressed = False
        fd = sys.stdin.fileno()
        while select.select([fd], [], [], 0)[0]:
            ch = os.read(fd, 1)
            if not ch:
                self.enabled = False
                break
            pressed ^= ch == b' '
        return pressed

    def restore(self) -> None:
        if self._saved is not None:
            import termios

            with contextlib.suppress(OSError, ValueError):
                termios.tcsetattr(sys.stdin.fileno(), termios.TCSADRAIN, self._saved)
            self._saved = None


#: header.stamp (sec, nanosec) of a CDR message whose first field is a std_msgs/Header
_STAMP_LE, _STAMP_BE = struct.Struct('<iI'), struct.Struct('>iI')


class Player:
    """Publishes the planned topics on the absolute schedule of the bag's log times.

    Parameters
    ----------
    node : rclpy.node.Node
        The player node (publishers are created on it).
    bag : Bag
        The open bag.
    topics : list of PlayTopic
        From :func:`plan`.
    rate : float
        Playback speed factor (2: twice as fast) [1].
    start_offset : float
        Skip this much of the bag's beginning [s of bag time].
    loop : bool
        Start over at the end.
    clock_hz : float
        Publish ``/clock`` at this rate (0: not at all) [Hz].
    restamp : bool
        Shift ``header.stamp`` (see the module docstring); else publish the recorded one.
    """

    def __init__(self, node: Any, bag: Bag, topics: list[PlayTopic], rate: float = 1.0,
                 start_offset: float = 0.0, loop: bool = False, clock_hz: float = 0.0,
                 restamp: bool = False) -> None:
        self.node = node
        self.bag = bag
        self.topics = {t.topic: t for t in topics}
        self.rate = rate
        self.start_ns = bag.start_ns + int(start_offset * 1e9)
        self.loop = loop
        self.restamp = restamp
        self.published = 0
        self.paused = False
        self._paused_at = 0
        self.keyboard = _Keyboard()
        self._clock_pub = node.create_publisher(Clock, '/clock', 10) if clock_hz > 0 else None
        self._clock_period_ns = int(1e9 / clock_hz) if clock_hz > 0 else 0
        self._next_clock = 0
        for t in topics:
            t.publisher = node.create_publisher(t.cls, t.target, offer_qos(t.qos))
        # schedule: wall(ns) = t0 + (log - first) / rate; t0 moves on by the paused time
        self._t0 = 0
        self._first = self.start_ns
        # restamping: stamp = _stamp0 + (recorded - _recorded0) / rate + paused time; set at
        # the first stamped message of each pass
        self._stamp0: int | None = None
        self._recorded0 = 0
        self._paused_ns = 0

    def wait_for_subscribers(self, args: Any) -> None:
        """Wait as ``args`` (``--wait-subscribers``, ``--settle``, ``--wait-nodes``) say for
        the subscribers of every replayed topic and ``/clock`` (see
        ``rosutil.wait_before_publishing``)."""
        pubs = [(t.publisher, t.target) for t in self.topics.values()]
        if self._clock_pub is not None:
            pubs.append((self._clock_pub, '/clock'))
        wait_before_publishing(self.node, pubs, args, 'agvpm play', 'playing')

    def bag_time_ns(self, now_ns: int) -> int:
        """Bag time being replayed at monotonic time ``now_ns``."""
        return self._first + int((now_ns - self._t0) * self.rate)

    def _service(self, now_ns: int) -> None:
        if self.keyboard.space_pressed():
            self.paused = not self.paused
            print('agvpm play: [paused]' if self.paused else 'agvpm play: [running]',
                  file=sys.stderr, flush=True)
            if self.paused:
                self._paused_at = now_ns
            else:
                self._t0 += now_ns - self._paused_at
                self._paused_ns += now_ns - self._paused_at
        if self._clock_pub is not None and now_ns >= self._next_clock:
            bag_now = self.bag_time_ns(self._paused_at if self.paused else now_ns)
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(bag_now, 1_000_000_000)
            self._clock_pub.publish(msg)
            self._next_clock = now_ns + self._clock_period_ns

    def _wait_until(self, due_log_ns: int) -> None:
        while rclpy.ok():
            now = time.monotonic_ns()
            self._service(now)
            if self.paused:
                time.sleep(0.05)
                continue
            due = self._t0 + int((due_log_ns - self._first) / self.rate)
            remaining = due - now
            if remaining <= 0:
                return
            if self._clock_pub is not None:
                remaining = min(remaining, max(self._next_clock - now, 0))
            time.sleep(min(remaining * 1e-9, 0.05))

    def _restamped(self, data: bytes) -> bytes:
        """``data`` (a message whose first field is a std_msgs/Header) with its stamp
        shifted (see the module docstring); the rest of the bytes as they are."""
        if len(data) < 12:
            return data
        stamp = _STAMP_LE if data[1] == 1 else _STAMP_BE
        sec, nanosec = stamp.unpack_from(data, 4)
        recorded = sec * 1_000_000_000 + nanosec
        if self._stamp0 is None:
            self._stamp0, self._recorded0, self._paused_ns = time.time_ns(), recorded, 0
        shifted = self._stamp0 + round((recorded - self._recorded0) / self.rate) \
            + self._paused_ns
        out = bytearray(data)
        stamp.pack_into(out, 4, *divmod(shifted, 1_000_000_000))
        return bytes(out)

    def _messages(self) -> Iterator[tuple[str, int, int, bytes]]:
        return self.bag.messages(self.topics, self.start_ns)

    def run(self) -> int:
        """Replay (until the end, or forever with ``loop``); returns messages published."""
        try:
            while rclpy.ok():
                self._t0 = time.monotonic_ns()
                self._first = self.start_ns
                self._stamp0 = None
                for name, log_ns, _pub_ns, data in self._messages():
                    self._wait_until(log_ns)
                    if not rclpy.ok():
                        break
                    topic = self.topics[name]
                    if self.restamp and topic.has_header:
                        data = self._restamped(data)
                    topic.publisher.publish(data)
                    self.published += 1
                if not self.loop:
                    break
        finally:
            self.keyboard.restore()
        return self.published

    def drain(self, timeout: float = 2.0) -> None:
        """Wait until reliable subscribers acknowledged everything (at most ``timeout`` s)."""
        for t in self.topics.values():
            with contextlib.suppress(Exception):
                t.publisher.wait_for_all_acked(Duration(seconds=timeout))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='agvpm play', description=__doc__.splitlines()[0])
    parser.add_argument('bag', help='bag directory or .mcap file')
    parser.add_argument('--rate', type=float, default=1.0, help='speed factor (default 1)')
    parser.add_argument('--start-offset', type=float, default=0.0,
                        help='start this many seconds into the bag')
    parser.add_argument('--loop', action='store_true', help='start over at the end')
    parser.add_argument('--topics', nargs='+', help='topics to replay (default: '
                        + ', '.join(DEFAULT_TOPICS) + ')')
    parser.add_argument('--remap', action='append', default=[], metavar='FROM:=TO',
                        help='publish topic FROM on TO (repeatable)')
    parser.add_argument('--clock', type=float, nargs='?', const=40.0, default=0.0,
                        metavar='HZ', help='publish /clock with the bag time (default 40 Hz)')
    stamps = parser.add_mutually_exclusive_group()
    stamps.add_argument('--original-stamps', action='store_true',
                        help='publish the recorded header stamps (default with --clock); '
                        'else they are shifted to start at the current time')
    stamps.add_argument('--restamp', action='store_true',
                        help='shift the header stamps to start at the current time (the '
                        'default without --clock)')
    add_wait_arguments(parser, 10.0, 'the replay')
    args = parser.parse_args(argv)
    numbers = (args.rate, args.start_offset, args.clock, args.wait_subscribers, args.settle)
    if not all(math.isfinite(v) for v in numbers) or args.rate <= 0 or args.start_offset < 0 \
            or args.clock < 0 or args.wait_subscribers < 0 or args.settle < 0:
        parser.error('--rate must be finite and > 0; --start-offset, --clock, '
                     '--wait-subscribers, --settle finite and >= 0')
    try:
        remaps = parse_remaps(args.remap)
        bag = Bag(args.bag)
        topics = plan(bag, [_topic_name(t) for t in args.topics] if args.topics else None,
                      remaps)
        if bag.start_ns + int(args.start_offset * 1e9) > bag.end_ns:
            raise BagError(f'{bag.path}: --start-offset {args.start_offset} s is past the end '
                           f'({(bag.end_ns - bag.start_ns) * 1e-9:.3f} s)')
    except (BagError, ValueError) as exc:
        print(f'agvpm play: {exc}', file=sys.stderr)
        return 1

    rclpy.init()
    node = Node('agvpm_player')
    status = 0
    player = None
    start = time.monotonic()
    try:
        player = Player(node, bag, topics, rate=args.rate, start_offset=args.start_offset,
                        loop=args.loop, clock_hz=args.clock,
                        restamp=args.restamp or not (args.original_stamps or args.clock))
        player.wait_for_subscribers(args)
        if player.keyboard.enabled:
            print(f'agvpm play: playing {bag.path} ({sum(t.count for t in topics)} messages, '
                  f'{(bag.end_ns - bag.start_ns) * 1e-9:.1f} s); space pauses and resumes',
                  file=sys.stderr, flush=True)
        player.run()
        player.drain()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except BagError as exc:
        print(f'agvpm play: {exc}', file=sys.stderr)
        status = 1
    finally:
        if player is not None:
            player.keyboard.restore()
        node.destroy_node()
        rclpy.try_shutdown()
    if player is not None and status == 0:
        print(f'agvpm play: published {player.published} messages on {len(topics)} topics in '
              f'{time.monotonic() - start:.2f} s', file=sys.stderr)
    return status


if __name__ == '__main__':
    sys.exit(main())
