"""Latency of the running suite at 100, 500 and 1000 Hz commands.

The suite (``agvpm launch``: controller, three drivers, observer; ``--record`` adds the
recorder) runs on a ROS domain of its own. For each rate a command source publishes
``/platform/command`` for ``--duration`` s (rounded up to whole 6 s periods of the move of
``bench/bench_load.py``), each command stamped with the system time just before it is sent;
a probe process takes the three ``/agv<i>/setpoint`` raw and notes their DDS reception
times. Between the rates the controller comes to a soft stop on its command timeout and the
next rate blends back in.

Per rate: commands published, received by the controller (its status counters), commands
whose three setpoints reached the probe, dropped (published minus that); latency from the
command stamp (its due time) to the arrival of the last of the three setpoints (median, p99,
max), and the same from the command's send time; the CPU of every process (percent of one
core over the rate's run, psutil).

``--profile-controller N`` instead times the controller's command callback in this process
(no ROS graph needed, nothing published to anyone): N commands of the move at 1000 Hz fed to
``Controller.on_command``, wall and CPU time per command and the share of each stage.

Usage: ``python bench/bench_latency.py [--rates 100,500,1000] [--duration 30] [--record]
[--fastdds-profile XML] [--json FILE] | --profile-controller 5000``.
"""

from __future__ import annotations

import argparse
import collections
import functools
import json
import math
import os
import pathlib
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from typing import Any

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from bench_load import (  # noqa: E402  (the benchmark directory is not a package)
    PERIOD, Run, controller_counts, latencies, percentiles)

PROCESSES = ('controller', 'agv1', 'agv2', 'agv3', 'observer', 'recorder', 'launch', 'probe',
             'source')


def run_rates(workdir: pathlib.Path, rates: list[float], duration: float, *, record: bool,
              domain_id: int, pause: float = 3.0, fastdds_profile: str | None = None,
              params: str | None = None
              ) -> list[dict[str, Any]]:
    """One suite, the rates one after the other; a result per rate."""
    phases = []
    with Run(workdir, record=record, domain_id=domain_id,
             fastdds_profile=fastdds_profile, params=params) as run:
        for rate in rates:
            print(f'{rate:g} Hz for {duration:g} s ...', flush=True)
            phases.append(run.commands(rate, duration, sample_period=2.0))
            time.sleep(pause)
    results = []
    for src in phases:
        stamps = src['stamps']
        _t, lat, lat_sent, at_probe = latencies(run.probe_data, stamps, src['sent'])
        received, rejected = controller_counts(run.probe_data, int(stamps[0]) - 500_000_000,
                                               int(stamps[-1]) + 1_000_000_000)
        cpu = {name: run.watcher.cpu_percent(name, src['start'], src['end'])
               for name in run.watcher.samples}
        results.append({'rate': src['rate'], 'duration': (stamps[-1] - stamps[0]) * 1e-9,
                        'published': int(src['published']), 'controller_received': received,
                        'controller_rejected': rejected, 'setpoints_at_probe': at_probe,
                        'complete': len(lat), 'dropped': int(src['published']) - len(lat),
                        'latency': percentiles(lat), 'latency_from_send': percentiles(lat_sent),
                        'cpu_percent': cpu,
                        'source_lateness_p99': src['lateness_p99']})
    return results


def print_rates(results: list[dict[str, Any]]) -> None:
    print('\nrate   dur  published  ctl recv  ctl rej  3 setpoints  dropped | latency [ms] '
          'from stamp: median  p99   max | from send: median  p99   max')
    for r in results:
        lat, ls = r['latency'], r['latency_from_send']
        print(f'{r["rate"]:4.0f} {r["duration"]:5.1f} {r["published"]:10d} '
              f'{r["controller_received"]:9d} {r["controller_rejected"]:8d} '
              f'{r["complete"]:12d} {r["dropped"]:8d} |'
              f'{lat["median"] * 1e3:25.2f} {lat["p99"] * 1e3:6.2f} {lat["max"] * 1e3:6.2f} |'
              f'{ls["median"] * 1e3:17.2f} {ls["p99"] * 1e3:6.2f} {ls["max"] * 1e3:6.2f}')
    names = [n for n in PROCESSES if any(n in r['cpu_percent'] for r in results)]
    print('\nCPU [% of one core]  ' + ' '.join(f'{n:>10}' for n in names))
    for r in results:
        print(f'{r["rate"]:6.0f} Hz           '
              + ' '.join(f'{r["cpu_percent"].get(n, math.nan):10.1f}' for n in names))
    print(f'\nload average at the end: {", ".join(f"{x:.2f}" for x in os.getloadavg())} '
          f'({os.cpu_count()} CPUs)', flush=True)


