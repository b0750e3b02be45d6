"""``agvpm demo``: the main job on the embedded default.

Brings up the whole suite (controller, three simulated AGV drivers, observer, recorder) with
the default parameter file, plays the paper's maneuver 1 (or ``--maneuver``) through it,
records the run to ``runs/<UTC timestamp>/bag`` and prints a summary read back from that
recording: commands executed and refused, the largest drive and steer torques and required
friction per AGV, and the tracking error of the realised platform pose.

Usage: ``agvpm demo [--maneuver paper1|paper2] [--rate HZ] [--runs-dir runs]
[--params FILE]``. It uses ``ROS_DOMAIN_ID`` when set, else a domain of its own (so a demo
never drives someone else's robots); exit status 0 when the run completed and nothing was
refused.
"""

from __future__ import annotations

import argparse
import math
import os
import pathlib
import subprocess
import sys

import numpy as np

from agvpm_bringup.tools.cli import MANEUVERS


def _domain() -> str:
    return os.environ.get('ROS_DOMAIN_ID') or str(1 + os.getpid() % 101)


def summarise(bag_dir: pathlib.Path) -> tuple[str, bool]:
    """Summary text of a recorded run, and whether it is clean (no refusal, all executed)."""
    from rclpy.serialization import deserialize_message

    from agvpm_bringup.tools.bagio.reader import Bag
    from agvpm_bringup.tools.rosutil import message_class

    bag = Bag(bag_dir)
    classes = {name: message_class(info.meta.type) for name, info in bag.topics.items()
               if info.meta.type.startswith(('agvpm_msgs/', 'nav_msgs/'))}
    data: dict[str, list[object]] = {name: [] for name in classes}
    for topic, _log, _pub, raw in bag.messages(list(classes)):
        data[topic].append(deserialize_message(raw, classes[topic]))

    lines = [f'recorded run: {bag_dir} ({bag.message_count} messages, '
             f'{(bag.end_ns - bag.start_ns) * 1e-9:.1f} s)']
    commands = len(data.get('/platform/command', []))
    statuses = data.get('/platform/status', [])
    refused = {s.code for s in statuses if s.state == 2}  # type: ignore[attr-defined]
    # every change of the status code, except the command timeout after the last command
    codes = [s.code for s in statuses]  # type: ignore[attr-defined]
    changes = [c for j, c in enumerate(codes) if c and (j == 0 or c != codes[j - 1])]
    if changes and changes[-1] == 'command_timeout':
        changes = changes[:-1]
    # every recorded command should have its three setpoints in the bag (same stamp)
    def stamp(m: object) -> int:
        st = m.header.stamp  # type: ignore[attr-defined]
        return int(st.sec) * 1_000_000_000 + int(st.nanosec)
    sp_stamps = [{stamp(m) for m in data.get(f'/agv{i}/setpoint', [])} for i in (1, 2, 3)]
    with_setpoints = sum(all(stamp(c) in s for s in sp_stamps)
                         for c in data.get('/platform/command', []))
    lines.append(f'commands: {commands} published ({with_setpoints} with their three '
                 f'setpoints in the bag), '
                 f'{len(data.get("/agv1/setpoint", []))} setpoints per AGV, '
                 f'refusals: {", ".join(sorted(refused)) or "none"}, '
                 f'interruptions: {", ".join(changes) or "none"}')
    lines.append('AGV   max|drive torque| [N m]  max|steer torque| [N m]  max mu   '
                 'path [m]')
    for i in (1, 2, 3):
        torques = data.get(f'/agv{i}/torque', [])
        loads = data.get(f'/agv{i}/leg_load', [])
        odom = data.get(f'/agv{i}/odom', [])
        tau_d = max((abs(t.drive_torque) for t in torques), default=math.nan)  # type: ignore[attr-defined]
        tau_s = max((abs(t.steer_torque) for t in torques), default=math.nan)  # type: ignore[attr-defined]
        mu = max((ld.friction_required for ld in loads), default=math.nan)  # type: ignore[attr-defined]
        xy = np.array([(o.pose.pose.position.x, o.pose.pose.position.y)  # type: ignore[attr-defined]
                       for o in odom]).reshape(-1, 2)
        path = float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) if len(xy) > 1 else 0.0
        lines.append(f'agv{i}  {tau_d:24.4f}  {tau_s:24.3e}  {mu:7.3f}  {path:8.3f}')
    errors = [e for e in data.get('/platform/tracking_error', []) if e.converged]  # type: ignore[attr-defined]
    if errors:
        pos = np.array([e.position_error_norm for e in errors])  # type: ignore[attr-defined]
        rot = np.array([e.rotation_error_norm for e in errors])  # type: ignore[attr-defined]
        lines.append(f'tracking error of the realised platform pose: position max '
                     f'{pos.max() * 1e3:.2f} mm, median {np.median(pos) * 1e3:.2f} mm; '
                     f'rotation max {math.degrees(rot.max()):.3f} deg')
    else:
        lines.append('tracking error: no realised pose was recorded')
    clean = commands > 0 and not refused and not changes
    return '\n'.join(lines), clean


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='agvpm demo', description=__doc__.splitlines()[0])
    parser.add_argument('--maneuver', default='paper1', choices=MANEUVERS)
    parser.add_argument('--rate', type=float, default=100.0, help='command rate [Hz]')
    parser.add_argument('--runs-dir', default='runs')
    parser.add_argument('--params', help='parameter file (default: the installed one)')
    args = parser.parse_args(argv)

    runs = pathlib.Path(args.runs_dir)
    before = set(runs.glob('*')) if runs.exists() else set()
    cmd = [sys.executable, '-m', 'agvpm_bringup.tools.launch', '--maneuver', args.maneuver,
           '--rate', str(args.rate), '--exit-after-maneuver', '--runs-dir', str(runs),
           '--domain-id', _domain()]
    if args.params:
        cmd += ['--params', args.params]
    print(f'agvpm demo: {args.maneuver} at {args.rate:g} Hz through the suite '
          f'(ROS_DOMAIN_ID {_domain()})', flush=True)
    rc = subprocess.call(cmd)
    new = sorted(set(runs.glob('*')) - before)
    if rc != 0 or not new:
        print(f'agvpm demo: the run failed (launcher exit {rc})', file=sys.stderr)
        return 1
    bag_dir = new[-1] / 'bag'
    try:
        text, clean = summarise(bag_dir)
    except Exception as exc:  # noqa: BLE001 -- report, do not trace back
        print(f'agvpm demo: cannot read the recording {bag_dir}: {exc}', file=sys.stderr)
        return 1
    print('\n' + text)
    return 0 if clean else 1


if __name__ == '__main__':
    sys.exit(main())
