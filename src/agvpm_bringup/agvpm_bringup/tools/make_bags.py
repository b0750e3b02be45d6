"""``agvpm make_bags``: (re)generate the sample bags of ``bags/`` deterministically.

Usage: ``agvpm make_bags [-o DIR] [--rate HZ] [--only NAMES] [--force]``.

Each sample motion of :mod:`agvpm_bringup.offline.motions` (the paper's two maneuvers and
the flight-sim motions) is sampled at ``--rate`` (default 100 Hz), checked on the suite's
default base with the offline analysis (every command must pass every limit, wheel headings
starting at 0 as in the controller) and written to ``DIR/<name>/`` (default ``bags/``): a
rosbag2 bag directory (MCAP, zstd chunks) of :mod:`agvpm_bringup.tools.bagio`'s writer with
one topic, ``/platform/command`` (``agvpm_msgs/msg/PlatformCommand``), every command with
its analytic twist, acceleration and jerk (``has_jerk``), ``frame_id`` ``world``, stamped
and logged at ``2025-01-01T00:00:00Z + t``. The messages are serialized by the batch CDR
encoder of :mod:`agvpm_bringup.offline.cdr` (no rclpy). The same inputs give the same
messages, byte for byte (chunks are closed by size only).

Exit status: 0 when every bag was written, 3 when a motion is infeasible (not written), 2 on
usage errors or an existing bag without ``--force``.
"""

from __future__ import annotations

import argparse
import pathlib
import shutil
import sys

import numpy as np

from agvpm_bringup.config import SuiteConfig, default_params_file
from agvpm_bringup.offline import analysis as an
from agvpm_bringup.offline.motions import SAMPLES
from agvpm_bringup.offline.outputs import COMMAND_TYPE, layout, topic_meta
from agvpm_bringup.tools.bagio import BagError
from agvpm_bringup.tools.bagio.writer import BagWriter

#: Stamp of trajectory time 0 of every sample bag: 2025-01-01T00:00:00Z [ns].
START_NS = 1_735_689_600_000_000_000


def write_command_bag(directory: str | pathlib.Path, commands: an.Commands,
                      topic: str = '/platform/command', chunk_bytes: int = 1 << 20) -> int:
    """Write a command stream as a bag with ``bagio``'s writer; returns the message count.

    Parameters
    ----------
    directory : path
        Bag directory (must not exist or be empty).
    commands : Commands
        Logged at ``commands.log_time_ns``, published at the stamps.
    topic : str
        Topic name.
    chunk_bytes : int
        Chunk size [B]; chunks are closed by size only, so the output is deterministic.
    """
    lay = layout(COMMAND_TYPE)
    writer = BagWriter(directory, chunk_bytes=chunk_bytes, chunk_interval=1e12, fsync=False)
    try:
        topic_id = writer.add_topic(topic_meta(topic, COMMAND_TYPE))
        frames, index = np.unique(commands.frame_id, return_inverse=True)
        rows: list[bytes | None] = [None] * len(commands)
        for k, frame in enumerate(frames):
            sel = np.flatnonzero(index == k)
            encoded = lay.encode(sel.size, commands.fields(sel),
                                 {'header.frame_id': bytes(frame)})
            for i, row in zip(sel.tolist(), encoded, strict=True):
                rows[i] = row.tobytes()
        log = commands.log_time_ns.tolist()
        stamp = commands.stamp_ns.tolist()
        for k, payload in enumerate(rows):
            assert payload is not None
            writer.write(topic_id, log[k], stamp[k], payload, sequence=k + 1)
    finally:
        writer.close()
    return len(commands)


def _is_bag_dir(path: pathlib.Path) -> bool:
    return path.is_dir() and all(p.name == 'metadata.yaml' or p.suffix == '.mcap'
                                 for p in path.iterdir())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='agvpm make_bags',
                                     description=__doc__.splitlines()[0])
    parser.add_argument('-o', '--output-dir', type=pathlib.Path, default=pathlib.Path('bags'),
                        help='where the bag directories go (default: bags)')
    parser.add_argument('--rate', type=float, default=100.0, help='sample rate [Hz]')
    parser.add_argument('--only', help='comma-separated names (default: all): '
                        + ', '.join(s.name for s in SAMPLES))
    parser.add_argument('--params', help='suite parameter file for the feasibility check '
                        '(default: the installed config/agvpm.yaml)')
    parser.add_argument('--force', action='store_true', help='replace existing bags')
    args = parser.parse_args(argv)
    if not args.rate > 0:
        parser.error('--rate must be > 0')
    names = [s.name for s in SAMPLES]
    wanted = names if not args.only else [n.strip() for n in args.only.split(',') if n.strip()]
    unknown = sorted(set(wanted) - set(names))
    if unknown:
        parser.error(f'unknown sample(s) {unknown}; known: {", ".join(names)}')
    try:
        config = SuiteConfig.from_yaml(args.params or default_params_file())
    except ValueError as exc:
        print(f'agvpm make_bags: {exc}', file=sys.stderr)
        return 2
    status = 0
    for sample in SAMPLES:
        if sample.name not in wanted:
            continue
        target = args.output_dir / sample.name
        if target.exists() and any(target.iterdir()):
            if not args.force:
                print(f'agvpm make_bags: {target} exists (use --force to replace it)',
                      file=sys.stderr)
                return 2
            if not _is_bag_dir(target):
                print(f'agvpm make_bags: {target} holds other files than a bag; not replacing '
                      'it', file=sys.stderr)
                return 2
            shutil.rmtree(target)
        traj = sample.build(config.chain.mechanism, args.rate)
        commands = an.Commands.from_trajectory(traj, START_NS)
        result = an.analyze(commands, config)
        if not result.feasible:
            refused = ', '.join(f'{k} x{v}' for k, v in result.report['refusals'].items())
            print(f'agvpm make_bags: {sample.name} is infeasible on this base ({refused}); '
                  'not written', file=sys.stderr)
            status = 3
            continue
        try:
            count = write_command_bag(target, commands)
        except BagError as exc:
            print(f'agvpm make_bags: {exc}', file=sys.stderr)
            return 2
        size = sum(p.stat().st_size for p in target.iterdir())
        print(f'{target}: {count} commands, {float(traj.t[-1]):.2f} s at {args.rate:g} Hz, '
              f'{size / 1024:.0f} KiB -- {sample.description}')
    return status


if __name__ == '__main__':
    sys.exit(main())
