"""Benchmark of ``agvpm record``: a 1 kHz publisher process sends the suite's per-command set
(3 AGV setpoints + 3 torques + 3 leg loads + 1 status + 1 platform command = 11 messages per
tick) for ~20 s to the recorder process; prints messages/s written and drops (published vs
recorded, per topic, from the publisher's own counts and the finished bag).

Run: ``source env.sh && python bench/bench_recorder.py [--duration 20] [--rate 1000]
[--reference]``. ``--reference`` adds a minimal subscriber process (takes the raw messages,
writes nothing) that tells a loss upstream of the recorder (publisher, transport, a starved
machine) from one in the recorder: a sequence number both miss never reached either process.
Exit status 1 when the recorder dropped anything.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import time

TOPICS = {
    **{f'/agv{i}/setpoint': 'agvpm_msgs/msg/AgvSetpoint' for i in (1, 2, 3)},
    **{f'/agv{i}/torque': 'agvpm_msgs/msg/AgvTorque' for i in (1, 2, 3)},
    **{f'/agv{i}/leg_load': 'agvpm_msgs/msg/LegLoad' for i in (1, 2, 3)},
    '/platform/status': 'agvpm_msgs/msg/MotionBaseStatus',
    '/platform/command': 'agvpm_msgs/msg/PlatformCommand',
}


def publisher(rate: float, duration: float, wait: float, depth: int, subscribers: int) -> int:
    """Publish the 11-message set at ``rate`` Hz on an absolute schedule; print JSON counts."""
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from agvpm_bringup.tools.rosutil import message_class

    rclpy.init()
    node = Node('agvpm_bench_publisher')
    qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
    pubs = []
    for topic, type_name in TOPICS.items():
        msg = message_class(type_name)()
        if hasattr(msg, 'agv'):
            msg.agv = int(topic[4])
        pubs.append((node.create_publisher(type(msg), topic, qos), msg))
    deadline = time.monotonic() + wait
    while time.monotonic() < deadline and min(
            p.get_subscription_count() for p, _ in pubs) < subscribers:
        time.sleep(0.05)
    time.sleep(1.0)  # let the subscribers' readers match the writers too
    sent = dict.fromkeys(TOPICS, 0)
    period = 1.0 / rate
    n_ticks = int(round(duration * rate))
    late = 0
    t0 = time.monotonic()
    clock = node.get_clock()
    for k in range(n_ticks):
        delay = t0 + k * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif delay < -period:
            late += 1
        stamp = clock.now().to_msg()
        for (pub, msg), topic in zip(pubs, TOPICS, strict=True):
            msg.header.stamp = stamp
            if topic == '/platform/command':
                msg.pose.position.x = k * 1e-3
            pub.publish(msg)
            sent[topic] += 1
    elapsed = time.monotonic() - t0
    time.sleep(0.5)  # reliable delivery of the tail
    node.destroy_node()
    rclpy.try_shutdown()
    print(json.dumps({'sent': sent, 'elapsed': elapsed, 'late_ticks': late}), flush=True)
    return 0


def reference_subscriber() -> int:
    """Take every message of the 11 topics raw, write nothing; on SIGINT print, per topic, the
    publisher sequence numbers that never arrived."""
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    from agvpm_bringup.tools.rosutil import message_class

    stop = []
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    node = Node('agvpm_bench_reference')
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    subs = [(topic, message_class(t), node.create_subscription(
        message_class(t), topic, lambda _m: None, qos, raw=True)) for topic, t in TOPICS.items()]
    ws = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0, node.context.handle)
    seqs: dict[str, set[int]] = {topic: set() for topic in TOPICS}
    while not stop:
        ws.clear_entities()
        for _topic, _cls, sub in subs:
            ws.add_subscription(sub.handle)
        ws.wait(100_000_000)
        ready = set(ws.get_ready_entities('subscription'))
        for topic, cls, sub in subs:
            if sub.handle.pointer in ready:
                while (taken := sub.handle.take_message(cls, True)) is not None:
                    seqs[topic].add(int(taken[1]['publication_sequence_number']))
    node.destroy_node()
    rclpy.try_shutdown()
    print(json.dumps({t: sorted(set(range(1, max(s) + 1)) - s) if s else None
                      for t, s in seqs.items()}), flush=True)
    return 0


def _read_bag(bag: pathlib.Path) -> tuple[dict[str, int], int, int, dict[str, list[int]]]:
    """Messages per topic, first and last log time [ns], and the publisher sequence numbers
    missing on each topic (the recorder stores them as the MCAP sequence)."""
    from mcap.reader import make_reader

    counts: dict[str, int] = {}
    seqs: dict[str, set[int]] = {}
    first, last = math.inf, 0
    for path in sorted(bag.glob('*.mcap')):
        with open(path, 'rb') as f:
            for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
                seqs.setdefault(channel.topic, set()).add(message.sequence)
                first = min(first, message.log_time)
                last = max(last, message.log_time)
    missing = {t: sorted(set(range(1, max(s) + 1)) - s) for t, s in seqs.items()}
    return counts, int(first) if counts else 0, last, missing


def _load() -> str:
    try:
        return ' '.join(pathlib.Path('/proc/loadavg').read_text().split()[:3])
    except OSError:
        return '?'


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=20.0, help='publishing time [s]')
    parser.add_argument('--rate', type=float, default=1000.0, help='ticks per second [Hz]')
    parser.add_argument('--depth', type=int, default=100,
                        help='history depth of the publishers (suite contract: 100)')
    parser.add_argument('--reference', action='store_true',
                        help='also run a minimal reference subscriber')
    parser.add_argument('--publisher', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--reference-subscriber', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--subscribers', type=int, default=1, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.publisher:
        return publisher(args.rate, args.duration, 30.0, args.depth, args.subscribers)
    if args.reference_subscriber:
        return reference_subscriber()

    env = dict(os.environ)
    env.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    load_before = _load()
    with tempfile.TemporaryDirectory(prefix='agvpm_bench_') as tmp:
        bag = pathlib.Path(tmp) / 'bench'
        rec_log = open(pathlib.Path(tmp) / 'recorder.log', 'w+')  # noqa: SIM115
        rec = subprocess.Popen([sys.executable, '-m', 'agvpm_bringup.tools.record', '-o',
                                str(bag), *TOPICS], env=env, stdout=rec_log,
                               stderr=subprocess.STDOUT, start_new_session=True)
        ref = None
        if args.reference:
            ref = subprocess.Popen([sys.executable, __file__, '--reference-subscriber'],
                                   env=env, stdout=subprocess.PIPE, text=True,
                                   start_new_session=True)
        pub = subprocess.run([sys.executable, __file__, '--publisher', '--rate', str(args.rate),
                              '--duration', str(args.duration), '--depth', str(args.depth),
                              '--subscribers', '2' if ref else '1'],
                             env=env, capture_output=True, text=True,
                             timeout=args.duration + 90)
        time.sleep(1.0)
        os.killpg(rec.pid, signal.SIGINT)
        _, status, usage = os.wait4(rec.pid, 0)
        rec_rc = os.waitstatus_to_exitcode(status)
        ref_missing = None
        if ref is not None:
            os.killpg(ref.pid, signal.SIGINT)
            out, _ = ref.communicate(timeout=30)
            ref_missing = json.loads(out.strip().splitlines()[-1])
        rec_log.seek(0)
        rec_text = rec_log.read()
        if pub.returncode != 0 or not pub.stdout.strip():
            print('publisher failed:\n' + pub.stderr, file=sys.stderr)
            return 2
        report = json.loads(pub.stdout.strip().splitlines()[-1])
        counts, first, last, missing = _read_bag(bag)
        size = sum(p.stat().st_size for p in bag.glob('*.mcap'))
    sent = report['sent']
    drops = {t: sent[t] - counts.get(t, 0) for t in TOPICS}
    total_sent, total_rec = sum(sent.values()), sum(counts.values())
    span = (last - first) * 1e-9
    cpu = usage.ru_utime + usage.ru_stime
    print(f'load average before/after: {load_before} / {_load()} ({os.cpu_count()} CPUs)')
    print(f'publisher: {total_sent} messages in {report["elapsed"]:.2f} s '
          f'({total_sent / report["elapsed"]:.0f}/s), ticks more than a period late: '
          f'{report["late_ticks"]}')
    print(f'recorder:  {total_rec} messages written over {span:.2f} s '
          f'({total_rec / span if span else 0:.0f}/s), file {size / 1e6:.2f} MB, '
          f'CPU {cpu:.2f} s ({100 * cpu / max(span, 1e-9):.0f}% of one core over the run), '
          f'exit {rec_rc}')
    print(f'drops:     {total_sent - total_rec} '
          + ('(none)' if not any(drops.values()) else json.dumps(
              {t: n for t, n in drops.items() if n})))
    gaps = {t: m[:8] for t, m in missing.items() if m}
    if gaps:
        print(f'  missing sequence numbers (first 8): {json.dumps(gaps)}')
    if ref_missing is not None:
        ref_lost = sum(len(m or []) for m in ref_missing.values())
        both = sum(len(set(m or []) & set(missing.get(t, []))) for t, m in ref_missing.items())
        print(f'reference subscriber: {ref_lost} missing; {both} of the recorder\'s '
              'drops were missed by the reference too (lost before either process)')
    if rec_rc != 0:
        print(rec_text, file=sys.stderr)
    return 0 if total_sent == total_rec and rec_rc == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
