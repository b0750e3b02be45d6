"""Mechanism geometry: defaults and conventions, loaders, validation."""

import math

import numpy as np
import pytest

from agvpm_kinematics import Mechanism, radial_leg_plane_angle

CONFIG = __import__('pathlib').Path(__file__).resolve().parents[1] / 'config' / 'mechanism.yaml'


def test_default_is_the_paper_mechanism():
    for layout in ('ball_top', 'ball_bottom'):
        m = Mechanism.default(layout)
        assert m.layout == layout
        np.testing.assert_array_equal(m.leg_length, [0.2, 0.2, 0.2])
        np.testing.assert_allclose(np.linalg.norm(m.attach_platform[:, :2], axis=1), 0.06)
        np.testing.assert_allclose(np.degrees(np.arctan2(m.attach_platform[:, 1],
                                                         m.attach_platform[:, 0])) % 360,
                                   [90.0, 210.0, 330.0], atol=1e-12)
        np.testing.assert_array_equal(m.attach_platform[:, 2], 0.0)
    assert Mechanism.default().layout == 'ball_bottom'


def test_radial_leg_planes_lean_outward():
    """d_i points from the AGV toward the platform centre; x_i is normal to the leg plane."""
    m = Mechanism.default('ball_top')
    d, x = m.leg_plane_direction, m.joint_axis
    radial = m.attach_platform / np.linalg.norm(m.attach_platform, axis=1, keepdims=True)
    np.testing.assert_allclose(d, -radial, atol=1e-15)
    np.testing.assert_allclose(np.sum(d * x, axis=1), 0.0, atol=1e-16)
    np.testing.assert_allclose(np.cross(x, d), np.tile([0.0, 0.0, 1.0], (3, 1)), atol=1e-15)
    # alpha from n2 toward n1 (clockwise seen from above): the leg at azimuth 90 deg (on +n2)
    # has its plane direction along -n2, i.e. alpha = +-180 deg.
    assert abs(abs(math.degrees(m.leg_plane_angle[0])) - 180.0) < 1e-12
    np.testing.assert_allclose(radial_leg_plane_angle(math.radians(0.0)), -math.pi / 2)


def test_from_dict_forms_and_round_trip():
    base = Mechanism.default('ball_top')
    explicit = Mechanism.from_dict({'layout': 'ball_top',
                                    'attach_platform': base.attach_platform.tolist()})
    assert explicit == base
    flat = Mechanism.from_dict({'layout': 'ball_top',
                                'attach_platform': base.attach_platform.ravel().tolist(),
                                'leg_length': 0.2})
    assert flat == base and hash(flat) == hash(base)
    again = Mechanism.from_dict(base.to_dict())
    assert again.layout == base.layout
    np.testing.assert_allclose(again.leg_plane_angle, base.leg_plane_angle, atol=1e-15)
    np.testing.assert_array_equal(again.attach_platform, base.attach_platform)
    custom = Mechanism.from_dict({'layout': 'ball_bottom', 'leg_length': [0.2, 0.25, 0.3],
                                  'attach_radius': [0.05, 0.06, 0.07],
                                  'attach_azimuth_deg': [0, 120, 240], 'attach_height': -0.01,
                                  'leg_plane_angle_deg': [10, 20, 30]})
    np.testing.assert_allclose(custom.attach_platform[1], [0.06 * math.cos(math.radians(120)),
                                                           0.06 * math.sin(math.radians(120)),
                                                           -0.01])
    np.testing.assert_allclose(np.degrees(custom.leg_plane_angle), [10, 20, 30])
    assert custom != base
    with pytest.raises(ValueError):
        custom.leg_length[0] = 1.0            # read-only


def test_yaml_plain_ros_and_installed_config(tmp_path):
    assert Mechanism.from_yaml(CONFIG) == Mechanism.default('ball_bottom')
    plain = tmp_path / 'plain.yaml'
    plain.write_text('layout: ball_top\nleg_length: 0.25\n')
    assert Mechanism.from_yaml(plain).leg_length[2] == 0.25
    ros = tmp_path / 'ros.yaml'
    ros.write_text('/**:\n  ros__parameters:\n    layout: ball_top\n    attach_height: 0.01\n'
                   'other_node:\n  ros__parameters:\n    layout: ball_bottom\n')
    assert Mechanism.from_yaml(ros).layout == 'ball_top'
    assert Mechanism.from_yaml(ros, node='other_node').layout == 'ball_bottom'
    noisy = tmp_path / 'noisy.yaml'
    noisy.write_text('node:\n  ros__parameters:\n    layout: ball_top\n    rate_hz: 100.0\n')
    with pytest.raises(ValueError, match='rate_hz'):
        Mechanism.from_yaml(noisy)
    assert Mechanism.from_yaml(noisy, strict=False).layout == 'ball_top'


@pytest.mark.parametrize('params, match', [
    ({'layout': 'ball_middle'}, 'layout'),
    ({'leg_length': -0.2}, 'leg_length'),
    ({'leg_length': [0.2, 0.2]}, 'leg_length'),
    ({'leg_lenght': 0.2}, 'unknown'),
    ({'attach_platform': [0.0] * 9, 'attach_radius': 0.06}, 'not both'),
    ({'attach_platform': [[0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0]]}, 'collinear'),
    ({'attach_platform': [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]]}, 'k3 axis'),
    ({'attach_platform': [1, 2, 3]}, 'attach_platform'),
    ({'attach_azimuth_deg': [0, 120]}, 'attach_azimuth_deg'),
    ({'attach_radius': 0.0}, 'attach_radius'),
    ({'leg_plane_angle_deg': [0, 1]}, 'leg_plane_angle_deg'),
    ({'leg_length': [0.2, float('nan'), 0.2]}, 'leg_length'),
])
def test_invalid_parameters_are_rejected(params, match):
    with pytest.raises(ValueError, match=match):
        Mechanism.from_dict(params)
