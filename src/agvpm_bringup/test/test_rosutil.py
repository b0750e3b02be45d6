"""Message helpers of the tools: JSON values to messages and back."""

from __future__ import annotations

import math

import pytest
from rclpy.serialization import deserialize_message, serialize_message

from agvpm_bringup.tools.rosutil import all_finite, dict_to_message, message_class, \
    message_to_dict


def test_integer_for_a_float_field_is_a_float() -> None:
    cls = message_class('agvpm_msgs/msg/PlatformCommand')
    msg = dict_to_message(cls, {'pose': {'position': {'x': 1, 'z': 0.5}}, 'has_jerk': True})
    back = deserialize_message(serialize_message(msg), cls)
    assert back.pose.position.x == 1.0 and back.pose.position.z == 0.5 and back.has_jerk


def test_round_trip_and_finiteness() -> None:
    cls = message_class('agvpm_msgs/LegLoad')
    msg = dict_to_message(cls, {'agv': 2, 'force': {'z': -2.5}, 'friction_required': 0.8})
    data = message_to_dict(msg)
    assert data['agv'] == 2 and data['force']['z'] == -2.5 and all_finite(data)
    data['friction_required'] = math.inf
    assert not all_finite(data)


def test_bad_names_are_value_errors() -> None:
    with pytest.raises(ValueError, match='unknown message type'):
        message_class('agvpm_msgs/msg/Nope')
    with pytest.raises(ValueError, match='not a message type'):
        message_class('nonsense')
    with pytest.raises(ValueError, match='has no field'):
        dict_to_message(message_class('agvpm_msgs/msg/AgvTorque'), {'torque': 1.0})
