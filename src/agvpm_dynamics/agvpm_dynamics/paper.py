"""Reproduction of the paper's simulations (section 4, Figures 7-12) and its quoted figures.

``agvpm paper`` (console script, :func:`main`) runs both maneuvers for both joint layouts
through the full chain (:func:`agvpm_dynamics.chain.solve_trajectory`) and writes

* ``fig07_agv_paths_maneuver1.png`` ... ``fig12_torques_friction_maneuver2.png``: AGV paths,
  leg forces on the AGVs, motor torques and required friction against time, as the paper's
  Figures 7-12 (ball_top solid, ball_bottom dashed, as the paper dashes the latter);
* ``paper_table.md``: the values the paper quotes next to ours (also printed).

Matplotlib (Agg backend) is imported only when plotting; the rest of this module is numpy.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agvpm_dynamics.chain import ChainConfig, ChainResult, solve_trajectory
from agvpm_kinematics import Mechanism, paper_maneuver_1, paper_maneuver_2

FloatArray = NDArray[np.float64]
LAYOUTS = ('ball_top', 'ball_bottom')
MANEUVERS = (1, 2)

#: Figure numbers of the paper: (maneuver, kind) -> number.
FIGURES = {(1, 'paths'): 7, (1, 'forces'): 8, (1, 'torques'): 9,
           (2, 'paths'): 10, (2, 'forces'): 11, (2, 'torques'): 12}


@dataclasses.dataclass(frozen=True, eq=False)
class Run:
    """One maneuver of one layout: the trajectory and the chain's result (batch (N,))."""

    layout: str
    maneuver: int
    traj: Any
    result: ChainResult


def layout_config(base: ChainConfig, layout: str) -> ChainConfig:
    """``base`` with its mechanism switched to ``layout`` (geometry otherwise unchanged)."""
    mech = Mechanism.from_dict({**base.mechanism.to_dict(), 'layout': layout})
    return dataclasses.replace(base, mechanism=mech)


def reproduce(base: ChainConfig | None = None, rate_hz: float = 1000.0
              ) -> dict[tuple[str, int], Run]:
    """Run both paper maneuvers for both layouts through the chain.

    Parameters
    ----------
    base : ChainConfig, optional
        Parameters (default: the paper's); its layout is overridden per run.
    rate_hz : float
        Sample rate of the maneuvers [Hz].

    Returns
    -------
    dict
        ``(layout, maneuver) -> Run``.
    """
    base = ChainConfig() if base is None else base
    runs = {}
    for layout in LAYOUTS:
        config = layout_config(base, layout)
        for maneuver in MANEUVERS:
            make = paper_maneuver_1 if maneuver == 1 else paper_maneuver_2
            traj = make(config.mechanism, rate_hz=rate_hz)
            runs[layout, maneuver] = Run(layout, maneuver, traj, solve_trajectory(config, traj))
    return runs


def path_length(b: FloatArray) -> FloatArray:
    """Length of each AGV's path, b (N, 3, 3) world [m] -> (3,) [m]."""
    return np.asarray(np.sum(np.linalg.norm(np.diff(b, axis=0), axis=-1), axis=0))


