"""``agvpm plot``: figures of a recorded or analysed bag, in the style of the paper's Figures 7-12.

Usage: ``agvpm plot BAG [-o DIR] [--params FILE] [--dpi N]``.

From a bag that holds the controller's topics (a recording of the live suite, or the output
of ``agvpm analyze``) it reads ``/agv<i>/setpoint``, ``/agv<i>/leg_load`` and
``/agv<i>/torque``; from a bag of commands only (e.g. the sample bags of ``bags/``) it first
runs the offline analysis in memory (:mod:`agvpm_bringup.offline.analysis`, wheel headings
starting as in the controller). It writes, to ``DIR`` (default ``runs/<UTC time>/plots``):

* ``agv_paths.png`` -- the AGV paths on the floor, a dot every 0.1 s (the further apart, the
  faster), and the platform's path (cf. Figures 7 and 10);
* ``leg_forces.png`` -- x, y, z components of the force of each leg on its AGV, world
  (Figures 8 and 11);
* ``torques_friction.png`` -- drive torque tau_theta, steer torque tau_psi and required
  friction mu per AGV (Figures 9 and 12), with the limits of the parameter file dashed;
* ``limits.png`` -- leg elevation, AGV speed and steer rate against their limits.

Time is the header stamp relative to the first command (or the first sample). Samples the
live controller stamped with its clock (soft stop after the stream) are kept when they lie
within 10 s after the last command. Matplotlib runs with the Agg backend. Exit status 0, or
2 with a one-line error for a missing, broken or unsuitable bag.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agvpm_bringup.config import SuiteConfig
from agvpm_bringup.offline import analysis as an
from agvpm_bringup.offline.bagfast import read_topic
from agvpm_bringup.offline.outputs import (COMMAND_TYPE, LOAD_TYPE, SETPOINT_TYPE,
                                           TORQUE_TYPE, layout)
from agvpm_bringup.tools.analyze import InputError, load_config, open_input, read_commands
from agvpm_bringup.tools.bagio import BagError
from agvpm_bringup.tools.bagio.reader import Bag

FloatArray = NDArray[np.float64]
COLOURS = ('tab:blue', 'tab:orange', 'tab:green')
AFTER_LAST_COMMAND_NS = 10_000_000_000


@dataclasses.dataclass
class AgvSeries:
    """One AGV's published values against time (each topic with its own times).

    Attributes
    ----------
    t_setpoint, t_load, t_torque : ndarray, shape (n,)
        Stamps relative to the time origin [s].
    b, b_dot : ndarray, shape (n, 3)
        Setpoint position and velocity, world [m, m/s].
    steer_rate : ndarray, shape (n,)
        [rad/s].
    force : ndarray, shape (n, 3)
        Force of the leg on the AGV, world [N].
    mu, elevation : ndarray, shape (n,)
        Required friction [-], leg elevation [rad].
    drive_torque, steer_torque : ndarray, shape (n,)
        [N m].
    """

    t_setpoint: FloatArray
    b: FloatArray
    b_dot: FloatArray
    steer_rate: FloatArray
    t_load: FloatArray
    force: FloatArray
    mu: FloatArray
    elevation: FloatArray
    t_torque: FloatArray
    drive_torque: FloatArray
    steer_torque: FloatArray


@dataclasses.dataclass
class Series:
    """What the figures show: the three AGVs and the platform path (may be empty)."""

    name: str
    agvs: list[AgvSeries]
    t_platform: FloatArray
    q: FloatArray
    source: str  # 'bag' or 'analysis'


def _stamp(fields: dict[str, NDArray[Any]]) -> NDArray[np.int64]:
    return (fields['header.stamp.sec'].astype(np.int64) * 1_000_000_000
            + fields['header.stamp.nanosec'].astype(np.int64))


def _vec(fields: dict[str, NDArray[Any]], prefix: str) -> FloatArray:
    return np.stack([fields[f'{prefix}.{c}'].astype(np.float64) for c in 'xyz'], axis=-1)


def _seconds(stamp_ns: NDArray[np.int64], origin: int) -> FloatArray:
    """Stamps relative to ``origin`` [ns] in seconds."""
    return np.asarray((stamp_ns - origin) * 1e-9, dtype=np.float64)


def _read(bag: Bag, topic: str, type_name: str) -> tuple[NDArray[np.int64],
                                                          dict[str, NDArray[Any]]]:
    if topic not in bag.topics:
        return np.zeros(0, np.int64), {}
    if bag.topics[topic].meta.type != type_name:
        raise InputError(f'{bag.path}: wrong type: {topic} is {bag.topics[topic].meta.type}, '
                         f'not {type_name}')
    try:
        data = read_topic(bag, topic, layout(type_name))
    except BagError as exc:
        raise InputError(str(exc)) from None
    stamp = _stamp(data.fields)
    order = np.argsort(stamp, kind='stable')
    return stamp[order], {k: v[order] for k, v in data.fields.items()}


def series_from_bag(bag: Bag, name: str) -> Series | None:
    """The controller's topics of the bag; None when it has none of them."""
    wanted = [f'/agv{i}/{kind}' for i in (1, 2, 3) for kind in ('setpoint', 'leg_load',
                                                               'torque')]
    if not any(t in bag.topics for t in wanted):
        return None
    commands = None
    if '/platform/command' in bag.topics and bag.topics['/platform/command'].count:
        cmd_stamp, cmd = _read(bag, '/platform/command', COMMAND_TYPE)
        commands = (cmd_stamp, _vec(cmd, 'pose.position'))
    raw = {}
    for i in (1, 2, 3):
        raw[i] = (_read(bag, f'/agv{i}/setpoint', SETPOINT_TYPE),
                  _read(bag, f'/agv{i}/leg_load', LOAD_TYPE),
                  _read(bag, f'/agv{i}/torque', TORQUE_TYPE))
    starts = [s[0][0] for parts in raw.values() for s in parts if s[0].size]
    if commands is not None and commands[0].size:
        origin, last = int(commands[0][0]), int(commands[0][-1])
    elif starts:
        origin, last = int(min(starts)), None
    else:
        raise InputError(f'{bag.path}: no messages on the controller topics')

    def keep(stamp: NDArray[np.int64]) -> NDArray[np.bool_]:
        if last is None:
            return np.ones(stamp.shape, dtype=bool)
        return (stamp >= origin - 1_000_000_000) & (stamp <= last + AFTER_LAST_COMMAND_NS)

    agvs = []
    for i in (1, 2, 3):
        (ts, sp), (tl, ld), (tt, tq) = raw[i]
        ks, kl, kt = keep(ts), keep(tl), keep(tt)
        empty3 = np.zeros((0, 3))
        agvs.append(AgvSeries(
            t_setpoint=_seconds(ts[ks], origin),
            b=_vec(sp, 'position')[ks] if sp else empty3,
            b_dot=_vec(sp, 'velocity')[ks] if sp else empty3,
            steer_rate=sp['steer_rate'][ks] if sp else np.zeros(0),
            t_load=_seconds(tl[kl], origin),
            force=_vec(ld, 'force')[kl] if ld else empty3,
            mu=ld['friction_required'][kl] if ld else np.zeros(0),
            elevation=ld['leg_elevation'][kl] if ld else np.zeros(0),
            t_torque=_seconds(tt[kt], origin),
            drive_torque=tq['drive_torque'][kt] if tq else np.zeros(0),
            steer_torque=tq['steer_torque'][kt] if tq else np.zeros(0)))
    if commands is not None:
        t_platform, q = _seconds(commands[0], origin), commands[1]
    else:
        t_platform, q = np.zeros(0), np.zeros((0, 3))
    return Series(name, agvs, t_platform, q, 'bag')


