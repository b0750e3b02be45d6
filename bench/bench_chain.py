"""Benchmark of the full inverse chain (agvpm_dynamics.chain), batched and streaming.

Batched: ``solve_trajectory`` on 100,000 samples of paper maneuver 1 (platform IK at position,
velocity, acceleration and jerk level, platform inverse dynamics, AGV IK, AGV inverse
dynamics, flags), and each stage alone. Streaming: ``ChainStepper.step`` one sample at a time
(the controller's path), on Python floats and compiled (``compiled=True``), interleaved sample
by sample, median and 99th percentile, and each stage of the float path alone.

Targets: >= 1e6 samples/s batched, < 100 us per single sample.

Usage: python bench/bench_chain.py [--samples N] [--repeats K] [--layout ball_top|ball_bottom]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import _allocator
import numpy as np

from agvpm_agv import SteerTracker, agv_ik, agv_inverse_dynamics, first_motion_heading
from agvpm_dynamics import platform_inverse_dynamics
from agvpm_dynamics.chain import ChainConfig, ChainStepper, solve_trajectory
from agvpm_kinematics import Mechanism, paper_maneuver_1, platform_ik


def _load() -> str:
    if not hasattr(os, 'getloadavg'):
        return 'n/a'
    return ' '.join(f'{x:.2f}' for x in os.getloadavg())


def _best(fn, repeats: int) -> tuple[float, float]:
    """Best wall-clock time of ``fn()`` and best thread CPU time, over ``repeats`` runs."""
    fn()  # warm up (allocations, caches)
    times, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.thread_time()
        fn()
        cpu.append(time.thread_time() - start_cpu)
        times.append(time.perf_counter() - start)
    return min(times), min(cpu)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--samples', type=int, default=100_000)
    parser.add_argument('--repeats', type=int, default=7)
    parser.add_argument('--steps', type=int, default=4000, help='single-sample calls')
    parser.add_argument('--layout', default='ball_bottom', choices=('ball_top', 'ball_bottom'))
    _allocator.add_option(parser)
    args = parser.parse_args()
    _allocator.apply(args)

    config = ChainConfig(mechanism=Mechanism.default(args.layout))
    mech = config.mechanism
    duration = 4.0
    traj = paper_maneuver_1(mech, rate_hz=(args.samples - 1) / duration, duration=duration)
    n = len(traj.t)

    print(f'load average {_load()}')
    # ---- batched
    total, total_cpu = _best(lambda: solve_trajectory(config, traj), args.repeats)
    ik = platform_ik(mech, traj.q, traj.R, traj.q_dot, traj.omega, traj.q_ddot,
                     traj.omega_dot, traj.q_dddot, traj.omega_ddot)
    forces = platform_inverse_dynamics(mech, config.platform, ik, traj.R, traj.omega,
                                       traj.omega_dot, traj.q_ddot, config.limits)
    motion = agv_ik(config.agv, ik.b_dot, ik.b_ddot, ik.b_dddot, time_axis=True)
    stages = {
        'platform IK (4 levels)': lambda: platform_ik(
            mech, traj.q, traj.R, traj.q_dot, traj.omega, traj.q_ddot, traj.omega_dot,
            traj.q_dddot, traj.omega_ddot),
        'platform inverse dynamics': lambda: platform_inverse_dynamics(
            mech, config.platform, ik, traj.R, traj.omega, traj.omega_dot, traj.q_ddot,
            config.limits),
        'AGV IK': lambda: agv_ik(config.agv, ik.b_dot, ik.b_ddot, ik.b_dddot, time_axis=True),
        'AGV inverse dynamics': lambda: agv_inverse_dynamics(config.agv, motion, ik.b_ddot,
                                                             forces.force_on_agv),
    }
    print(f'batched, {n} samples, layout {args.layout} (best of {args.repeats}):')
    print(f'  full chain          {total * 1e3:8.1f} ms  {n / total:12,.0f} samples/s'
          f'  (target >= 1,000,000: {"met" if n / total >= 1e6 else "NOT met"})'
          f'  cpu {total_cpu * 1e3:7.1f} ms')
    for name, fn in stages.items():
        t, t_cpu = _best(fn, args.repeats)
        print(f'  {name:26s}{t * 1e3:8.1f} ms  {n / t:12,.0f} samples/s'
              f'  cpu {t_cpu * 1e3:7.1f} ms')

    # ---- streaming
    k = np.linspace(0, n - 1, args.steps).astype(int)
    dt_k = traj.t[k]
    heading = first_motion_heading(config.agv, ik.b_dot)
    samples = [(traj.q[i], traj.R[i], traj.q_dot[i], traj.omega[i], traj.q_ddot[i],
                traj.omega_dot[i], traj.q_dddot[i], traj.omega_ddot[i]) for i in k]
    steppers = {'float': ChainStepper(config, initial_heading=heading)}
    try:
        start = time.perf_counter()
        steppers['compiled'] = ChainStepper(config, initial_heading=heading, compiled=True)
        print(f'ChainStepper(compiled=True) made in {time.perf_counter() - start:.2f} s '
              '(numba import, compile or cache load)')
    except ValueError as exc:
        print(f'no compiled stepper: {exc}')
    # interleaved in blocks of 100 samples, so that both see the same state of the machine
    # (sample by sample each would evict the other's code from the caches)
    times: dict[str, list[float]] = {name: [] for name in steppers}
    cpu = dict.fromkeys(steppers, 0.0)
    for j0 in range(0, len(samples), 100):
        for name, stepper in steppers.items():
            for j in range(j0, min(j0 + 100, len(samples))):
                start_cpu = time.thread_time()
                start = time.perf_counter()
                stepper.step(dt_k[j], *samples[j])
                times[name].append(time.perf_counter() - start)
                cpu[name] += time.thread_time() - start_cpu
    print(f'single sample, ChainStepper.step ({len(samples) - 10} calls each, interleaved in '
          'blocks of 100):')
    for name, ts in times.items():
        ts = ts[10:]
        median = statistics.median(ts)
        p99 = float(np.percentile(ts, 99))
        print(f'  {name:9s} median {median * 1e6:7.1f} us  p99 {p99 * 1e6:7.1f} us'
              f'  (target < 100 us: {"met" if median < 100e-6 else "NOT met"})'
              f'  cpu {cpu[name] / len(samples) * 1e6:7.1f} us/call')
    print('  float stages alone:')

    one = samples[len(samples) // 2]
    ik1 = platform_ik(mech, *one[:6], one[6], one[7])
    f1 = platform_inverse_dynamics(mech, config.platform, ik1, one[1], one[3], one[5], one[4],
                                   config.limits)
    tracker = SteerTracker(config.agv, initial_heading=heading)
    m1 = tracker.update(ik1.b_dot, ik1.b_ddot, ik1.b_dddot)
    single = {
        'platform IK (4 levels)': lambda: platform_ik(mech, *one[:6], one[6], one[7]),
        'platform inverse dynamics': lambda: platform_inverse_dynamics(
            mech, config.platform, ik1, one[1], one[3], one[5], one[4], config.limits),
        'AGV IK (SteerTracker)': lambda: tracker.update(ik1.b_dot, ik1.b_ddot, ik1.b_dddot,
                                                        dt=1e-3),
        'AGV inverse dynamics': lambda: agv_inverse_dynamics(config.agv, m1, ik1.b_ddot,
                                                             f1.force_on_agv),
    }
    for name, fn in single.items():
        ts = []
        for _ in range(2000):
            start = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - start)
        print(f'    {name:26s}median {statistics.median(ts) * 1e6:7.1f} us')
    print(f'load average after: {_load()}; cpu: thread CPU time (best run, mean per call), '
          'which waiting for a busy CPU does not inflate')


if __name__ == '__main__':
    main()
