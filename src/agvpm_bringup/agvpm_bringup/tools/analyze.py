"""``agvpm analyze``: will this motion run on this base? The library chain over a whole bag.

Usage: ``agvpm analyze BAG [-o OUT_BAG] [--params FILE] [--topic /platform/command]
[--initial-heading-deg DEG | --look-ahead] [--report FILE] [--no-output] [--no-copy-input]
[--include-refused] [--quiet]``.

Reads every ``agvpm_msgs/msg/PlatformCommand`` of the topic (default ``/platform/command``;
a ``geometry_msgs/msg/PoseStamped`` topic such as ``/platform/pose`` goes through the
controller's pose filter first), runs the full library chain over the whole stream at once
(:mod:`agvpm_bringup.offline.analysis`: validation, ``solve_trajectory``, workspace check and
the controller's refusal rules, no ROS graph) and writes

* an output bag (default ``runs/<UTC time>/analysis``) with the topics the live controller
  publishes -- ``/agv<i>/setpoint``, ``/agv<i>/torque``, ``/agv<i>/leg_load``,
  ``/platform/status`` -- stamped with the command stamps, plus the commands
  (:mod:`agvpm_bringup.offline.outputs`);
* the feasibility report, printed and as JSON (default ``<OUT_BAG>.feasibility.json``):
  per limit (valid commands, stamp gaps, reach, leg angle, AGV spacing, conditioning,
  lift-off, friction, AGV speed and acceleration, steer rate and acceleration, drive and
  steer torque, finite outputs, and the controller's final setpoint limiter) the worst value
  against the limit, the AGV and time of it, and the time spans of every violation.

The wheel headings start as the controller starts them: ``initial_heading_deg`` of the
parameter file (0) unless ``--initial-heading-deg`` or ``--look-ahead`` (each AGV's first
direction of motion, ``solve_trajectory``'s default) says otherwise; with the default the
numbers equal the live suite's for the same bag.

Exit status: 0 feasible, 3 infeasible (some command would be refused), 2 bad input
(missing, empty, truncated, corrupt or wrong-type bag, bad parameter file, output bag
directory not empty), 1 when the output cannot be written; each problem reported in one
line.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time
from typing import Any

import numpy as np

from agvpm_bringup.config import SuiteConfig, default_params_file
from agvpm_bringup.offline import analysis as an
from agvpm_bringup.offline.bagfast import read_topic
from agvpm_bringup.offline.outputs import (COMMAND_TYPE, POSE_TYPE, ControllerBagWriter,
                                           layout)
from agvpm_bringup.tools.bagio import BagError, msgdef
from agvpm_bringup.tools.bagio.reader import Bag
from agvpm_bringup.tools.cli import closed_stdout_is_fine
from agvpm_dynamics.paramfile import load_yaml, parameters
from agvpm_kinematics import keep_freed_memory

EXIT_FEASIBLE, EXIT_BAD_INPUT, EXIT_INFEASIBLE = 0, 2, 3
INPUT_TOPICS = {'/platform/command': COMMAND_TYPE, '/platform/pose': POSE_TYPE}


class InputError(Exception):
    """Bad input: reported in one line, exit status 2."""


def load_config(path: str | pathlib.Path | None) -> tuple[SuiteConfig, float, pathlib.Path]:
    """The suite config, the controller's ``initial_heading_deg`` and the file read."""
    file = pathlib.Path(path) if path else default_params_file()
    try:
        config = SuiteConfig.from_yaml(file)
        heading = float(parameters(load_yaml(file)).get('initial_heading_deg', 0.0))
    except (ValueError, TypeError, OSError) as exc:
        text = str(exc)   # load_yaml's reasons name the file already
        raise InputError(f'parameter file {text}' if text.startswith(str(file))
                         else f'parameter file {file}: {text}') from None
    return config, heading, file