def series_from_analysis(commands: an.Commands, config: SuiteConfig, heading: Any,
                         name: str) -> Series:
    """Run the offline analysis in memory and take what the controller would publish."""
    windows: list[an.Window] = []
    an.analyze(commands, config, heading, sink=lambda w, _a: windows.append(w))
    origin = int(commands.stamp_ns[0])
    t = _seconds(commands.stamp_ns, origin)
    executed = np.concatenate([w.executed for w in windows])

    def cat(field: str) -> FloatArray:
        return np.concatenate([getattr(w, field) for w in windows])[executed]
    b, b_dot, force = cat('b'), cat('b_dot'), cat('force')
    mu, elev, rate = cat('mu'), cat('elevation'), cat('steer_rate')
    drive, steer = cat('drive_torque'), cat('steer_torque')
    te = t[executed]
    agvs = [AgvSeries(t_setpoint=te, b=b[:, i], b_dot=b_dot[:, i], steer_rate=rate[:, i],
                      t_load=te, force=force[:, i], mu=mu[:, i], elevation=elev[:, i],
                      t_torque=te, drive_torque=drive[:, i], steer_torque=steer[:, i])
            for i in range(3)]
    return Series(name, agvs, t, commands.q, 'analysis')


# ---------------------------------------------------------------------------------- figures