def profile_controller(n: int, rate: float = 1000.0, params: str | None = None
                       ) -> dict[str, float]:
    """Time the controller's command callback in-process; microseconds per command."""
    import rclpy
    import rclpy.publisher
    from rclpy.serialization import serialize_message

    from agvpm_bringup import conversions, safety
    from agvpm_bringup.config import default_params_file
    from agvpm_bringup.nodes import controller as ctl
    from agvpm_bringup.nodes.maneuver import trajectory_to_commands
    from agvpm_dynamics import chain
    from bench_load import bench_trajectory

    spent: dict[str, float] = collections.defaultdict(float)

    def timed(owner: Any, name: str, label: str) -> None:
        fn = getattr(owner, name)

        @functools.wraps(fn)
        def wrapper(*a: Any, **k: Any) -> Any:
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[label] += time.perf_counter() - t

        setattr(owner, name, wrapper)

    stages: list[tuple[Any, str, str]] = [
        (ctl.Controller, '_on_command', 'callback, total'),
        (conversions, 'command_wire', '  message to arrays'),
        (safety.Supervisor, 'command', '  supervisor (decisions and chain)'),
        (chain.ChainStepper, 'step', '    library chain step'),
        (safety, 'assess', '    assess'),
        (chain.ChainStepper, 'copy', '    copy of the chain state (trial steps)'),
        (safety.ChainOutputs, 'all_finite', '    all_finite'),
        (safety.SetpointLimiter, 'problem', '    limiter check'),
        (ctl.Controller, '_output', '  outputs (messages and publishing)'),
        (conversions, 'setpoint_wire', '    3 setpoints serialized'),
        (conversions, 'torque_wire', '    3 torques serialized'),
        (conversions, 'leg_load_wire', '    3 leg loads serialized'),
        (ctl.Controller, '_publish_status', '    status message and publish'),
        (rclpy.publisher.Publisher, 'publish', '    publish calls (10)'),
    ]
    rclpy.init(args=['bench', '--ros-args', '--params-file',
                     str(params or default_params_file())])
    try:
        node = ctl.Controller()
        msgs = trajectory_to_commands(bench_trajectory(rate), 0)
        # In the past: fed faster than real time, stamps from now on would soon lead the
        # clock by more than max_stamp_lead and every command be refused.
        base = time.time_ns() - round((500 + 2 * n) * 1e9 / rate)

        def serialized(k: int) -> bytes:
            m = msgs[k % len(msgs)]
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(
                base + round(k * 1e9 / rate), 1_000_000_000)
            return serialize_message(m)

        def feed(data: list[bytes]) -> None:
            for d in data:   # as the raw subscription hands them over
                node.on_command(d)

        # serialized before the timing
        warm, run, run_wrapped = ([serialized(k) for k in range(a, b)]
                                  for a, b in ((0, 500), (500, 500 + n), (500 + n, 500 + 2 * n)))

        feed(warm)
        c0, t0 = time.process_time(), time.perf_counter()
        feed(run)
        wall, cpu = (time.perf_counter() - t0) / n, (time.process_time() - c0) / n
        for owner, name, label in stages:
            timed(owner, name, label)
        feed(run_wrapped)
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
    total = spent['callback, total']
    print(f'\ncontroller command callback, {n} commands of the move at {rate:g} Hz, '
          f'in-process:\n  {wall * 1e6:.0f} us wall and {cpu * 1e6:.0f} us CPU per command '
          f'(unwrapped) -> {cpu * rate * 100:.0f} % of one core at {rate:g} Hz')
    print('  share of the wall time per stage (wrapped run):')
    for _owner, _name, label in stages:
        print(f'  {label:<40} {spent[label] / n * 1e6:7.0f} us  '
              f'{100 * spent[label] / total:5.1f} %')
    return {'wall_us': wall * 1e6, 'cpu_us': cpu * 1e6,
            **{label.strip(): spent[label] / n * 1e6 for _o, _n, label in stages}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rates', default='100,500,1000', help='command rates [Hz]')
    parser.add_argument('--duration', type=float, default=30.0,
                        help=f'per rate [s], rounded up to whole {PERIOD:g} s periods')
    parser.add_argument('--record', action='store_true', help='run the recorder as well')
    parser.add_argument('--domain-id', type=int, default=1 + os.getpid() % 101)
    parser.add_argument('--json', metavar='FILE', help='write the results as JSON')
    parser.add_argument('--keep', metavar='DIR', help='work in DIR and keep it')
    parser.add_argument('--fastdds-profile', metavar='XML',
                        help='run the suite with this Fast DDS profile (e.g. UDP on the '
                        'loopback interface only), with ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET '
                        'and ROS_STATIC_PEERS=127.0.0.1')
    parser.add_argument('--params', metavar='FILE',
                        help='parameter file of the suite (default: the packaged one); e.g. '
                        'one with compiled_chain: false for the float chain')
    parser.add_argument('--profile-controller', type=int, metavar='N',
                        help='time the controller callback on N commands instead')
    args = parser.parse_args(argv)
    out: Callable[[Any], None] = (
        (lambda data: pathlib.Path(args.json).write_text(json.dumps(data, indent=1)))
        if args.json else (lambda _data: None))
    if args.profile_controller:
        out(profile_controller(args.profile_controller, params=args.params))
        return 0
    rates = [float(r) for r in args.rates.split(',') if r.strip()]
    workdir = pathlib.Path(args.keep or tempfile.mkdtemp(prefix='agvpm_bench_latency_'))
    workdir.mkdir(parents=True, exist_ok=True)
    try:
        results = run_rates(workdir, rates, args.duration, record=args.record,
                            domain_id=args.domain_id, fastdds_profile=args.fastdds_profile,
                            params=args.params)
    finally:
        if not args.keep:
            shutil.rmtree(workdir, ignore_errors=True)
    print_rates(results)
    out(results)
    return 0


if __name__ == '__main__':
    sys.exit(main())
