"""Benchmark of ``agvpm record``: a 1 kHz publisher process sends the suite's per-command set
(3 AGV setpoints + 3 torques + 3 leg loads + 1 status + 1 platform command = 11 messages per
tick) for ~20 s to the recorder process; prints messages/s written, the recorder's CPU (per
message and per thread) and drops (published vs recorded, per topic, from the publisher's own
counts and the finished bag, with the runs of missing sequence numbers).

Run: ``source env.sh && python bench/bench_recorder.py [--duration 20] [--rate 1000]
[--depth 100] [--queue-depth N] [--stall S [--stall-at T]] [--reference]``. ``--depth`` is the
publishers' history depth (the suite's publishers use 100), ``--queue-depth`` the recorder's
subscription depth. ``--stall`` stops the recorder process (SIGSTOP, every thread) for S
seconds: the worst case of a CPU stall, which only a publisher history of more than S x rate
messages survives. ``--reference`` adds a minimal subscriber process (takes the raw messages,
writes nothing) that tells a loss upstream of the recorder (publisher, transport, a starved
machine) from one in the recorder: a sequence number both miss never reached either process.
The publisher waits (up to 10 s) until its tail is acknowledged before it leaves. Exit status
1 when the recorder dropped anything.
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
    from rclpy.duration import Duration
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
    max_lag = 0.0
    t0 = time.monotonic()
    clock = node.get_clock()
    print('publishing', flush=True)
    for k in range(n_ticks):
        delay = t0 + k * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif delay < -period:
            late += 1
            max_lag = max(max_lag, -delay)
        stamp = clock.now().to_msg()
        for (pub, msg), topic in zip(pubs, TOPICS, strict=True):
            msg.header.stamp = stamp
            if topic == '/platform/command':
                msg.pose.position.x = k * 1e-3
            pub.publish(msg)
            sent[topic] += 1
    elapsed = time.monotonic() - t0
    # Reliable delivery of the tail: a subscriber that is behind has it once acknowledged.
    acked = all(pub.wait_for_all_acked(Duration(seconds=10)) for pub, _ in pubs)
    node.destroy_node()
    rclpy.try_shutdown()
    print(json.dumps({'sent': sent, 'elapsed': elapsed, 'late_ticks': late,
                      'max_lag': max_lag, 'acked': acked}), flush=True)
    return 0


def reference_subscriber(depth: int) -> int:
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
    qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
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


def _runs(seqs: list[int]) -> list[str]:
    """Sorted sequence numbers as runs, e.g. ``['5', '9-12']``."""
    out: list[str] = []
    i = 0
    while i < len(seqs):
        j = i
        while j + 1 < len(seqs) and seqs[j + 1] == seqs[j] + 1:
            j += 1
        out.append(f'{seqs[i]}' if i == j else f'{seqs[i]}-{seqs[j]}')
        i = j + 1
    return out


def _thread_cpu(pid: int) -> dict[str, float]:
    """CPU time [s] of each thread of a process, summed by thread name (Linux /proc)."""
    out: dict[str, float] = {}
    tick = os.sysconf('SC_CLK_TCK')
    for task in pathlib.Path(f'/proc/{pid}/task').glob('*'):
        try:
            stat = (task / 'stat').read_text()
        except OSError:
            continue
        name = stat[stat.index('(') + 1:stat.rindex(')')]
        fields = stat[stat.rindex(')') + 2:].split()
        out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / tick
    return out


def _load() -> str:
    try:
        return ' '.join(pathlib.Path('/proc/loadavg').read_text().split()[:3])
    except OSError:
        return '?'


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=20.0, help='publishing time [s]')
    parser.add_argument('--rate', type=float, default=1000.0, help='ticks per second [Hz]')
    parser.add_argument('--depth', type=int, default=5000,
                        help='history depth of the publishers (the suite: 5000)')
    parser.add_argument('--queue-depth', type=int, default=None,
                        help='history depth of the subscriptions of the recorder and the '
                        'reference (default: the recorder\'s default; 5000 for the reference)')
    parser.add_argument('--reference', action='store_true',
                        help='also run a minimal reference subscriber')
    parser.add_argument('--stall', type=float, default=0.0, metavar='S',
                        help='stop the recorder process (SIGSTOP) for S seconds, all its '
                        'threads, DDS ones too: a CPU stall in the worst case [s]')
    parser.add_argument('--stall-at', type=float, default=5.0, metavar='T',
                        help='start the stall T seconds into the publishing [s]')
    parser.add_argument('--recorder-script', metavar='PY',
                        help='run this recorder script instead of agvpm_bringup.tools.record '
                        '(to compare versions)')
    parser.add_argument('--dds-transport', choices=('udp', 'shm'),
                        help='DDS transport, as agvpm launch gives the suite (default: '
                        'AGVPM_DDS_TRANSPORT, else udp: UDP on the loopback interface)')
    parser.add_argument('--publisher-profile', metavar='XML',
                        help='Fast DDS XML profile file for the publisher process only (e.g. '
                        'a shorter heartbeat period of its writers; replaces the udp one)')
    parser.add_argument('--publisher', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--reference-subscriber', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--subscribers', type=int, default=1, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.publisher:
        return publisher(args.rate, args.duration, 30.0, args.depth, args.subscribers)
    if args.reference_subscriber:
        return reference_subscriber(args.queue_depth)

    env = dict(os.environ)
    env.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 101))
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    from agvpm_bringup.tools.launch import dds_environment

    env, transport = dds_environment(env, args.dds_transport)
    pub_env = dict(env)
    if args.publisher_profile:
        pub_env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(pathlib.Path(args.publisher_profile))
    depth_args = [] if args.queue_depth is None else ['--queue-depth', str(args.queue_depth)]
    load_before = _load()
    with tempfile.TemporaryDirectory(prefix='agvpm_bench_') as tmp:
        bag = pathlib.Path(tmp) / 'bench'
        rec_log = open(pathlib.Path(tmp) / 'recorder.log', 'w+')  # noqa: SIM115
        recorder = ([args.recorder_script] if args.recorder_script
                    else ['-m', 'agvpm_bringup.tools.record'])
        rec = subprocess.Popen([sys.executable, *recorder, '-o', str(bag), *depth_args, *TOPICS],
                               env=env, stdout=rec_log, stderr=subprocess.STDOUT,
                               start_new_session=True)
        ref = None
        if args.reference:
            ref = subprocess.Popen([sys.executable, __file__, '--reference-subscriber',
                                    '--queue-depth', str(args.queue_depth or 5000)],
                                   env=env, stdout=subprocess.PIPE, text=True,
                                   start_new_session=True)
        pub = subprocess.Popen([sys.executable, __file__, '--publisher', '--rate',
                                str(args.rate), '--duration', str(args.duration), '--depth',
                                str(args.depth), '--subscribers', '2' if ref else '1'],
                               env=pub_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
        assert pub.stdout is not None
        first_line = pub.stdout.readline()
        started = first_line.strip() == 'publishing'
        if started and args.stall > 0:
            time.sleep(args.stall_at)
            os.killpg(rec.pid, signal.SIGSTOP)
            time.sleep(args.stall)
            os.killpg(rec.pid, signal.SIGCONT)
        pub_out, pub_err = pub.communicate(timeout=args.duration + 90)
        time.sleep(1.0)
        threads = _thread_cpu(rec.pid)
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
        if pub.returncode != 0 or not started or not pub_out.strip():
            print(f'publisher failed (exit {pub.returncode}):\n{first_line}{pub_out}{pub_err}',
                  file=sys.stderr)
            return 2
        report = json.loads(pub_out.strip().splitlines()[-1])
        counts, first, last, missing = _read_bag(bag)
        size = sum(p.stat().st_size for p in bag.glob('*.mcap'))
    sent = report['sent']
    drops = {t: sent[t] - counts.get(t, 0) for t in TOPICS}
    total_sent, total_rec = sum(sent.values()), sum(counts.values())
    span = (last - first) * 1e-9
    cpu = usage.ru_utime + usage.ru_stime
    print(f'load average before/after: {load_before} / {_load()} ({os.cpu_count()} CPUs); '
          f'DDS: {transport}')
    print(f'publisher: {total_sent} messages in {report["elapsed"]:.2f} s '
          f'({total_sent / report["elapsed"]:.0f}/s), ticks more than a period late: '
          f'{report["late_ticks"]}, longest lag {report["max_lag"] * 1e3:.0f} ms, all '
          f'acknowledged at the end: {report["acked"]}')
    print(f'recorder:  {total_rec} messages written over {span:.2f} s '
          f'({total_rec / span if span else 0:.0f}/s), file {size / 1e6:.2f} MB, '
          f'CPU {cpu:.2f} s ({100 * cpu / max(span, 1e-9):.0f}% of one core over the run, '
          f'{1e6 * cpu / max(total_rec, 1):.1f} us per message), peak RSS '
          f'{usage.ru_maxrss / 1024:.0f} MiB, '
          f'exit {rec_rc}')
    print('recorder threads (CPU s): ' + ', '.join(
        f'{name} {t:.2f}' for name, t in sorted(threads.items(), key=lambda kv: -kv[1])))
    print(f'drops:     {total_sent - total_rec} '
          + ('(none)' if not any(drops.values()) else json.dumps(
              {t: n for t, n in drops.items() if n})))
    gaps = {t: _runs(m)[:6] for t, m in missing.items() if m}
    if gaps:
        print(f'  missing sequence numbers (first 6 runs): {json.dumps(gaps)}')
    if ref_missing is not None:
        ref_lost = sum(len(m or []) for m in ref_missing.values())
        both = sum(len(set(m or []) & set(missing.get(t, []))) for t, m in ref_missing.items())
        print(f'reference subscriber: {ref_lost} missing; {both} of the recorder\'s '
              'drops were missed by the reference too (lost before either process)')
        ref_gaps = {t: _runs(m)[:6] for t, m in ref_missing.items() if m}
        if ref_gaps:
            print(f'  reference missing (first 6 runs): {json.dumps(ref_gaps)}')
    if rec_rc != 0:
        print(rec_text, file=sys.stderr)
    return 0 if total_sent == total_rec and rec_rc == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