def plot_series(series: Series, config: SuiteConfig, out_dir: pathlib.Path, dpi: int = 100
                ) -> list[pathlib.Path]:
    """Write the four figures; return their paths."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    lim = config.chain.agv_limits
    name = series.name
    note = ' (offline analysis)' if series.source == 'analysis' else ''
    written = []

    # AGV paths (Figures 7, 10): markers every 0.1 s show the speed, as the paper's dots.
    fig, ax = plt.subplots(figsize=(6.0, 5.5))
    for i, agv in enumerate(series.agvs):
        if agv.b.shape[0] == 0:
            continue
        ax.plot(agv.b[:, 0], agv.b[:, 1], '-', color=COLOURS[i], lw=1.0, label=f'AGV {i + 1}')
        every = _every(agv.t_setpoint, 0.1)
        ax.plot(agv.b[every, 0], agv.b[every, 1], '.', color=COLOURS[i], ms=3)
        ax.plot(agv.b[0, 0], agv.b[0, 1], 'o', color=COLOURS[i], ms=5, mfc='none')
    if series.q.shape[0]:
        ax.plot(series.q[:, 0], series.q[:, 1], '--', color='0.4', lw=0.8,
                label='platform (mass centre)')
    ax.set_xlabel('x (n1) [m]')
    ax.set_ylabel('y (n2) [m]')
    ax.set_aspect('equal', adjustable='datalim')
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f'AGV paths (start: circle, dots every 0.1 s): {name}{note}', fontsize=9)
    written.append(_save(fig, out_dir / 'agv_paths.png', dpi))

    # Leg forces on the AGVs (Figures 8, 11).
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 7.0), sharex=True)
    for k, comp in enumerate('xyz'):
        for i, agv in enumerate(series.agvs):
            axes[k].plot(agv.t_load, agv.force[:, k], color=COLOURS[i], lw=1.0,
                         label=f'AGV {i + 1}')
        axes[k].set_ylabel(f'f_{comp} [N]')
    _finish(axes, f'Force of each leg on its AGV, world: {name}{note}')
    written.append(_save(fig, out_dir / 'leg_forces.png', dpi))

    # Motor torques and friction (Figures 9, 12).
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 7.0), sharex=True)
    for i, agv in enumerate(series.agvs):
        kw = {'color': COLOURS[i], 'lw': 1.0, 'label': f'AGV {i + 1}'}
        axes[0].plot(agv.t_torque, agv.drive_torque, **kw)
        axes[1].plot(agv.t_torque, agv.steer_torque, **kw)
        axes[2].plot(agv.t_load, np.where(np.isfinite(agv.mu), agv.mu, np.nan), **kw)
    axes[0].set_ylabel('tau_theta [N m]')
    axes[1].set_ylabel('tau_psi [N m]')
    axes[2].set_ylabel('mu [-]')
    _limit(axes[0], lim.max_drive_torque, symmetric=True)
    _limit(axes[1], lim.max_steer_torque, symmetric=True)
    _limit(axes[2], config.chain.limits.max_mu)
    _finish(axes, f'Drive and steer torques, required friction: {name}{note}')
    written.append(_save(fig, out_dir / 'torques_friction.png', dpi))

    # The kinematic limits.
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 7.0), sharex=True)
    for i, agv in enumerate(series.agvs):
        kw = {'color': COLOURS[i], 'lw': 1.0, 'label': f'AGV {i + 1}'}
        axes[0].plot(agv.t_load, np.degrees(agv.elevation), **kw)
        axes[1].plot(agv.t_setpoint, np.hypot(agv.b_dot[:, 0], agv.b_dot[:, 1]), **kw)
        axes[2].plot(agv.t_setpoint, agv.steer_rate, **kw)
    axes[0].set_ylabel('leg elevation [deg]')
    axes[1].set_ylabel('AGV speed [m/s]')
    axes[2].set_ylabel('steer rate [rad/s]')
    _limit(axes[0], float(np.degrees(config.workspace.min_leg_angle)))
    _limit(axes[1], lim.max_speed)
    _limit(axes[2], lim.max_steer_rate, symmetric=True)
    _finish(axes, f'Leg elevation, AGV speed and steer rate against their limits: {name}{note}')
    written.append(_save(fig, out_dir / 'limits.png', dpi))
    return written


def _every(t: FloatArray, period: float) -> NDArray[np.intp]:
    """Indices of the first sample of every ``period`` of ``t``."""
    if t.size == 0:
        return np.zeros(0, dtype=np.intp)
    bucket = np.floor((t - t[0]) / period + 1e-9).astype(np.int64)
    return np.flatnonzero(np.concatenate([[True], np.diff(bucket) > 0]))


def _limit(ax: Any, value: float, symmetric: bool = False) -> None:
    """A limit as a dashed line, drawn only when the data come within 3 times of it."""
    low, high = ax.get_ylim()
    span = max(abs(low), abs(high))
    if span == 0 or abs(value) > 3.0 * span:
        return
    ax.axhline(value, color='tab:red', ls='--', lw=0.8, label='limit')
    if symmetric:
        ax.axhline(-value, color='tab:red', ls='--', lw=0.8)


def _finish(axes: Any, title: str) -> None:
    for ax in axes:
        ax.grid(True, lw=0.3)
    axes[0].legend(fontsize=6, ncol=4)
    axes[-1].set_xlabel('t [s]')
    axes[0].set_title(title, fontsize=9)


def _save(fig: Any, path: pathlib.Path, dpi: int) -> pathlib.Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='agvpm plot', description=__doc__.splitlines()[0])
    parser.add_argument('bag', help='bag directory or .mcap file')
    parser.add_argument('-o', '--output-dir', help='where the PNGs go '
                        '(default: runs/<UTC time>/plots)')
    parser.add_argument('--params', help='suite parameter file (limits; the analysis of a '
                        'command-only bag)')
    parser.add_argument('--dpi', type=int, default=100, help='PNG resolution (default 100)')
    args = parser.parse_args(argv)
    try:
        config, heading_deg, _ = load_config(args.params)
        try:
            bag = Bag(args.bag)
        except BagError as exc:
            raise InputError(str(exc)) from None
        # a recording is runs/<time>/bag: name it by its run
        path = pathlib.Path(args.bag).resolve()
        name = path.name if path.name != 'bag' else f'{path.parent.name}/{path.name}'
        series = series_from_bag(bag, name)
        if series is None:
            bag, topic, type_name = open_input(args.bag, None)
            commands = read_commands(bag, topic, type_name, config)
            series = series_from_analysis(commands, config,
                                          np.radians(np.full(3, heading_deg)), name)
    except (InputError, BagError) as exc:
        print(f'agvpm plot: {exc}', file=sys.stderr)
        return 2
    if args.output_dir:
        out = pathlib.Path(args.output_dir)
    else:
        from agvpm_bringup.tools.launch import utc_run_dir
        out = utc_run_dir('runs') / 'plots'
    for path in plot_series(series, config, out, args.dpi):
        print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
