"""Benchmark of the offline analysis (``agvpm analyze``) on a one-hour 1000 Hz bag.

Generates, in a temporary directory, 3.6 million ``/platform/command`` messages: an hour of
driving round a circle of 1.2 m radius at 0.45 m/s, the platform's heading along the path
and banked 10 deg, with band-limited turbulence (1-4 Hz) in heave, sway, roll and pitch -- a
motion the default base can run for the whole hour (every AGV always moving), written by
``bagio``'s writer like a recording. Then it times

* reading the bag: the batch reader (``offline.bagfast.read_topic``: message indexes, chunk
  decompression, CDR decoding of every command);
* the analysis without an output bag (``agvpm analyze --no-output``: read, validation, the
  chain over the whole stream, workspace check, decisions, report);
* the full ``agvpm analyze BAG -o OUT`` (the same plus the output bag of 11 topics, 39.6
  million messages);

and prints the wall and CPU times and the speed-up over real time (target >= 20x for the
full run), the machine's load and the sizes. On a shared machine the wall time depends on
the load; the CPU time (all threads of the process) much less.

Usage: ``python bench/bench_analysis.py [--minutes M] [--rate HZ] [--keep DIR]``.
"""

from __future__ import annotations

import argparse
import math
import os
import pathlib
import tempfile
import time

import numpy as np

from agvpm_bringup.config import SuiteConfig, default_params_file
from agvpm_bringup.offline import analysis as an
from agvpm_bringup.offline.bagfast import read_topic
from agvpm_bringup.offline.motions import Profile, arc, ramp, rotation, step, translation
from agvpm_bringup.offline.outputs import COMMAND_TYPE, layout
from agvpm_bringup.tools import analyze
from agvpm_bringup.tools.bagio.reader import Bag
from agvpm_bringup.tools.make_bags import START_NS, write_command_bag
from agvpm_kinematics import compose, height_for_leg_angle, hold

RADIUS = 1.2  # [m]
SPEED = 0.45  # [m/s]
BANK = math.radians(10.0)


