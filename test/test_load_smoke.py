"""Short runs of the load benchmark (``bench/bench_load.py``): about 20 s of commands through
the running suite with the recorder on, counted at every stage.

Checked: no command is lost anywhere (published = received by the controller = commands with
all three setpoints at the probe = setpoints and commands in the bag), no process grows by
more than a few MiB, and the latency from a command's send time to the last of its three
setpoints stays below a bound in every window of the run.

At 100 Hz the suite must pass. At 1000 Hz it does not on two cores: the processes together
need more CPU than the machine has (at 500 Hz the controller takes ~57 % of a core, each
driver ~21 %, the observer ~20 %; one command costs the controller ~0.5 ms in-process, see
``bench/bench_latency.py --profile-controller``), so a backlog builds until the queues
overflow; that run is an expected failure (README, Benchmarks and limits).
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys
from typing import Any

import pytest

from agvpm_testing import ROOT

pytestmark = [pytest.mark.system, pytest.mark.slow]

DURATION = 18.0  # s of commands (3 periods of the benchmark move)
WINDOW = 6.0  # s, latency checked per window
RSS_GROWTH = 10.0  # MiB, largest growth of a process over the run
# s, from send to the last setpoint: p99 of every window below this. A backlog detector: a
# queue building up reaches seconds. Measured at 100 Hz with the load average at 9 on two
# cores (other jobs): median 6 ms, p99 0.21 s
LATENCY_P99 = 0.5


def _run(rate: float, tmp_path: pathlib.Path) -> dict[str, Any]:
    out = tmp_path / 'load.json'
    res = subprocess.run(
        [sys.executable, str(ROOT / 'bench' / 'bench_load.py'), '--rate', str(rate),
         '--duration', str(DURATION), '--window', str(WINDOW), '--warmup', '3',
         '--sample-period', '1', '--json', str(out), '--keep', str(tmp_path / 'work')],
        capture_output=True, text=True, timeout=240)
    print(res.stdout[-6000:])
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    results: dict[str, Any] = json.loads(out.read_text())
    return results


def _check(r: dict[str, Any]) -> None:
    c = r['counts']
    problems = []
    published = c['published']
    assert published >= r['rate'] * DURATION * 0.99, c
    for key, value in c.items():
        if key not in ('published', 'controller_rejected') and value != published:
            problems.append(f'{key}: {value} of {published}')
    if c['controller_rejected']:
        problems.append(f'the controller refused {c["controller_rejected"]} commands')
    for name, m in r['memory'].items():
        growth = m['end_MiB'] - m['start_MiB']
        if not growth < RSS_GROWTH:
            problems.append(f'{name}: RSS {m["start_MiB"]:.1f} -> {m["end_MiB"]:.1f} MiB')
    # windows by command time; the last may be a sliver
    for w in r['windows']:
        if w['n'] > 0.5 * r['rate'] * WINDOW and not w['p99'] < LATENCY_P99:
            problems.append(f'latency p99 {w["p99"] * 1e3:.1f} ms in the window from '
                            f'{w["start"]:.0f} s')
    assert not problems, '\n'.join(problems) + f'\n(load average {r["load_average"]})'


def test_load_smoke_100hz(tmp_path: pathlib.Path) -> None:
    _check(_run(100.0, tmp_path))


@pytest.mark.xfail(strict=False, reason='the suite needs more CPU than two cores give at '
                   '1000 Hz (see the module)')
def test_load_smoke_1000hz(tmp_path: pathlib.Path) -> None:
    _check(_run(1000.0, tmp_path))


if __name__ == '__main__':
    sys.exit(subprocess.call([sys.executable, '-m', 'pytest', '-s', __file__]))
