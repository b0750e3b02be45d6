"""Benchmark of the platform IK (position, velocity, acceleration) and the AGV IK.

Batched: ``platform_ik`` on 100,000 samples of paper maneuver 1, then ``agv_ik`` on its AGV
velocities and accelerations, alone and together. Single sample: the same calls on one pose
(the controller's path), median over many calls.

Targets: >= 2e6 samples/s batched (platform IK + AGV IK) and < 50 us per single sample.

Usage: python bench/bench_kinematics.py [--samples N] [--repeats K] [--calls M]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from agvpm_kinematics import Mechanism, paper_maneuver_1, platform_ik

try:
    from agvpm_agv import AgvParams, agv_ik
except ImportError as exc:  # the AGV package is optional for this benchmark
    AGV_IMPORT_ERROR: str | None = str(exc)
else:
    AGV_IMPORT_ERROR = None


def _times(fn: Callable[[], object], repeats: int) -> list[float]:
    fn()  # warm up
    out = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        out.append(time.perf_counter() - start)
    return out


def _single_median(fn: Callable[[], object], calls: int) -> float:
    for _ in range(100):
        fn()
    out = []
    for _ in range(calls):
        start = time.perf_counter()
        fn()
        out.append(time.perf_counter() - start)
    return statistics.median(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--samples', type=int, default=100_000)
    parser.add_argument('--repeats', type=int, default=9)
    parser.add_argument('--calls', type=int, default=5000, help='single-sample calls')
    args = parser.parse_args()

    duration = 4.0
    if AGV_IMPORT_ERROR is not None:
        print(f'agvpm_agv not importable ({AGV_IMPORT_ERROR}): platform IK only')
    for layout in ('ball_top', 'ball_bottom'):
        mech = Mechanism.default(layout)
        traj = paper_maneuver_1(mech, rate_hz=(args.samples - 1) / duration, duration=duration)
        n = len(traj.t)
        dt = float(traj.t[1] - traj.t[0])

        def ik_batch(mech: Mechanism = mech, traj=traj):  # type: ignore[no-untyped-def]
            return platform_ik(mech, traj.q, traj.R, traj.q_dot, traj.omega, traj.q_ddot,
                               traj.omega_dot)

        stages: dict[str, Callable[[], object]] = {'platform IK (pos+vel+acc)': ik_batch}
        if AGV_IMPORT_ERROR is None:
            params = AgvParams()
            ik = ik_batch()

            def agv_batch(ik=ik, params=params, dt=dt):  # type: ignore[no-untyped-def]
                return agv_ik(params, ik.b_dot, ik.b_ddot, dt=dt, time_axis=True)

            def both_batch(ik_batch=ik_batch, params=params, dt=dt):  # type: ignore[no-untyped-def]
                out = ik_batch()
                return agv_ik(params, out.b_dot, out.b_ddot, dt=dt, time_axis=True)

            stages['AGV IK'] = agv_batch
            stages['platform IK + AGV IK'] = both_batch
        print(f'\n{layout}: batched, {n} samples (best / median of {args.repeats})')
        for name, fn in stages.items():
            ts = _times(fn, args.repeats)
            best, med = min(ts), statistics.median(ts)
            line = (f'  {name:28s} {best * 1e3:7.1f} / {med * 1e3:7.1f} ms'
                    f'  {n / best:12,.0f} / {n / med:12,.0f} samples/s')
            if name.startswith('platform IK +') or (AGV_IMPORT_ERROR and name.startswith('plat')):
                line += f'  (target >= 2,000,000 at the median: ' \
                        f'{"met" if n / med >= 2e6 else "NOT met"})'
            print(line)

        k = n // 2
        one = (traj.q[k].copy(), traj.R[k].copy(), traj.q_dot[k].copy(), traj.omega[k].copy(),
               traj.q_ddot[k].copy(), traj.omega_dot[k].copy())

        def ik_one(mech: Mechanism = mech, one=one):  # type: ignore[no-untyped-def]
            return platform_ik(mech, *one)

        singles: dict[str, Callable[[], object]] = {'platform IK (pos+vel+acc)': ik_one}
        if AGV_IMPORT_ERROR is None:
            ik1 = ik_one()

            def agv_one(ik1=ik1, params=params):  # type: ignore[no-untyped-def]
                return agv_ik(params, ik1.b_dot, ik1.b_ddot, time_axis=False)

            def both_one(ik_one=ik_one, params=params):  # type: ignore[no-untyped-def]
                out = ik_one()
                return agv_ik(params, out.b_dot, out.b_ddot, time_axis=False)

            singles['AGV IK'] = agv_one
            singles['platform IK + AGV IK'] = both_one
        print(f'{layout}: single sample (median of {args.calls} calls)')
        for name, fn in singles.items():
            med = _single_median(fn, args.calls)
            line = f'  {name:28s} {med * 1e6:7.1f} us'
            if name.startswith('platform IK +') or (AGV_IMPORT_ERROR and name.startswith('plat')):
                line += f'  (target < 50 us: {"met" if med < 50e-6 else "NOT met"})'
            print(line)
    print('\nnote: the batched figures include the first touch of ~70 MB of fresh output '
          'arrays per 100,000-sample call (page faults when the allocator returns freed '
          'memory to the OS); numpy', np.__version__)


if __name__ == '__main__':
    main()