def open_input(bag_path: str | pathlib.Path, topic: str | None) -> tuple[Bag, str, str]:
    """Open the bag and pick the command topic; check its type and recorded definition.

    Raises
    ------
    InputError
        With a one-line reason.
    """
    try:
        bag = Bag(bag_path)
    except BagError as exc:
        raise InputError(str(exc)) from None
    if topic is None:
        topic = next((t for t in INPUT_TOPICS if t in bag.topics), None)
        if topic is None:
            have = ', '.join(sorted(bag.topics)) or 'none'
            raise InputError(f'{bag.path}: none of {", ".join(INPUT_TOPICS)} in the bag '
                             f'(topics: {have}); give --topic')
    if topic not in bag.topics:
        have = ', '.join(sorted(bag.topics)) or 'none'
        raise InputError(f'{bag.path}: no topic {topic} in the bag (topics: {have})')
    info = bag.topics[topic]
    type_name = info.meta.type
    if info.conflict:
        raise InputError(f'{bag.path}: {topic} {info.conflict}')
    if type_name not in (COMMAND_TYPE, POSE_TYPE):
        raise InputError(f'{bag.path}: wrong type: {topic} is {type_name or "untyped"}, not '
                         f'{COMMAND_TYPE} (or {POSE_TYPE})')
    if info.meta.encoding != 'cdr':
        raise InputError(f'{bag.path}: {topic} is encoded as {info.meta.encoding!r}, not cdr')
    if info.meta.schema_encoding == 'ros2msg' and info.meta.definition:
        try:
            same = msgdef.layout(info.meta.definition, type_name) == \
                msgdef.installed_layout(type_name)
        except (ValueError, LookupError) as exc:
            raise InputError(f'{bag.path}: {topic}: cannot check the recorded definition: '
                             f'{exc}') from None
        if not same:
            raise InputError(f'{bag.path}: wrong type: the recorded definition of {type_name} '
                             f'({topic}) differs from the installed one')
    if info.count == 0:
        raise InputError(f'{bag.path}: no messages on {topic}')
    return bag, topic, type_name


def read_commands(bag: Bag, topic: str, type_name: str, config: SuiteConfig
                  ) -> an.Commands:
    """The command stream of the topic (poses through the controller's pose filter)."""
    try:
        data = read_topic(bag, topic, layout(type_name))
    except BagError as exc:
        raise InputError(str(exc)) from None
    if len(data) == 0:
        raise InputError(f'{bag.path}: no messages on {topic}')
    if type_name == COMMAND_TYPE:
        return an.Commands.from_fields(data.fields, data.log_time)
    f = data.fields
    stamp = (f['header.stamp.sec'].astype(np.int64) * 1_000_000_000
             + f['header.stamp.nanosec'].astype(np.int64))
    q = np.stack([f[f'pose.position.{c}'] for c in 'xyz'], axis=-1)
    quat = np.stack([f[f'pose.orientation.{c}'] for c in 'xyzw'], axis=-1)
    return an.commands_from_poses(stamp, data.log_time, q, quat, f['header.frame_id'],
                                  config.governor.quaternion_tolerance)


# ----------------------------------------------------------------------------- printing

_LABELS = {'leg_angle': 'leg elevation', 'agv_distance': 'AGV spacing',
           'conditioning': 'leg-force condition', 'lift_off': 'normal force',
           'friction': 'friction mu', 'agv_speed': 'AGV speed',
           'agv_acceleration': 'AGV acceleration', 'steer_rate': 'steer rate',
           'steer_acceleration': 'steer acceleration', 'drive_torque': 'drive torque',
           'steer_torque': 'steer torque', 'command': 'valid commands', 'reach': 'reach',
           'finite': 'finite outputs', 'stamp_gap': 'stamp gap',
           'setpoint_continuity': 'setpoint continuity'}


