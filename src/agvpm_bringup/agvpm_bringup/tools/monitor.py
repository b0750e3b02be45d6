"""``agvpm monitor``: a live terminal view of the motion base, a few times a second.

Usage: ``agvpm monitor [--rate 4] [--plain] [--once [--wait 3]] [--color auto|always|never]``.

Shows, per AGV, the latest ``/agv<i>/torque`` (drive and steer torque [N m]),
``/agv<i>/setpoint`` (mode, steer angle [deg], drive rate [rad/s]) and ``/agv<i>/leg_load``
(required friction mu, normal force [N], leg elevation [deg]), the message rate [Hz] and age
[s] of those topics and of the driver's ``/agv<i>/odom``; and for the platform the
``/platform/status`` state, reason and counters, the ``/platform/command`` rate and the
``/platform/tracking_error`` of the closed loop. Rates are over the last 2 s of arrivals;
ages are since the last arrival (wall clock).

On a terminal the view is redrawn in place (ANSI). With ``--plain``, or when stdout is not a
terminal, one snapshot is printed per refresh; ``--once`` listens for ``--wait`` seconds,
prints one snapshot and exits (status 1 when nothing at all arrived).
"""

from __future__ import annotations

import argparse
import collections
import itertools
import dataclasses
import datetime
import math
import os
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from typing import IO, Any

AGVS = (1, 2, 3)
RATE_WINDOW = 2.0  # [s] arrivals over which the message rate is measured
STALE_AGE = 1.0  # [s] a value older than this (and 3 periods) is shown as stale
AGV_TOPICS = ('setpoint', 'torque', 'leg_load', 'odom')
PLATFORM_TOPICS = ('status', 'command', 'tracking_error')
SETPOINT_MODES = {0: 'TRACK', 1: 'HOLD', 2: 'STOP'}
STATUS_STATES = {0: 'OK', 1: 'LIMITED', 2: 'REJECTED', 3: 'STOPPED', 4: 'FAULT'}
_STATE_COLOUR = {'OK': '32', 'LIMITED': '33', 'REJECTED': '31', 'STOPPED': '33',
                 'FAULT': '1;31', 'TRACK': '32', 'HOLD': '33', 'STOP': '33'}


@dataclasses.dataclass
class TopicStats:
    """Arrivals of one topic: the latest message, a count, recent arrival times (and the
    header stamps of messages that have one)."""

    last: Any = None
    count: int = 0
    arrivals: collections.deque[float] = dataclasses.field(
        default_factory=lambda: collections.deque(maxlen=20000))
    stamps: collections.deque[float | None] = dataclasses.field(
        default_factory=lambda: collections.deque(maxlen=20000))

    def add(self, msg: Any, now: float) -> None:
        """Record ``msg`` arriving at monotonic time ``now`` [s]."""
        self.last = msg
        self.count += 1
        self.arrivals.append(now)
        header = getattr(msg, 'header', None)
        stamp = getattr(header, 'stamp', None)
        self.stamps.append(None if stamp is None else stamp.sec + stamp.nanosec * 1e-9)
        while self.arrivals and self.arrivals[0] < now - RATE_WINDOW:
            self.arrivals.popleft()
            self.stamps.popleft()

    def rate(self, now: float) -> float | None:
        """Messages per second over those that arrived in the last ``RATE_WINDOW`` s [Hz];
        None with fewer than two. Measured over their arrival times, or over their header
        stamps when they all have increasing ones spanning at least half the arrivals' time:
        the messages queued until a subscription is matched arrive in one burst (arrival
        times made a 50 Hz topic look like 30 kHz then), while the setpoints of a base at
        rest arrive at 10 Hz with stamps 1 us apart (the held time; stamps made that
        100 kHz)."""
        recent = [k for k, t in enumerate(self.arrivals) if t >= now - RATE_WINDOW]
        if len(recent) < 2:
            return None
        t0, t1 = self.arrivals[recent[0]], self.arrivals[recent[-1]]
        stamps = [self.stamps[k] for k in recent]
        first, last = stamps[0], stamps[-1]
        if first is not None and last is not None and None not in stamps and \
                last - first >= 0.5 * (t1 - t0) and last > first \
                and all(b >= a for a, b in itertools.pairwise(stamps)):
            return (len(recent) - 1) / (last - first)
        return (len(recent) - 1) / (t1 - t0) if t1 > t0 else None

    def age(self, now: float) -> float | None:
        """Time since the last arrival [s]; None before the first."""
        return now - self.arrivals[-1] if self.arrivals else None

    def stale(self, now: float) -> bool:
        """True when nothing arrived for ``STALE_AGE`` s and three periods (or ever)."""
        age = self.age(now)
        if age is None:
            return True
        rate = self.rate(now)
        return age > max(STALE_AGE, 3.0 / rate if rate else 0.0)


