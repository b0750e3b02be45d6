"""AgvParams / AgvLimits: defaults, validation and loading from YAML."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from agvpm_agv import AgvLimits, AgvParams

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'agv.yaml'


def test_defaults_and_disc_inertias():
    p = AgvParams()
    assert p.wheel_radius == 0.02 and p.reverse_drive is True
    assert p.wheel_inertia_axial is None and p.wheel_positions is None  # derived
    assert p.axial_inertia == pytest.approx(0.05 * 0.02**2 / 2)
    assert p.diametral_inertia == pytest.approx(0.05 * 0.02**2 / 4)
    assert p.total_mass == pytest.approx(1.15)
    reach = np.hypot(*p.wheel_xy.T) + p.wheel_radius
    np.testing.assert_allclose(reach, p.footprint_radius)
    np.testing.assert_allclose(np.rad2deg(np.arctan2(p.wheel_xy[:, 1], p.wheel_xy[:, 0])),
                               [90, -150, -30])
    q = AgvParams(wheel_mass=0.1, wheel_radius=0.03, wheel_inertia_axial=7e-5)
    assert q.axial_inertia == 7e-5
    assert q.diametral_inertia == pytest.approx(0.1 * 0.03**2 / 4)
    # derived values follow the fields they derive from
    assert AgvParams(footprint_radius=0.08).wheel_xy[0, 1] == pytest.approx(0.06)


def test_immutable_and_value_equality():
    p = AgvParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.wheel_radius = 0.1  # type: ignore[misc]
    with pytest.raises(ValueError):
        p.wheel_xy[0, 0] = 1.0
    given = AgvParams(wheel_positions=p.wheel_xy.ravel().tolist())
    np.testing.assert_array_equal(given.wheel_xy, p.wheel_xy)
    assert given.wheel_positions.shape == (3, 2)
    assert given == AgvParams(wheel_positions=p.wheel_xy)
    assert p == AgvParams() and p != AgvParams(hold_speed=2e-3)


@pytest.mark.parametrize('kwargs, match', [
    ({'wheel_radius': -0.02}, 'wheel_radius'),
    ({'wheel_mass': float('nan')}, 'wheel_mass'),
    ({'body_mass': 'heavy'}, 'body_mass'),
    ({'hold_speed': 0.0}, 'hold_speed'),
    ({'wheel_inertia_axial': -1.0}, 'wheel_inertia_axial'),
    ({'reverse_drive': 'yes'}, 'reverse_drive'),
    ({'wheel_positions': [[0.0, 0.0]] * 2}, 'shape'),
    ({'wheel_positions': [[0.04, 0.0]] * 3}, 'footprint'),
    ({'footprint_radius': 0.01}, 'exceed wheel_radius'),
])
def test_params_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        AgvParams(**kwargs)


def test_limits_defaults_and_validation():
    lim = AgvLimits()
    assert (lim.max_speed, lim.max_acceleration, lim.max_steer_rate,
            lim.max_steer_acceleration) == (1.5, 5.0, 10.0, 100.0)
    with pytest.raises(ValueError, match='max_steer_rate'):
        AgvLimits(max_steer_rate=0)
    with pytest.raises(ValueError, match='unknown AgvLimits'):
        AgvLimits.from_dict({'max_sped': 2.0})


def test_from_dict_rejects_unknown_keys():
    with pytest.raises(ValueError, match=r"unknown AgvParams parameter\(s\) \['wheel_radus'\]"):
        AgvParams.from_dict({'wheel_radus': 0.02})
    assert AgvParams.from_dict({'wheel_radius': 0.025}).wheel_radius == 0.025


def test_packaged_config_matches_defaults():
    assert AgvParams.from_yaml(CONFIG) == AgvParams()
    assert AgvLimits.from_yaml(CONFIG) == AgvLimits()


@pytest.mark.parametrize('text', [
    # plain mapping, nested
    'agv:\n  wheel_radius: 0.03\n  reverse_drive: false\nagv_limits:\n  max_speed: 2.0\n',
    # ROS parameters file, nested
    '/**:\n  ros__parameters:\n    agv:\n      wheel_radius: 0.03\n'
    '      reverse_drive: false\n    agv_limits:\n      max_speed: 2.0\n',
    # ROS parameters file as written by `ros2 param dump` (flat dotted names, node name)
    'agv_driver:\n  ros__parameters:\n    agv.wheel_radius: 0.03\n'
    '    agv.reverse_drive: false\n    agv_limits.max_speed: 2.0\n    use_sim_time: false\n',
])
def test_from_yaml_layouts(tmp_path, text):
    path = tmp_path / 'p.yaml'
    path.write_text(text)
    p = AgvParams.from_yaml(path)
    assert p.wheel_radius == 0.03 and p.reverse_drive is False
    assert p.axial_inertia == pytest.approx(0.05 * 0.03**2 / 2)
    assert AgvLimits.from_yaml(path).max_speed == 2.0


def test_from_yaml_errors(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text('agv:\n  wheel_radius: 0.03\nagv.wheel_radius: 0.04\n')
    with pytest.raises(ValueError, match='both nested and flat'):
        AgvParams.from_yaml(path)
    path.write_text('agv:\n  wheel_positions: [0.0, 0.03, 0.1]\n')
    with pytest.raises(ValueError, match='shape'):
        AgvParams.from_yaml(path)
    path.write_text('a:\n  ros__parameters: {}\nb:\n  ros__parameters: {}\n')
    with pytest.raises(ValueError, match='exactly one node'):
        AgvParams.from_yaml(path)
    path.write_text('- 1\n- 2\n')
    with pytest.raises(ValueError, match='mapping'):
        AgvParams.from_yaml(path)
    path.write_text('agv: 3\n')
    with pytest.raises(ValueError, match='mapping'):
        AgvParams.from_yaml(path)


def test_round_trip_through_flat_parameters_keeps_derivations():
    """Declaring every field with its default (as the driver node does) and overriding one
    in a parameters file must still derive the dependent values from the override."""
    defaults = {f.name: getattr(AgvParams(), f.name) for f in dataclasses.fields(AgvParams)}
    p = AgvParams.from_dict({**defaults, 'wheel_mass': 0.1, 'footprint_radius': 0.08})
    assert p.axial_inertia == pytest.approx(0.1 * 0.02**2 / 2)
    assert p.wheel_xy[0, 1] == pytest.approx(0.06)
    assert AgvParams.from_dict(defaults) == AgvParams()
