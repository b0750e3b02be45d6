"""Benchmark of the AGV inverse kinematics and inverse dynamics (agvpm_agv).

Batched: ``agv_ik`` on the AGV rates of 100,000 samples of paper maneuver 1 (3 AGVs), with
eq 24 (``dt``) and with the jerk, on the platform IK's own output arrays and on C-contiguous
copies; ``agv_inverse_dynamics`` on the result. Single sample: ``SteerTracker.update`` fed
the samples of the trajectory one after the other (the controller's path), ``agv_ik`` on one
sample, and ``agv_inverse_dynamics`` on one sample.

Each figure is measured in several rounds; the median of the wall-clock time over the rounds
is printed with its spread (min - max), and the median of the CPU time of the benchmark
thread, which waiting for a busy CPU does not inflate. Single-sample rounds time a loop of
many calls and report the time per call. The load average is printed before and after:
the machine may be shared.

Usage: python bench/bench_agv.py [--samples N] [--rounds K] [--calls M] [--layout L]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable, Sequence

import numpy as np

from agvpm_agv import AgvParams, SteerTracker, agv_ik, agv_inverse_dynamics, first_motion_heading
from agvpm_kinematics import Mechanism, paper_maneuver_1, platform_ik


def _load() -> str:
    if not hasattr(os, 'getloadavg'):
        return 'n/a'
    return ' '.join(f'{x:.2f}' for x in os.getloadavg())


def _spread(values: Sequence[float], scale: float, unit: str) -> str:
    med = statistics.median(values)
    return (f'{med * scale:8.2f} {unit}  (min {min(values) * scale:7.2f}, '
            f'max {max(values) * scale:7.2f})')


def _batch_rounds(fn: Callable[[], object], rounds: int) -> tuple[list[float], list[float]]:
    """Wall-clock and thread CPU times of ``fn()``, one value per round."""
    fn()  # warm up
    wall, cpu = [], []
    for _ in range(rounds):
        start, start_cpu = time.perf_counter(), time.thread_time()
        fn()
        cpu.append(time.thread_time() - start_cpu)
        wall.append(time.perf_counter() - start)
    return wall, cpu


def _loop_rounds(fn: Callable[[int], object], calls: int,
                 rounds: int) -> tuple[list[float], list[float]]:
    """Per-call wall-clock and CPU time of ``fn(k)`` for k = 0..calls-1, one per round."""
    for k in range(min(calls, 200)):
        fn(k)
    wall, cpu = [], []
    for _ in range(rounds):
        start, start_cpu = time.perf_counter(), time.thread_time()
        for k in range(calls):
            fn(k)
        cpu.append((time.thread_time() - start_cpu) / calls)
        wall.append((time.perf_counter() - start) / calls)
    return wall, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--samples', type=int, default=100_000)
    parser.add_argument('--rounds', type=int, default=11)
    parser.add_argument('--calls', type=int, default=4000, help='single-sample calls per round')
    parser.add_argument('--layout', default='ball_top', choices=('ball_top', 'ball_bottom'))
    args = parser.parse_args()

    print(f'numpy {np.__version__}, {os.cpu_count()} CPUs, load average {_load()}')
    mech = Mechanism.default(args.layout)
    duration = 4.0
    traj = paper_maneuver_1(mech, rate_hz=(args.samples - 1) / duration, duration=duration)
    n = len(traj.t)
    dt = float(traj.t[1] - traj.t[0])
    ik = platform_ik(mech, traj.q, traj.R, traj.q_dot, traj.omega, traj.q_ddot,
                     traj.omega_dot, traj.q_dddot, traj.omega_ddot)
    assert ik.b_dot is not None and ik.b_ddot is not None and ik.b_dddot is not None
    b_dot, b_ddot, b_dddot = ik.b_dot, ik.b_ddot, ik.b_dddot
    c_dot, c_ddot, c_dddot = (np.ascontiguousarray(x) for x in (b_dot, b_ddot, b_dddot))
    params = AgvParams()
    rng = np.random.default_rng(0)
    force = np.ascontiguousarray(rng.normal(0.0, 3.0, (n, 3, 3)))
    motion = agv_ik(params, b_dot, b_ddot, b_dddot, time_axis=True)

    batched: dict[str, Callable[[], object]] = {
        'agv_ik, eq 24 (dt), IK arrays': lambda: agv_ik(params, b_dot, b_ddot, dt=dt,
                                                        time_axis=True),
        'agv_ik, jerk, IK arrays': lambda: agv_ik(params, b_dot, b_ddot, b_dddot,
                                                  time_axis=True),
        'agv_ik, eq 24 (dt), C arrays': lambda: agv_ik(params, c_dot, c_ddot, dt=dt,
                                                       time_axis=True),
        'agv_ik, jerk, C arrays': lambda: agv_ik(params, c_dot, c_ddot, c_dddot,
                                                 time_axis=True),
        'agv_inverse_dynamics': lambda: agv_inverse_dynamics(params, motion, b_ddot, force),
    }
    print(f'\nbatched, {n} samples x 3 AGVs, layout {args.layout} '
          f'(median of {args.rounds} rounds)')
    for name, fn in batched.items():
        ts, cpu = _batch_rounds(fn, args.rounds)
        rate = n / statistics.median(ts)
        print(f'  {name:34s}{_spread(ts, 1e3, "ms")}  {rate:12,.0f} samples/s'
              f'  cpu {statistics.median(cpu) * 1e3:7.2f} ms')

    # Single samples: the (3, 3) arrays platform_ik returns for one pose.
    m_calls = min(args.calls, n)
    idx = np.linspace(0, n - 1, m_calls).astype(int)
    sv = [np.ascontiguousarray(b_dot[i]) for i in idx]
    sa = [np.ascontiguousarray(b_ddot[i]) for i in idx]
    sj = [np.ascontiguousarray(b_dddot[i]) for i in idx]
    sf = [np.ascontiguousarray(force[i]) for i in idx]
    heading = first_motion_heading(params, b_dot)
    tracker = SteerTracker(params, initial_heading=heading)
    tracker_dt = SteerTracker(params, initial_heading=heading)
    step = float(traj.t[idx[1]] - traj.t[idx[0]])
    motions = [motion[i] for i in idx]
    prev = [motion.steer_angle[max(i - 1, 0)] for i in idx]
    single: dict[str, Callable[[int], object]] = {
        'SteerTracker.update, jerk': lambda k: tracker.update(sv[k], sa[k], sj[k]),
        'SteerTracker.update, eq 24 (dt)': lambda k: tracker_dt.update(sv[k], sa[k], dt=step),
        'agv_ik, one sample, jerk': lambda k: agv_ik(params, sv[k], sa[k], sj[k],
                                                     initial_heading=prev[k]),
        'agv_inverse_dynamics, one sample': lambda k: agv_inverse_dynamics(
            params, motions[k], sa[k], sf[k]),
    }
    print(f'\nsingle sample, 3 AGVs ({m_calls} consecutive samples per round, '
          f'median of {args.rounds} rounds)')
    for name, call in single.items():
        if name.startswith('SteerTracker'):
            # each round streams the trajectory from its start
            def run(k: int, call: Callable[[int], object] = call) -> object:
                if k == 0:
                    tracker.reset(heading)
                    tracker_dt.reset(heading)
                return call(k)
            ts, cpu = _loop_rounds(run, m_calls, args.rounds)
        else:
            ts, cpu = _loop_rounds(call, m_calls, args.rounds)
        print(f'  {name:34s}{_spread(ts, 1e6, "us")}  cpu {statistics.median(cpu) * 1e6:7.2f} us')
    print(f'\nload average after: {_load()}')


if __name__ == '__main__':
    main()