class MonitorState:
    """What the monitor has heard, keyed by topic name (no ROS here: fed by callbacks)."""

    def __init__(self, agvs: Sequence[int] = AGVS) -> None:
        self.agvs = tuple(agvs)
        self.topics: dict[str, TopicStats] = {}
        for i in self.agvs:
            for t in AGV_TOPICS:
                self.topics[f'/agv{i}/{t}'] = TopicStats()
        for t in PLATFORM_TOPICS:
            self.topics[f'/platform/{t}'] = TopicStats()

    def callback(self, topic: str, clock: Callable[[], float] = time.monotonic
                 ) -> Callable[[Any], None]:
        stats = self.topics[topic]
        return lambda msg: stats.add(msg, clock())

    def received(self) -> int:
        return sum(s.count for s in self.topics.values())


def _paint(text: str, code: str | None, colour: bool) -> str:
    return f'\x1b[{code}m{text}\x1b[0m' if colour and code else text


def _num(value: float | None, fmt: str, width: int) -> str:
    if value is None:
        return '-'.rjust(width)
    if not math.isfinite(value):
        return ('inf' if value > 0 else '-inf' if value < 0 else 'nan').rjust(width)
    return format(value, fmt).rjust(width)


def _rate_age(stats: TopicStats, now: float, width: int, colour: bool) -> str:
    rate, age = stats.rate(now), stats.age(now)
    if age is None:
        return _paint('never'.rjust(width), '2', colour)
    text = f'{_num(rate, ".1f", 0)} | {age:.2f}'.rjust(width)
    return _paint(text, '31' if stats.stale(now) else None, colour)


def render(state: MonitorState, now: float, *, colour: bool = False,
           header: str = '') -> list[str]:
    """The view as lines of text.

    Parameters
    ----------
    state : MonitorState
        Messages heard so far.
    now : float
        Current monotonic time [s], the reference of rates and ages.
    colour : bool
        Use ANSI colours (state names, stale values).
    header : str
        First line (e.g. the wall-clock time and ROS domain).
    """
    lines = [header] if header else []
    t = state.topics
    status_stats = t['/platform/status']
    st = status_stats.last
    if st is None:
        lines.append('platform   state: no /platform/status yet')
    else:
        name = STATUS_STATES.get(int(st.state), f'state {st.state}')
        stale = ' (stale)' if status_stats.stale(now) else ''
        lines.append(f'platform   state {_paint(name, _STATE_COLOUR.get(name), colour)}{stale}'
                     f'   reason: {st.reason or "-"}   code: {st.code or "-"}')
        lines.append(f'           commands {st.commands_received} (rejected '
                     f'{st.commands_rejected})   max mu {_num(st.max_friction_required, ".3f", 0)}'
                     f'   min leg elevation '
                     f'{_num(math.degrees(st.min_leg_elevation), ".1f", 0)} deg')
    te = t['/platform/tracking_error'].last
    if te is not None:
        err = (f'{te.position_error_norm * 1e3:.2f} mm, '
               f'{math.degrees(te.rotation_error_norm):.3f} deg'
               if te.converged else 'forward kinematics did not converge')
        lines.append(f'           tracking error {err}')
    rates = '   '.join(f'{name} [Hz | s] {_rate_age(t["/platform/" + name], now, 0, colour)}'
                       for name in PLATFORM_TOPICS)
    lines.append(f'           {rates}')
    lines.append('')

    w = 17
    cols = [f'agv{i}' for i in state.agvs]
    lines.append(' ' * 21 + ''.join(c.rjust(w) for c in cols))

    def row(label: str, cell: Callable[[int], str]) -> None:
        lines.append(label.ljust(21) + ''.join(cell(i) for i in state.agvs))

    def field(topic: str, get: Callable[[Any], float], fmt: str) -> Callable[[int], str]:
        def cell(i: int) -> str:
            stats = t[f'/agv{i}/{topic}']
            if stats.last is None:
                return '-'.rjust(w)
            text = _num(get(stats.last), fmt, w)
            return _paint(text, '2', colour) if stats.stale(now) else text
        return cell

    def mode(i: int) -> str:
        sp = t[f'/agv{i}/setpoint'].last
        if sp is None:
            return '-'.rjust(w)
        name = SETPOINT_MODES.get(int(sp.mode), f'mode {sp.mode}')
        return _paint(name.rjust(w), _STATE_COLOUR.get(name), colour)

    row('mode', mode)
    row('drive torque [N m]', field('torque', lambda m: m.drive_torque, '+.4e'))
    row('steer torque [N m]', field('torque', lambda m: m.steer_torque, '+.4e'))
    row('steer angle [deg]', field('setpoint', lambda m: math.degrees(m.steer_angle), '+.2f'))
    row('drive rate [rad/s]', field('setpoint', lambda m: m.drive_rate, '+.3f'))
    row('mu [1]', field('leg_load', lambda m: m.friction_required, '.3f'))
    row('normal force [N]', field('leg_load', lambda m: m.normal_force, '.3f'))
    row('leg elevation [deg]', field('leg_load', lambda m: math.degrees(m.leg_elevation),
                                     '.2f'))
    def rate_cell(topic: str) -> Callable[[int], str]:
        return lambda i: _rate_age(t[f'/agv{i}/{topic}'], now, w, colour)

    for topic in AGV_TOPICS:
        row(f'{topic} [Hz | s]', rate_cell(topic))
    return lines


