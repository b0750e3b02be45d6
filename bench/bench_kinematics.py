"""Benchmark of the platform IK (position, velocity, acceleration) and the AGV IK.

Batched: ``platform_ik`` on 100,000 samples of paper maneuver 1, then ``agv_ik`` on its AGV
velocities and accelerations, alone and together. Single sample: the same calls on one pose
(the controller's path), median over many calls.

Targets: >= 2e6 samples/s batched and < 50 us per single sample.

Usage: python bench/bench_kinematics.py [--samples N] [--repeats K] [--calls M]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable
from functools import partial
from typing import Any

import _allocator
import numpy as np

from agvpm_kinematics import Mechanism, PlatformIK, Trajectory, paper_maneuver_1, platform_ik

try:
    from agvpm_agv import AgvParams, agv_ik
except ImportError as exc:  # the AGV package is optional for this benchmark
    AGV_IMPORT_ERROR: str | None = str(exc)
else:
    AGV_IMPORT_ERROR = None


def _batch_times(fn: Callable[[], object], repeats: int) -> tuple[list[float], list[float]]:
    """Wall-clock and thread CPU times of ``fn()``, one per run."""
    fn()  # warm up
    out, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.thread_time()
        fn()
        cpu.append(time.thread_time() - start_cpu)
        out.append(time.perf_counter() - start)
    return out, cpu


def _single_median(fn: Callable[[], object], calls: int) -> tuple[float, float]:
    """Median wall-clock time of one call, and the mean thread CPU time per call."""
    for _ in range(100):
        fn()
    out = []
    start_cpu = time.thread_time()
    for _ in range(calls):
        start = time.perf_counter()
        fn()
        out.append(time.perf_counter() - start)
    return statistics.median(out), (time.thread_time() - start_cpu) / calls


def _ik(mech: Mechanism, traj: Trajectory, k: slice | int) -> PlatformIK:
    return platform_ik(mech, traj.q[k], traj.R[k], traj.q_dot[k], traj.omega[k],
                       traj.q_ddot[k], traj.omega_dot[k])


def _agv(params: Any, ik: PlatformIK, dt: float, time_axis: bool) -> object:
    return agv_ik(params, ik.b_dot, ik.b_ddot, dt=dt, time_axis=time_axis)


def _both(mech: Mechanism, traj: Trajectory, k: slice | int, params: Any, dt: float,
          time_axis: bool) -> object:
    return _agv(params, _ik(mech, traj, k), dt, time_axis)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--samples', type=int, default=100_000)
    parser.add_argument('--repeats', type=int, default=9)
    parser.add_argument('--calls', type=int, default=5000, help='single-sample calls')
    _allocator.add_option(parser)
    args = parser.parse_args()
    _allocator.apply(args)

    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else float('nan')
    print(f'numpy {np.__version__}, {os.cpu_count()} CPUs, load average {load:.2f}')
    if AGV_IMPORT_ERROR is not None:
        print(f'agvpm_agv not importable ({AGV_IMPORT_ERROR}): platform IK only')
    duration = 4.0
    for layout in ('ball_top', 'ball_bottom'):
        mech = Mechanism.default(layout)
        traj = paper_maneuver_1(mech, rate_hz=(args.samples - 1) / duration, duration=duration)
        n = len(traj.t)
        dt = float(traj.t[1] - traj.t[0])
        everything = slice(None)
        mid = n // 2
        batched: dict[str, Callable[[], object]] = {
            'platform IK (pos+vel+acc)': partial(_ik, mech, traj, everything)}
        single: dict[str, Callable[[], object]] = {
            'platform IK (pos+vel+acc)': partial(_ik, mech, traj, mid)}
        if AGV_IMPORT_ERROR is None:
            params = AgvParams()
            batched['AGV IK'] = partial(_agv, params, _ik(mech, traj, everything), dt, True)
            batched['platform IK + AGV IK'] = partial(_both, mech, traj, everything, params,
                                                      dt, True)
            single['AGV IK'] = partial(_agv, params, _ik(mech, traj, mid), dt, False)
            single['platform IK + AGV IK'] = partial(_both, mech, traj, mid, params, dt, False)
        print(f'\n{layout}: batched, {n} samples (best / median of {args.repeats} runs)')
        for name, fn in batched.items():
            ts, cpu = _batch_times(fn, args.repeats)
            best, med = min(ts), statistics.median(ts)
            print(f'  {name:28s} {best * 1e3:7.1f} / {med * 1e3:7.1f} ms'
                  f'  {n / best:12,.0f} / {n / med:12,.0f} samples/s'
                  f'  (>= 2e6/s at the median: {"met" if n / med >= 2e6 else "NOT met"})'
                  f'  cpu {statistics.median(cpu) * 1e3:7.1f} ms')
        print(f'{layout}: single sample (median of {args.calls} calls)')
        for name, fn in single.items():
            med, cpu_call = _single_median(fn, args.calls)
            print(f'  {name:28s} {med * 1e6:7.1f} us'
                  f'  (< 50 us: {"met" if med < 50e-6 else "NOT met"})'
                  f'  cpu {cpu_call * 1e6:7.1f} us/call')
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else float('nan')
    print(f'\nload average after: {load:.2f}; cpu: thread CPU time (median per run, mean per '
          'call), which waiting for a busy CPU does not inflate')
    print('note: each 100,000-sample platform IK call writes ~70 MB of fresh output arrays; '
          'their first touch (page faults) is part of the batched figures.')


if __name__ == '__main__':
    main()
