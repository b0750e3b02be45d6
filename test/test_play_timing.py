"""Replay timing of ``agvpm play``: commands at irregular spacing (so that a player that ignored
the spacing, or one whose sleeps accumulate, fails) arrive at a receiver process with the
bag's spacing, scaled by ``--rate``. The receiver stamps arrivals with the monotonic clock,
which all processes of the machine share."""

from __future__ import annotations

import pathlib
import subprocess

import numpy as np
import pytest
from test_bag_support import (
    platform_command, receiver_rows, start_receiver, typestore, write_rosbags_bag)

from agvpm_testing import Procs

pytestmark = pytest.mark.system

T0 = 1_700_000_000_000_000_000


@pytest.mark.parametrize('rate', [1.0, 2.0])
def test_replayed_spacing_matches_the_bag(procs: Procs, tmp_path: pathlib.Path,
                                          rate: float) -> None:
    rng = np.random.default_rng(11)
    n = 150
    gaps = rng.uniform(0.004, 0.040, n - 1)  # s
    log_ns = T0 + np.concatenate([[0], np.cumsum(np.round(gaps * 1e9))]).astype(np.int64)
    store = typestore()
    bag = tmp_path / 'timing'
    write_rosbags_bag(bag, [('/platform/command', 'agvpm_msgs/msg/PlatformCommand', int(t),
                             platform_command(store, float(i))) for i, t in enumerate(log_ns)],
                      store)
    got = start_receiver(procs, '/platform/command', 'agvpm_msgs/msg/PlatformCommand', n)
    player = procs.python('agvpm_bringup.tools.play', str(bag), '--rate', str(rate),
                          '--wait-subscribers', '30', '--wait-nodes', stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE)
    _, err = player.communicate(timeout=90)
    assert player.returncode == 0, err
    rows = receiver_rows(got)
    xs = [store.deserialize_cdr(r['data'], 'agvpm_msgs/msg/PlatformCommand').pose.position.x
          for r in rows]
    assert xs == [float(i) for i in range(n)]
    bag_s = (log_ns - log_ns[0]) * 1e-9 / rate  # when each message is due, from the first
    stats = {}
    for what, key in (('publish', 'src'), ('arrival', 't')):
        # against the bag's schedule, less the constant offset (median) between the clocks
        lateness = np.array([r[key] for r in rows], dtype=np.int64) * 1e-9 - bag_s
        err = lateness - np.median(lateness)
        spacing = np.diff(lateness)
        stats[what] = err
        print(f'\nreplay at rate {rate}, {what} times: schedule error median '
              f'{np.median(np.abs(err)) * 1e3:.3f} ms, p90 '
              f'{np.percentile(np.abs(err), 90) * 1e3:.3f} ms, max '
              f'{np.max(np.abs(err)) * 1e3:.3f} ms; spacing error median '
              f'{np.median(np.abs(spacing)) * 1e3:.3f} ms (bag spacing {gaps.min() * 1e3:.1f} '
              f'to {gaps.max() * 1e3:.1f} ms / rate)')
    # Publish times (DDS source timestamps) are the player's own timing; arrival adds the
    # receiver's scheduling. The test machine (two cores, shared with other test runs) wakes
    # even a bare sleep loop tens of ms late several times in a hundred under load, so the
    # bounds are on the median and the 75th percentile, with only a gross bound on the
    # maximum; a player that ignored the spacing or let its sleeps accumulate misses them by
    # the bag's 4-40 ms spacing.
    pub = np.abs(stats['publish'])
    assert np.median(pub) < 1e-3
    assert np.percentile(pub, 75) < 5e-3
    assert pub.max() < 200e-3
    assert np.median(np.abs(stats['arrival'])) < 2e-3
    # absolute schedule: the end of the bag is as much on time as its middle
    assert np.median(pub[-20:]) < 2e-3
