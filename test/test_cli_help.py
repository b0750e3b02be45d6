"""``--help`` of every node and command prints its usage and exits 0 without starting
anything: asking the maneuver publisher for help must not move the base."""

from __future__ import annotations

import subprocess
import sys

import pytest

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
