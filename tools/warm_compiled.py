"""Fill numba's machine-code cache for every compiled path (run by tools/setup.sh).

The controller makes its compiled chain ready at start-up: ~0.5 s from a warm cache, 20-30 s
of compiling from a cold one. Run once after the sources change, this makes every later
start (and the first large batch of a test or a tool) fast. Prints what it did and how long
it took; without numba it says so and does nothing.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from agvpm_kinematics import compiled


def main() -> int:
    if not compiled.available():
        print('[setup] numba not available (or AGVPM_JIT=0): the float and numpy paths only')
        return 0
    from agvpm_dynamics import platform_inverse_dynamics
    from agvpm_dynamics.chain import ChainConfig, ChainStepper
    from agvpm_kinematics import Mechanism, platform_ik

    start = time.monotonic()
    ChainStepper(ChainConfig(), compiled=True)            # the one-sample chain
    n = compiled.MIN_BATCH                                # the batch paths
    z = np.zeros((n, 3))
    q = np.tile([0.0, 0.0, 0.13], (n, 1))
    R = np.broadcast_to(np.eye(3), (n, 3, 3))
    config = ChainConfig()
    for layout in ('ball_top', 'ball_bottom'):
        mech = Mechanism.default(layout)
        ik = platform_ik(mech, q, R, z, z, z, z, z, z)
        platform_inverse_dynamics(mech, config.platform, ik, R, z, z, z, config.limits)
    print(f'[setup] compiled paths ready in {time.monotonic() - start:.1f} s '
          f'(cache {compiled.cache_dir()})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
