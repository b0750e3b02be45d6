"""``--help`` of every node and command prints its usage and exits 0 without starting
anything: asking the maneuver publisher for help must not move the base."""

from __future__ import annotations

import subprocess
import sys

import pytest

from agvpm_testing import ROOT

MODULES = {'maneuver': 'agvpm_bringup.nodes.maneuver',
           'agv_driver': 'agvpm_agv.nodes.agv_driver',
           'controller': 'agvpm_bringup.nodes.controller',
           'observer': 'agvpm_bringup.nodes.observer'}


@pytest.mark.parametrize('name', sorted(MODULES))
@pytest.mark.parametrize('flag', ['--help', '-h'])
def test_node_help_prints_usage_and_starts_nothing(name: str, flag: str) -> None:
    res = subprocess.run([sys.executable, '-m', MODULES[name], flag], capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith(f'usage: agvpm {name} [--ros-args'), res.stdout
    # nothing was started: no node logged, nothing published
    assert '[INFO]' not in res.stdout + res.stderr and 'publish' not in res.stderr, res.stderr


def test_help_after_ros_args_is_left_to_ros() -> None:
    from agvpm_agv.nodes.common import help_requested
    assert help_requested(['x', '--help'], 'p', 'doc')
    assert not help_requested(['x', '--ros-args', '-p', 'a:=1'], 'p', 'doc')
    assert not help_requested(['x', '--ros-args', '--help'], 'p', 'doc')


def test_smoke_help() -> None:
    res = subprocess.run([sys.executable, '-m', 'agvpm_bringup.tools.smoke', '--help'],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stdout.startswith('usage: agvpm smoke'), res.stderr


def test_closed_stdout_and_agvpm_run_misuse_end_quietly() -> None:
    """``agvpm bag info B | head -1`` ended in a BrokenPipeError traceback; ``agvpm run``
    without a package said "$1: unbound variable"."""
    res = subprocess.run(f'{ROOT}/agvpm bag info {ROOT}/bags/paper_maneuver_1 | head -1',
                         shell=True, capture_output=True, text=True, timeout=120)
    assert res.stdout.startswith('Bag:') and 'Traceback' not in res.stderr, res.stderr
    for args in ([], ['agvpm_bringup', 'no_such_tool']):
        res = subprocess.run([str(ROOT / 'agvpm'), 'run', *args], capture_output=True,
                             text=True, timeout=60)
        assert res.returncode == 2 and 'unbound' not in res.stderr, res.stderr
        assert res.stderr.startswith(('usage: agvpm run', 'agvpm run: no console script'))