def _fmt(value: Any) -> str:
    if value is None:
        return '-'
    if isinstance(value, str):
        return value
    if value == 0 or 1e-3 <= abs(value) < 1e5:
        return f'{value:.4g}'
    return f'{value:.3e}'


def report_lines(report: dict[str, Any], source: str) -> list[str]:
    """The printed form of the report."""
    rate = report['rate_hz']
    heading = report['initial_heading_deg']
    heading_text = heading if isinstance(heading, str) else \
        ', '.join(f'{h:g}' for h in heading) + ' deg'
    lines = [f'{source}: {report["commands"]} commands, {report["duration_s"]:.3f} s'
             + (f' at {rate:.4g} Hz' if rate else '')
             + f', layout {report["layout"]}, jerk: {report["jerk"]}, initial headings '
             f'{heading_text}',
             f'  {"check":<20} {"worst":>11} {"":2} {"limit":>9} {"unit":<8} {"margin":>10} '
             f'{"where":<18} result']
    for c in report['checks']:
        label = _LABELS.get(c['name'], c['name'])
        result = 'ok' if c['ok'] else (f'VIOLATED: {c["violations"]} samples in '
                                       f'{c["spans_total"]} span(s)')
        if c.get('sense'):
            where = ''
            if 'worst_t' in c:
                who = (f'AGV {c["worst_agv"]}' if 'worst_agv' in c else
                       f'AGVs {c["worst_agv_pair"]}' if 'worst_agv_pair' in c else '')
                where = f'{who} t={c["worst_t"]:.3f}s'.strip()
            relation = '<=' if c['sense'] == 'max' else '>='
            lines.append(f'  {label:<20} {_fmt(c["worst"]):>11} {relation:2} '
                         f'{_fmt(c["limit"]):>9} {c["unit"]:<8} {_fmt(c.get("margin")):>10} '
                         f'{where:<18} {result}')
        else:
            lines.append(f'  {label:<20} {"":>11} {"":2} {"":>9} {"":<8} {"":>10} {"":<18} '
                         f'{result}')
    for c in report['checks']:
        if c['ok']:
            continue
        shown = ', '.join(
            f'{s["start_t"]:.3f}-{s["end_t"]:.3f} s'
            + (f' (AGV {",".join(map(str, s["agvs"]))})' if s.get('agvs') else '')
            + (f' (AGVs {",".join(s["agv_pairs"])})' if s.get('agv_pairs') else '')
            for s in c['spans'][:8])
        more = c['spans_total'] - min(8, len(c['spans']))
        lines.append(f'  {_LABELS.get(c["name"], c["name"])} violated at: {shown}'
                     + (f' and {more} more span(s)' if more > 0 else ''))
    warn = ', '.join(f'{k} x{v}' for k, v in report['warnings'].items())
    if report['feasible']:
        lines.append('FEASIBLE: the controller would execute every command'
                     + (f' (small margins: {warn})' if warn else ''))
    else:
        first = report['first_refusal']
        refused = ', '.join(f'{k} x{v}' for k, v in report['refusals'].items())
        lines.append(f'INFEASIBLE: the controller would refuse {sum(report["refusals"].values())}'
                     f' of {report["commands"]} commands ({refused}); the first at '
                     f't={first["t"]:.3f} s: {first["reason"] or first["code"]}')
    return lines


