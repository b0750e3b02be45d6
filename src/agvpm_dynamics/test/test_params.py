"""PlatformParams and DynamicsLimits: defaults, loaders and validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agvpm_dynamics import DynamicsLimits, PlatformParams, solid_cylinder_inertia


def test_defaults_are_the_paper_cylinder():
    params = PlatformParams()
    assert params.mass == 0.8
    # Solid cylinder r = 0.06 m, h = 0.01 m, m = 0.8 kg about its mass centre, axis k3.
    np.testing.assert_allclose(np.diag(params.inertia),
                               [0.8 * (3 * 0.06**2 + 0.01**2) / 12] * 2 + [0.8 * 0.06**2 / 2])
    np.testing.assert_array_equal(params.inertia - np.diag(np.diag(params.inertia)), 0.0)
    np.testing.assert_array_equal(params.gravity, [0.0, 0.0, -9.81])
    assert not params.inertia.flags.writeable
    assert not params.gravity.flags.writeable


def test_cylinder_inertia_by_integration():
    # Independent: midpoint rule over rings (radius rho, height z) of a uniform cylinder.
    a, h, m = 0.06, 0.01, 0.8
    n_rho, n_z = 2000, 50
    rho = (np.arange(n_rho) + 0.5) * a / n_rho
    z = (np.arange(n_z) + 0.5) * h / n_z - h / 2
    rho, z = np.meshgrid(rho, z, indexing='ij')
    dm = m / (np.pi * a * a * h) * 2 * np.pi * rho * (a / n_rho) * (h / n_z)
    izz = np.sum(dm * rho**2)
    ixx = np.sum(dm * (rho**2 / 2 + z**2))  # ring about a diameter, shifted by z
    assert np.sum(dm) == pytest.approx(m, rel=1e-6)
    np.testing.assert_allclose(solid_cylinder_inertia(m, a, h)[2, 2], izz, rtol=1e-5)
    np.testing.assert_allclose(solid_cylinder_inertia(m, a, h)[0, 0], ixx, rtol=1e-5)


def test_from_dict_plain_ros_and_dotted(tmp_path):
    inertia = [1e-3, 0.0, 0.0, 0.0, 1e-3, 0.0, 0.0, 0.0, 1.5e-3]
    plain = PlatformParams.from_dict({'platform': {'mass': 1.2, 'inertia': inertia}})
    ros = PlatformParams.from_dict(
        {'/**': {'ros__parameters': {'platform': {'mass': 1.2, 'inertia': inertia}}}})
    dotted = PlatformParams.from_dict({'platform.mass': 1.2, 'platform.inertia': inertia})
    for p in (plain, ros, dotted):
        assert p.mass == 1.2
        np.testing.assert_allclose(p.inertia, np.reshape(inertia, (3, 3)))
        np.testing.assert_array_equal(p.gravity, [0.0, 0.0, -9.81])
    diag = PlatformParams.from_dict({'platform': {'inertia': [1e-3, 1e-3, 1.5e-3],
                                                  'gravity': [0, 0, -1.62]}})
    np.testing.assert_allclose(diag.inertia, np.reshape(inertia, (3, 3)))
    np.testing.assert_array_equal(diag.gravity, [0.0, 0.0, -1.62])
    # Other sections are ignored; a file without a platform section gives the defaults.
    assert PlatformParams.from_dict({'mechanism': {'layout': 'ball_top'}}).mass == 0.8
    path = tmp_path / 'params.yaml'
    path.write_text('/**:\n  ros__parameters:\n    platform:\n      mass: 2.0\n'
                    '    limits:\n      max_mu: 0.7\n      max_condition: .inf\n')
    assert PlatformParams.from_yaml(path).mass == 2.0
    limits = DynamicsLimits.from_yaml(path)
    assert limits.max_mu == 0.7 and limits.max_condition == math.inf
    again = PlatformParams.from_dict({'platform': plain.to_dict()})
    np.testing.assert_array_equal(again.inertia, plain.inertia)


@pytest.mark.parametrize('bad', [
    {'mass': 0.0}, {'mass': -1.0}, {'mass': float('nan')},
    {'inertia': [[1e-3, 1e-4, 0], [0, 1e-3, 0], [0, 0, 1e-3]]},  # not symmetric
    {'inertia': [1e-3, -1e-3, 1e-3]},  # not positive definite
    {'inertia': [1e-3, 1e-3, 3e-3]},  # violates I_a + I_b >= I_c: no such body
    {'inertia': [1e-3, 1e-3]},
    {'gravity': [0.0, -9.81]}, {'gravity': [0.0, 0.0, float('inf')]},
])
def test_invalid_platform_rejected(bad):
    with pytest.raises(ValueError):
        PlatformParams.from_dict({'platform': bad})


def test_unknown_keys_rejected():
    with pytest.raises(ValueError, match='masss'):
        PlatformParams.from_dict({'platform': {'masss': 1.0}})
    with pytest.raises(ValueError, match='max_muu'):
        DynamicsLimits.from_dict({'limits': {'max_muu': 1.0}})
    with pytest.raises(ValueError):
        DynamicsLimits(max_mu=0.0)


def test_a_file_that_is_not_yaml_is_a_one_line_value_error(tmp_path) -> None:
    from agvpm_dynamics.paramfile import load_yaml
    bad = tmp_path / 'bad.yaml'
    bad.write_text('a: [1, 2\nb: 3\n')
    with pytest.raises(ValueError, match=r'bad\.yaml: not valid YAML \(.*line \d+, column \d+\)') \
            as info:
        load_yaml(bad)
    assert '\n' not in str(info.value)
    bad.write_text('- 1\n- 2\n')
    with pytest.raises(ValueError, match='must be a mapping'):
        load_yaml(bad)
