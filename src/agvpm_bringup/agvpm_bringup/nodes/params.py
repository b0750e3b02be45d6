"""The suite's parameters on a ROS node.

Nodes that read the suite configuration are created with
``automatically_declare_parameters_from_overrides=True``: every parameter the parameter
file (or ``-p``) gives is declared, and :func:`declare_suite_parameters` builds the one
:class:`agvpm_bringup.config.SuiteConfig` from them. Unknown or misspelt keys inside the
suite's sections are errors there (a one-line message and exit status 2), never silently
ignored. The remaining parameters are then declared read-only with their effective values
and a description, so that the node's parameter list shows the whole configuration.
"""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from agvpm_agv import AgvLimits, AgvParams
from agvpm_agv.nodes.common import field_descriptions
from agvpm_bringup.config import SECTIONS, SuiteConfig, flatten
from agvpm_bringup.governor import GovernorParams
from agvpm_dynamics import DynamicsLimits, PlatformParams

_MECHANISM = {
    'layout': "joint layout: 'ball_top' (paper 2.1) or 'ball_bottom' (paper 2.2)",
    'leg_length': 'leg lengths l_i [m]',
    'attach_radius': 'radius of the upper joint circle, platform frame [m]',
    'attach_azimuth_deg': 'azimuths of the upper joints from k1 toward k2 [deg]',
    'attach_height': 'height of the upper joints along k3 from the mass centre [m]',
    'attach_platform': 'explicit upper joint centres p^i, platform frame, 9 numbers [m]',
    'leg_plane_angle_deg': 'leg plane angles alpha_i from n2 (k2) toward n1 (k1) [deg]',
}
_WORKSPACE = {
    'min_leg_angle_deg': 'smallest allowed leg elevation above the floor [deg]',
    'min_agv_distance': 'smallest allowed distance between two AGV reference points [m]',
}


def _descriptions() -> dict[str, str]:
    out = {f'mechanism.{k}': v for k, v in _MECHANISM.items()}
    out.update({f'workspace.{k}': v for k, v in _WORKSPACE.items()})
    for prefix, cls in (('platform', PlatformParams), ('agv', AgvParams),
                        ('agv_limits', AgvLimits), ('limits', DynamicsLimits),
                        ('controller', GovernorParams)):
        out.update({f'{prefix}.{k}': v for k, v in field_descriptions(cls).items()})
    return out


def declare_suite_parameters(node: Node) -> SuiteConfig:
    """Build the suite configuration from the node's parameters (see module docstring)."""
    given = {name: param.value
             for name, param in node.get_parameters_by_prefix('').items()
             if name.split('.', 1)[0] in SECTIONS and '.' in name}
    nested: dict[str, Any] = {}
    for name, value in given.items():
        head, key = name.split('.', 1)
        nested.setdefault(head, {})[key] = value
    config = SuiteConfig.from_dict(nested)
    descriptions = _descriptions()
    effective = flatten(config.to_dict())
    for name, value in effective.items():
        if name.startswith('mechanism.') and any(n.startswith('mechanism.') for n in given) \
                and name not in given:
            continue  # the mechanism was given in another (equivalent) form
        if not node.has_parameter(name) and value is not None:
            node.declare_parameter(name, value, ParameterDescriptor(
                description=descriptions.get(name, name), read_only=True,
                dynamic_typing=True))
    return config


def parameter(node: Node, name: str, default: Any, description: str) -> Any:
    """Value of a node parameter, declaring it (with a description) unless the file did."""
    if node.has_parameter(name):
        return node.get_parameter(name).value
    return node.declare_parameter(name, default,
                                  ParameterDescriptor(description=description)).value
