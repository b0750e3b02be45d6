"""``agvpm bag``: inspect and repair bags, like ``ros2 bag info`` / ``ros2 bag reindex``.

Usage: ``agvpm bag info BAG`` (files, duration, topics with types and counts, compression)
and ``agvpm bag recover BAG`` (rewrite the truncated files of a bag whose recorder was killed
into complete ones, keeping each original as ``<file>.truncated``, and rebuild
``metadata.yaml``). BAG is a bag directory or a ``.mcap`` file. Problems end with one line on
stderr and status 1; ``info`` on a truncated bag prints what a scan finds, then that line.
"""

from __future__ import annotations

import argparse
import datetime
import sys

from agvpm_bringup.tools.bagio import BagError
from agvpm_bringup.tools.bagio.reader import Bag
from agvpm_bringup.tools.bagio.recover import recover
from agvpm_bringup.tools.cli import closed_stdout_is_fine


def _size(n: float) -> str:
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if n < 1024 or unit == 'GiB':
            return f'{n:.0f} {unit}' if unit == 'B' else f'{n:.1f} {unit}'
        n /= 1024
    return f'{n:.1f} GiB'


def _stamp(ns: int) -> str:
    t = datetime.datetime.fromtimestamp(ns * 1e-9, datetime.UTC)
    return f'{t:%Y-%m-%d %H:%M:%S}.{ns % 1_000_000_000:09d} UTC ({ns})'


def info_lines(bag: Bag) -> list[str]:
    """What ``agvpm bag info`` prints."""
    compression = sorted(set().union(*(f.compression for f in bag.files)))
    chunks = sum(f.chunk_count for f in bag.files)
    distro = next((str(f.rosbag2.get('ros_distro')) for f in bag.files
                   if f.rosbag2 and f.rosbag2.get('ros_distro')), '')
    if bag.metadata and bag.metadata.get('ros_distro'):
        distro = str(bag.metadata['ros_distro'])
    lines = [f'Bag:               {bag.path}']
    lines.append('Files:             ' + ', '.join(
        f'{f.path.name} ({_size(f.size)}{"" if f.complete else ", TRUNCATED: " + f.problem})'
        for f in bag.files))
    lines.append(f'Bag size:          {_size(sum(f.size for f in bag.files))}')
    lines.append(f'Storage:           mcap (profile {bag.files[0].profile}; '
                 f'written by {bag.files[0].library or "?"})')
    if bag.metadata:
        lines.append(f'Metadata:          metadata.yaml version {bag.metadata.get("version")}'
                     + (f', ROS {distro}' if distro else ''))
    else:
        lines.append('Metadata:          no metadata.yaml'
                     + (f' (ROS {distro})' if distro else ''))
    lines.append(f'Compression:       {", ".join(compression) or "none"} '
                 f'({chunks} chunk{"s" if chunks != 1 else ""})')
    if bag.message_count:
        duration = (bag.end_ns - bag.start_ns) * 1e-9
        lines.append(f'Duration:          {duration:.3f} s')
        lines.append(f'Start:             {_stamp(bag.start_ns)}')
        lines.append(f'End:               {_stamp(bag.end_ns)}')
    else:
        lines.append('Duration:          0 s (no messages)')
    lines.append(f'Messages:          {bag.message_count}')
    lines.append(f'Topics:            {len(bag.topics)}')
    width = max((len(n) for n in bag.topics), default=0)
    for name, topic in bag.topics.items():
        qos = topic.meta.qos[0] if topic.meta.qos else {}
        qos_text = (f' | QoS: {qos.get("reliability")}/{qos.get("durability")}'
                    f'{" x" + str(len(topic.meta.qos)) if len(topic.meta.qos) > 1 else ""}'
                    if qos else '')
        lines.append(f'  {name:<{width}} | Type: {topic.meta.type or "?"} | '
                     f'Count: {topic.count} | Serialization: {topic.meta.encoding}{qos_text}')
    return lines


def cmd_info(path: str) -> int:
    bag = Bag(path, allow_truncated=True)
    print('\n'.join(info_lines(bag)))
    if not bag.complete:
        bad = next(f for f in bag.files if not f.complete)
        print(f'agvpm bag: {bad.path}: truncated ({bad.problem}); run: agvpm bag recover '
              f'{bag.path}', file=sys.stderr)
        return 1
    return 0


def cmd_recover(path: str) -> int:
    results = recover(path)
    for r in results:
        if r.recovered:
            extra = f', {r.orphans} without a channel dropped' if r.orphans else ''
            print(f'{r.path}: recovered {r.messages} messages (scan stopped at: {r.stopped}'
                  f'{extra}); original kept as {r.backup}')
        else:
            print(f'{r.path}: complete ({r.messages} messages), left as it is')
    bag = Bag(path)
    print(f'{bag.path}: {bag.message_count} messages on {len(bag.topics)} topics, readable')
    return 0


@closed_stdout_is_fine
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='agvpm bag', description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='command', required=True)
    p_info = sub.add_parser('info', help='describe a bag')
    p_info.add_argument('bag', help='bag directory or .mcap file')
    p_rec = sub.add_parser('recover', help='make the truncated files of a bag complete')
    p_rec.add_argument('bag', help='bag directory or .mcap file')
    args = parser.parse_args(argv)
    try:
        if args.command == 'info':
            return cmd_info(args.bag)
        return cmd_recover(args.bag)
    except BagError as exc:
        print(f'agvpm bag: {exc}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