def _header() -> str:
    now = datetime.datetime.now(datetime.UTC).strftime('%Y-%m-%d %H:%M:%S UTC')
    return f'agvpm monitor   {now}   ROS_DOMAIN_ID {os.environ.get("ROS_DOMAIN_ID", "0")}'


class Screen:
    """Writes views: in place on a terminal (ANSI), else one snapshot after another."""

    def __init__(self, out: IO[str], in_place: bool) -> None:
        self.out = out
        self.in_place = in_place
        self.first = True

    def show(self, lines: list[str]) -> None:
        if self.in_place:
            cols = shutil.get_terminal_size().columns
            rows = shutil.get_terminal_size().lines
            text = '\x1b[?25l\x1b[2J' if self.first else ''
            text += '\x1b[H' + ''.join(_clip(x, cols) + '\x1b[K\n' for x in lines[:rows - 1])
            self.out.write(text + '\x1b[J')
        else:
            self.out.write(('' if self.first else '\n') + '\n'.join(lines) + '\n')
        self.first = False
        self.out.flush()

    def close(self) -> None:
        if self.in_place and not self.first:
            self.out.write('\x1b[?25h')
            self.out.flush()


def _clip(line: str, cols: int) -> str:
    """Cut a line to ``cols`` visible characters (ANSI sequences do not count)."""
    out, visible, k = [], 0, 0
    while k < len(line):
        if line[k] == '\x1b':
            end = line.find('m', k)
            end = len(line) - 1 if end < 0 else end
            out.append(line[k:end + 1])
            k = end + 1
            continue
        if visible >= cols:
            break
        out.append(line[k])
        visible += 1
        k += 1
    return ''.join(out) + ('\x1b[0m' if '\x1b' in line else '')


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='agvpm monitor', description=__doc__.splitlines()[0])
    parser.add_argument('--rate', type=float, default=4.0, help='refreshes per second')
    parser.add_argument('--plain', action='store_true',
                        help='print one snapshot per refresh instead of redrawing in place')
    parser.add_argument('--once', action='store_true',
                        help='listen for --wait s, print one snapshot and exit')
    parser.add_argument('--wait', type=float, default=3.0,
                        help='with --once: how long to listen [s] (default 3: discovery of '
                             'a whole suite can take seconds on a busy machine)')
    parser.add_argument('--color', '--colour', choices=('auto', 'always', 'never'),
                        default='auto', help='ANSI colours (auto: on a terminal)')
    args = parser.parse_args(argv)
    if args.rate <= 0.0 or args.wait < 0.0:
        print('agvpm monitor: --rate must be positive and --wait not negative', file=sys.stderr)
        return 2
    out = sys.stdout
    tty = out.isatty()
    colour = args.color == 'always' or (args.color == 'auto' and tty
                                        and not os.environ.get('NO_COLOR'))

    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from agvpm_agv.nodes.common import make_executor
    from agvpm_msgs.msg import (AgvSetpoint, AgvTorque, LegLoad, MotionBaseStatus,
                                PlatformCommand, TrackingError)

    types = {'setpoint': AgvSetpoint, 'torque': AgvTorque, 'leg_load': LegLoad,
             'odom': Odometry, 'status': MotionBaseStatus, 'command': PlatformCommand,
             'tracking_error': TrackingError}
    state = MonitorState()
    rclpy.init()
    node = Node('agvpm_monitor')
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    for topic in state.topics:
        node.create_subscription(types[topic.rsplit('/', 1)[1]], topic, state.callback(topic),
                                 qos)
    executor = make_executor()  # the EventsExecutor: ~40 us per message, 9 topics at 1 kHz
    executor.add_node(node)
    screen = Screen(out, in_place=tty and not args.plain and not args.once)
    status = 0
    try:
        if args.once:
            deadline = time.monotonic() + args.wait
            while (remaining := deadline - time.monotonic()) > 0:
                executor.spin_once(timeout_sec=min(remaining, 0.1))
            screen.show(render(state, time.monotonic(), colour=colour, header=_header()))
            status = 0 if state.received() else 1
        else:
            period = 1.0 / args.rate
            next_t = time.monotonic()
            while rclpy.ok():
                while (remaining := next_t - time.monotonic()) > 0:
                    executor.spin_once(timeout_sec=remaining)
                screen.show(render(state, time.monotonic(), colour=colour, header=_header()))
                next_t += period
                if next_t < time.monotonic():  # fell behind (e.g. suspended): do not race
                    next_t = time.monotonic() + period
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except BrokenPipeError:
        status = 0
    finally:
        screen.close()
        node.destroy_node()  # (no executor.shutdown(): the EventsExecutor's blocks)
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