def _json_ready(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_ready(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None if math.isnan(obj) else ('inf' if obj > 0 else '-inf')
    return obj


# ---------------------------------------------------------------------------------- main

def run(args: argparse.Namespace) -> int:
    config, heading_deg, params_file = load_config(args.params)
    bag, topic, type_name = open_input(args.bag, args.topic)
    started = time.monotonic()
    commands = read_commands(bag, topic, type_name, config)
    read_s = time.monotonic() - started
    if args.look_ahead:
        heading = None
    else:
        deg = heading_deg if args.initial_heading_deg is None else args.initial_heading_deg
        heading = np.radians(np.broadcast_to(np.asarray(deg, dtype=np.float64), (3,)))
    run_dir = None
    out = None
    if not args.no_output:
        if args.output:
            out = pathlib.Path(args.output)
        else:
            from agvpm_bringup.tools.launch import utc_run_dir
            run_dir = utc_run_dir('runs')
            out = run_dir / 'analysis'
    sink = None
    if out is not None:
        try:
            sink = ControllerBagWriter(out, copy_input=not args.no_copy_input,
                                       include_refused=args.include_refused)
        except BagError as exc:
            raise InputError(str(exc)) from None
    try:
        result = an.analyze(commands, config, heading, sink=sink)
    finally:
        if sink is not None:
            sink.close()
    elapsed = time.monotonic() - started
    report = result.report
    report.update(bag=str(bag.path), topic=topic, type=type_name,
                  params_file=str(params_file), output_bag=str(out) if out else None,
                  timing_s={'read': round(read_s, 3), 'total': round(elapsed, 3)})
    if args.report:
        report_path: pathlib.Path | None = pathlib.Path(args.report)
    elif out is not None:
        report_path = out.with_name(out.name + '.feasibility.json')
    else:
        report_path = None
    if report_path is not None:
        report_path.parent.mkdir(parents=True, exist_ok=True)
        report_path.write_text(json.dumps(_json_ready(report), indent=1) + '\n',
                               encoding='utf-8')
    if not args.quiet:
        print('\n'.join(report_lines(report, f'{bag.path} {topic}')))
        wrote = []
        if out is not None and sink is not None:
            wrote.append(f'{out} ({sink.message_count} messages)')
        if report_path is not None:
            wrote.append(f'report {report_path}')
        print(f'agvpm analyze: {len(commands)} commands in {elapsed:.2f} s '
              f'({report["duration_s"] / elapsed if elapsed > 0 else math.inf:.0f}x real time)'
              + (f'; wrote {", ".join(wrote)}' if wrote else ''))
    return EXIT_FEASIBLE if result.feasible else EXIT_INFEASIBLE


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='agvpm analyze', description=__doc__.splitlines()[0])
    parser.add_argument('bag', help='bag directory or .mcap file')
    parser.add_argument('-o', '--output', help='output bag directory '
                        '(default: runs/<UTC time>/analysis)')
    parser.add_argument('--params', help='suite parameter file (default: the installed '
                        'config/agvpm.yaml)')
    parser.add_argument('--topic', help='command topic (default: /platform/command, else '
                        '/platform/pose)')
    group = parser.add_mutually_exclusive_group()
    group.add_argument('--initial-heading-deg', type=float, default=None, metavar='DEG',
                       help='wheel heading of every AGV before the first command (REP 103) '
                       '[deg] (default: initial_heading_deg of the parameter file, as the '
                       'controller)')
    group.add_argument('--look-ahead', action='store_true',
                       help="start each AGV's wheels in its first direction of motion")
    parser.add_argument('--report', help='JSON report file (default: <OUT_BAG>.feasibility.json)')
    parser.add_argument('--no-output', action='store_true', help='write no output bag')
    parser.add_argument('--no-copy-input', action='store_true',
                        help='leave the commands out of the output bag')
    parser.add_argument('--include-refused', action='store_true',
                        help='also write the values of commands the controller would refuse')
    parser.add_argument('-q', '--quiet', action='store_true', help='print nothing')
    return parser


@closed_stdout_is_fine
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.initial_heading_deg is not None and not math.isfinite(args.initial_heading_deg):
        print('agvpm analyze: --initial-heading-deg must be finite', file=sys.stderr)
        return EXIT_BAD_INPUT
    keep_freed_memory()  # whole bags in large batches: reuse freed result blocks
    try:
        return run(args)
    except (InputError, BagError) as exc:
        print(f'agvpm analyze: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f'agvpm analyze: {exc.filename or ""}: {exc.strerror or exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