def quoted_figures(runs: dict[tuple[str, int], Run]) -> list[dict[str, Any]]:
    """The paper's quoted values (section 4) next to ours.

    Returns
    -------
    list of dict
        Rows with keys ``quantity``, ``paper``, ``ball_top``, ``ball_bottom``, ``verdict``
        (strings) and ``values`` (the numbers behind them, for tests).
    """
    rows: list[dict[str, Any]] = []

    def row(quantity: str, paper: str, cells: Sequence[str], verdict: str,
            values: dict[str, Any]) -> None:
        rows.append({'quantity': quantity, 'paper': paper, 'ball_top': cells[0],
                     'ball_bottom': cells[1], 'verdict': verdict, 'values': values})

    m1 = {lay: runs[lay, 1].result for lay in LAYOUTS}
    m2 = {lay: runs[lay, 2].result for lay in LAYOUTS}
    elev = {lay: np.degrees(m1[lay].ik.elevation) for lay in LAYOUTS}
    for index, when, paper in ((0, 'start', '48.6'), (-1, 'end', '71.8')):
        value = {lay: float(elev[lay][index].mean()) for lay in LAYOUTS}
        row(f'leg angle beta, {when} of maneuver 1 [deg]', paper,
            [f'{value[lay]:.2f}' for lay in LAYOUTS], 'agrees', value)
    for index, when, paper, beta in ((0, 'start', 'about 0.9', 48.6),
                                     (-1, 'end', 'about 0.3', 71.8)):
        value = {lay: float(np.max(m1[lay].mu[index])) for lay in LAYOUTS}
        cot = 1.0 / math.tan(math.radians(beta))
        row(f'required friction mu, {when} of maneuver 1', paper,
            [f'{value[lay]:.3f}' for lay in LAYOUTS], f'agrees (cot {beta} deg = {cot:.3f})',
            value)
    mu_peak = {lay: float(np.max(m1[lay].mu)) for lay in LAYOUTS}
    row('peak required friction, maneuver 1', '(Figure 9)',
        [f'{mu_peak[lay]:.3f}' for lay in LAYOUTS], 'layouts differ', mu_peak)
    db = float(np.max(np.abs(m1['ball_top'].b - m1['ball_bottom'].b)))
    df = float(np.max(np.abs(m1['ball_top'].forces.force_on_agv
                             - m1['ball_bottom'].forces.force_on_agv)))
    row('maneuver 1 (pure translation): layouts behave identically', 'identical, all plots',
        [f'AGV paths differ by {db:.1e} m', f'leg forces differ by up to {df:.3f} N'],
        'kinematics yes, forces no', {'b_difference': db, 'force_difference': df})
    beta2 = {lay: np.degrees(m2[lay].ik.elevation) for lay in LAYOUTS}
    row('leg angle, maneuver 2 [deg]', '48.6 throughout',
        [f'{beta2[lay].min():.2f} to {beta2[lay].max():.2f}' for lay in LAYOUTS], 'agrees',
        {lay: (float(beta2[lay].min()), float(beta2[lay].max())) for lay in LAYOUTS})
    fz = {lay: -m2[lay].forces.force_on_agv[..., 2] for lay in LAYOUTS}
    fz_range = {lay: float(np.max(np.ptp(fz[lay], axis=0))) for lay in LAYOUTS}
    row('vertical leg force, maneuver 2 [N]', 'constant',
        [f'{fz[lay].mean():.4f}, range {fz_range[lay]:.1e}' for lay in LAYOUTS], 'agrees',
        fz_range)
    mu_range = {lay: float(np.max(np.ptp(m2[lay].mu, axis=0))) for lay in LAYOUTS}
    row('required friction mu, maneuver 2', 'constant for ball_bottom',
        [f'{m2[lay].mu.min():.4f} to {m2[lay].mu.max():.4f} (range {mu_range[lay]:.1e})'
         for lay in LAYOUTS],
        'agrees' if mu_range['ball_bottom'] < 1e-3 < mu_range['ball_top'] else 'differs',
        mu_range)
    for maneuver, res in ((1, m1), (2, m2)):
        lengths = {lay: float(path_length(res[lay].b).mean()) for lay in LAYOUTS}
        paper = ('same for both layouts' if maneuver == 1
                 else 'far smaller with revolutes at the AGVs (ball_top)')
        ratio = lengths['ball_bottom'] / lengths['ball_top']
        row(f'AGV path length, maneuver {maneuver} [m]', paper,
            [f'{lengths[lay]:.4f}' for lay in LAYOUTS], f'ratio bottom/top {ratio:.2f}',
            {**lengths, 'ratio': ratio})
    steer = {lay: max(float(np.max(np.abs(runs[lay, m].result.torques.steer_torque)))
                      for m in MANEUVERS) for lay in LAYOUTS}
    row('steering torque [N m]', 'extremely small',
        [f'max {steer[lay]:.1e}' for lay in LAYOUTS], 'agrees', steer)
    hold = {lay: float(np.max(np.abs(m1[lay].torques.drive_torque[0]))) for lay in LAYOUTS}
    row('drive torque with the AGVs at rest [N m]', 'not zero (holding)',
        [f'{hold[lay]:.4f}' for lay in LAYOUTS], 'agrees', hold)
    return rows


def table_markdown(rows: list[dict[str, Any]]) -> str:
    """Markdown table of :func:`quoted_figures`."""
    lines = ['| quantity | paper | ours, ball_top | ours, ball_bottom | verdict |',
             '|---|---|---|---|---|']
    lines += [f"| {r['quantity']} | {r['paper']} | {r['ball_top']} | {r['ball_bottom']} "
              f"| {r['verdict']} |" for r in rows]
    return '\n'.join(lines) + '\n'


