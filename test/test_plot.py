"""``agvpm plot``: four non-empty PNG figures from a command-only bag (analysed in memory) and
from an analysed bag (the controller's topics), the same data either way; bad bags end in
one line with status 2."""

from __future__ import annotations

import pathlib
import subprocess
import sys

import numpy as np

from agvpm_testing import ROOT
from test_analyze import bad_bags

BAGS = ROOT / 'bags'
FIGURES = ('agv_paths.png', 'leg_forces.png', 'torques_friction.png', 'limits.png')


def _check_pngs(directory: pathlib.Path) -> None:
    from PIL import Image
    for name in FIGURES:
        path = directory / name
        assert path.is_file() and path.stat().st_size > 10_000, name
        with Image.open(path) as img:
            assert img.format == 'PNG' and img.size[0] >= 500 and img.size[1] >= 400, name
            pixels = np.asarray(img.convert('L'))
        # drawn, not blank: a good share of the pixels differ from the background
        assert np.count_nonzero(pixels < 200) > 0.01 * pixels.size, name


def test_plots_of_a_command_bag_and_of_its_analysis(tmp_path: pathlib.Path) -> None:
    from agvpm_bringup.tools import analyze, plot
    from agvpm_bringup.tools.bagio.reader import Bag
    assert plot.main([str(BAGS / 'takeoff_roll'), '-o', str(tmp_path / 'direct')]) == 0
    _check_pngs(tmp_path / 'direct')
    out = tmp_path / 'analysed'
    assert analyze.main([str(BAGS / 'takeoff_roll'), '-o', str(out), '-q']) == 0
    assert plot.main([str(out), '-o', str(tmp_path / 'from_bag')]) == 0
    _check_pngs(tmp_path / 'from_bag')
    # the figures of both show the same numbers
    from_bag = plot.series_from_bag(Bag(out), 'x')
    config, heading, _ = analyze.load_config(None)
    bag, topic, type_name = analyze.open_input(BAGS / 'takeoff_roll', None)
    commands = analyze.read_commands(bag, topic, type_name, config)
    direct = plot.series_from_analysis(commands, config, np.zeros(3), 'x')
    assert from_bag is not None and from_bag.source == 'bag'
    for a, b in zip(from_bag.agvs, direct.agvs, strict=True):
        np.testing.assert_array_equal(a.t_setpoint, b.t_setpoint)
        np.testing.assert_array_equal(a.b, b.b)
        np.testing.assert_array_equal(a.force, b.force)
        np.testing.assert_array_equal(a.drive_torque, b.drive_torque)
        np.testing.assert_array_equal(a.mu, b.mu)
    np.testing.assert_array_equal(from_bag.q, direct.q)


def test_path_dots_every_period() -> None:
    from agvpm_bringup.tools.plot import _every
    t = np.arange(0.0, 1.0, 0.01)
    np.testing.assert_array_equal(_every(t, 0.1), np.arange(0, 100, 10))
    assert _every(np.zeros(0), 0.1).size == 0


def test_bad_bags_end_in_one_line(tmp_path: pathlib.Path) -> None:
    for what, path in bad_bags(tmp_path).items():
        proc = subprocess.run([sys.executable, '-m', 'agvpm_bringup.tools.plot', str(path),
                               '-o', str(tmp_path / 'plots')], capture_output=True, text=True,
                              timeout=120)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2, (what, proc.returncode, proc.stderr)
        assert len(lines) == 1 and lines[0].startswith('agvpm plot: '), (what, proc.stderr)
        assert 'Traceback' not in proc.stderr, what
    assert not (tmp_path / 'plots').exists()