def _noise_params(rng: np.random.Generator, rms: float, band: tuple[float, float] = (1.0, 4.0),
                  components: int = 12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    w = 2.0 * math.pi * rng.uniform(*band, size=components)
    phase = rng.uniform(0.0, 2.0 * math.pi, size=components)
    amp = 1.0 / w ** 2
    amp *= rms / math.sqrt(float(np.sum((amp * w ** 2) ** 2)) / 2.0)
    return amp, w, phase


def _noise(t: np.ndarray, p: tuple[np.ndarray, np.ndarray, np.ndarray]) -> Profile:
    amp, w, phase = p
    arg = t[:, None] * w + phase
    s, c = np.sin(arg), np.cos(arg)
    return Profile(s @ amp, c @ (amp * w), -(s @ (amp * w ** 2)), -(c @ (amp * w ** 3)))


def circuit(mech, t: np.ndarray, duration: float, noise: list) -> object:  # type: ignore[no-untyped-def]
    """The benchmark motion at times ``t`` (any slice of the hour: every profile is a
    function of absolute time, so chunks join exactly)."""
    rate = SPEED / RADIUS
    heading = ramp(t, 0.0, 5.0, rate) - ramp(t, duration - 5.0, duration, rate)
    bank = step(t, 1.0, 5.0, BANK) - step(t, duration - 5.0, duration - 1.0, BANK)
    envelope = step(t, 10.0, 12.0) - step(t, duration - 12.0, duration - 10.0)
    heave, sway, roll, pitch = (_noise(t, p) * envelope for p in noise)
    base = hold(t, (0.0, 0.0, height_for_leg_angle(mech, math.radians(60.0))), np.eye(3))
    out = compose(base, arc(t, RADIUS, heading))
    out = compose(out, rotation(t, heading, (0.0, 0.0, 1.0)))
    out = compose(out, rotation(t, bank, (-1.0, 0.0, 0.0)))
    out = compose(out, translation(t, Profile(*(np.zeros_like(t),) * 4), sway, heave))
    out = compose(out, rotation(t, roll, (1.0, 0.0, 0.0)))
    return compose(out, rotation(t, pitch, (0.0, 1.0, 0.0)))


def make_bag(path: pathlib.Path, config: SuiteConfig, duration: float, rate: float) -> int:
    """Write the benchmark bag; returns the number of commands."""
    rng = np.random.default_rng(2025)
    noise = [_noise_params(rng, rms) for rms in (0.25, 0.15, 0.3, 0.3)]
    n = int(round(duration * rate)) + 1
    chunk = 200_000
    parts = []
    for start in range(0, n, chunk):
        t = np.arange(start, min(n, start + chunk), dtype=np.float64) / rate
        parts.append(an.Commands.from_trajectory(circuit(config.chain.mechanism, t, duration,
                                                         noise), START_NS))
    commands = an.Commands(**{f: np.concatenate([getattr(p, f) for p in parts])
                              for f in an.Commands.__dataclass_fields__})
    return write_command_bag(path, commands, chunk_bytes=4 << 20)


def _size(path: pathlib.Path) -> int:
    return sum(p.stat().st_size for p in path.rglob('*') if p.is_file())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--minutes', type=float, default=60.0, help='length of the bag')
    parser.add_argument('--rate', type=float, default=1000.0, help='command rate [Hz]')
    parser.add_argument('--keep', type=pathlib.Path, help='keep the bags in this directory')
    args = parser.parse_args()
    config = SuiteConfig.from_yaml(default_params_file())
    duration = args.minutes * 60.0
    with tempfile.TemporaryDirectory(prefix='agvpm_bench_') as tmp:
        root = args.keep or pathlib.Path(tmp)
        bag_path, out = root / 'input', root / 'analysis'
        print(f'machine: {os.cpu_count()} cores, load average '
              + ', '.join(f'{x:.2f}' for x in os.getloadavg()))
        start = time.perf_counter()
        n = make_bag(bag_path, config, duration, args.rate)
        print(f'generated {n:,} commands ({duration:.0f} s at {args.rate:g} Hz) in '
              f'{time.perf_counter() - start:.1f} s: {_size(bag_path) / 1e6:.0f} MB')

        start, cpu = time.perf_counter(), time.process_time()
        data = read_topic(Bag(bag_path), '/platform/command', layout(COMMAND_TYPE))
        read_s, read_cpu = time.perf_counter() - start, time.process_time() - cpu
        assert len(data) == n
        print(f'read the bag (batch reader, decoded):  {read_s:7.2f} s  '
              f'{n / read_s / 1e6:5.2f} M commands/s  {duration / read_s:6.0f}x real time'
              f'  (CPU {read_cpu:.1f} s)')
        del data

        start, cpu = time.perf_counter(), time.process_time()
        status = analyze.main([str(bag_path), '--no-output', '--report',
                               str(root / 'report.json'), '-q'])
        alone_s, alone_cpu = time.perf_counter() - start, time.process_time() - cpu
        print(f'analysis, no output bag:               {alone_s:7.2f} s  '
              f'{n / alone_s / 1e6:5.2f} M commands/s  {duration / alone_s:6.0f}x real time'
              f'  (CPU {alone_cpu:.1f} s; exit {status})')

        start, cpu = time.perf_counter(), time.process_time()
        status = analyze.main([str(bag_path), '-o', str(out), '-q'])
        full_s, full_cpu = time.perf_counter() - start, time.process_time() - cpu
        messages = Bag(out).message_count
        print(f'agvpm analyze BAG -o OUT (full):       {full_s:7.2f} s  '
              f'{n / full_s / 1e6:5.2f} M commands/s  {duration / full_s:6.0f}x real time'
              f'  (CPU {full_cpu:.1f} s, all threads; exit {status}; {messages:,} messages, '
              f'{_size(out) / 1e6:.0f} MB)')
        target = 'met' if duration / full_s >= 20.0 else 'NOT met'
        print(f'speed-up over real time: {duration / full_s:.1f}x (target >= 20x: {target}); '
              'load average now ' + ', '.join(f'{x:.2f}' for x in os.getloadavg()))


if __name__ == '__main__':
    main()