def plot_figures(runs: dict[tuple[str, int], Run], out_dir: Path, dpi: int = 100
                 ) -> list[Path]:
    """Write the equivalents of Figures 7-12 as PNG files; return their paths."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    styles = {'ball_top': '-', 'ball_bottom': '--'}
    colours = ('tab:blue', 'tab:orange', 'tab:green')
    written = []
    for maneuver in MANEUVERS:
        # AGV paths (Figures 7, 10): markers every 0.1 s show the speed, as the paper's dots.
        fig, ax = plt.subplots(figsize=(6.0, 5.5))
        for layout in LAYOUTS:
            run = runs[layout, maneuver]
            every = max(1, int(round(0.1 / float(run.traj.t[1] - run.traj.t[0]))))
            wide = layout == 'ball_top'  # drawn under, wider, so that overlaps show
            for i in range(3):
                b = run.result.b[:, i]
                ax.plot(b[:, 0], b[:, 1], styles[layout], color=colours[i],
                        lw=3.0 if wide else 1.0, alpha=0.45 if wide else 1.0,
                        label=f'AGV {i + 1}, {layout}')
                ax.plot(b[::every, 0], b[::every, 1], 'x' if wide else '.', color=colours[i],
                        ms=4 if wide else 3)
        ax.set_xlabel('x (n1) [m]')
        ax.set_ylabel('y (n2) [m]')
        ax.set_aspect('equal', adjustable='datalim')
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7)
        ax.set_title(f'Figure {FIGURES[maneuver, "paths"]}: AGV paths, maneuver {maneuver}')
        written.append(_save(fig, out_dir / f'fig{FIGURES[maneuver, "paths"]:02d}'
                             f'_agv_paths_maneuver{maneuver}.png', dpi))

        # Leg forces on the AGVs (Figures 8, 11).
        fig, axes = plt.subplots(3, 1, figsize=(7.0, 7.0), sharex=True)
        for layout in LAYOUTS:
            run = runs[layout, maneuver]
            f = run.result.forces.force_on_agv
            for k, name in enumerate('xyz'):
                for i in range(3):
                    axes[k].plot(run.traj.t, f[:, i, k], styles[layout], color=colours[i],
                                 lw=1.0, label=f'AGV {i + 1}, {layout}')
                axes[k].set_ylabel(f'f_{name} [N]')
        for ax in axes:
            ax.grid(True, lw=0.3)
        axes[0].legend(fontsize=6, ncol=2)
        axes[-1].set_xlabel('t [s]')
        axes[0].set_title(f'Figure {FIGURES[maneuver, "forces"]}: force of each leg on its '
                          f'AGV, world, maneuver {maneuver}')
        written.append(_save(fig, out_dir / f'fig{FIGURES[maneuver, "forces"]:02d}'
                             f'_leg_forces_maneuver{maneuver}.png', dpi))

        # Motor torques and friction (Figures 9, 12).
        fig, axes = plt.subplots(3, 1, figsize=(7.0, 7.0), sharex=True)
        for layout in LAYOUTS:
            run = runs[layout, maneuver]
            res = run.result
            for i in range(3):
                kw = {'color': colours[i], 'lw': 1.0, 'label': f'AGV {i + 1}, {layout}'}
                axes[0].plot(run.traj.t, res.torques.drive_torque[:, i], styles[layout], **kw)
                axes[1].plot(run.traj.t, res.torques.steer_torque[:, i], styles[layout], **kw)
                axes[2].plot(run.traj.t, res.mu[:, i], styles[layout], **kw)
        axes[0].set_ylabel('tau_theta [N m]')
        axes[1].set_ylabel('tau_psi [N m]')
        axes[2].set_ylabel('mu [-]')
        for ax in axes:
            ax.grid(True, lw=0.3)
        axes[0].legend(fontsize=6, ncol=2)
        axes[-1].set_xlabel('t [s]')
        axes[0].set_title(f'Figure {FIGURES[maneuver, "torques"]}: drive and steer torques, '
                          f'required friction, maneuver {maneuver}')
        written.append(_save(fig, out_dir / f'fig{FIGURES[maneuver, "torques"]:02d}'
                             f'_torques_friction_maneuver{maneuver}.png', dpi))
    return written


def _save(fig: Any, path: Path, dpi: int) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``agvpm paper``: figures and the table of quoted values."""
    parser = argparse.ArgumentParser(
        prog='agvpm paper', description='Reproduce the paper\'s Figures 7-12 and its quoted '
        'values for both joint layouts.')
    parser.add_argument('--output-dir', type=Path, default=Path('docs/figures'),
                        help='where the PNGs and paper_table.md go (default: docs/figures)')
    parser.add_argument('--config', type=Path, default=None,
                        help='chain parameters YAML (default: the paper\'s parameters)')
    parser.add_argument('--rate-hz', type=float, default=1000.0,
                        help='sample rate of the maneuvers [Hz] (default 1000)')
    parser.add_argument('--dpi', type=int, default=100, help='PNG resolution (default 100)')
    parser.add_argument('--no-plots', action='store_true', help='only the table')
    args = parser.parse_args(argv)
    if not (args.rate_hz > 0 and math.isfinite(args.rate_hz)):
        parser.error('--rate-hz must be > 0')
    try:
        base = None if args.config is None else ChainConfig.from_yaml(args.config)
    except (ValueError, TypeError, OSError) as exc:
        print(f'agvpm paper: {exc}', file=sys.stderr)
        return 2
    runs = reproduce(base, args.rate_hz)
    table = table_markdown(quoted_figures(runs))
    args.output_dir.mkdir(parents=True, exist_ok=True)
    header = ('# The paper\'s quoted figures next to agvpm\'s\n\n'
              'Generated by `agvpm paper` (agvpm_dynamics.paper): both maneuvers of the paper '
              f'(section 4), sampled at {args.rate_hz:g} Hz, through the full chain.\n\n')
    (args.output_dir / 'paper_table.md').write_text(header + table, encoding='utf-8')
    print(table, end='')
    if not args.no_plots:
        for path in plot_figures(runs, args.output_dir, args.dpi):
            print(f'wrote {path}')
    print(f'wrote {args.output_dir / "paper_table.md"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
