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


@pytest.mark.parametrize('values, message', [
    ({'pose': {'position': {'z': 'high'}}}, r'pose\.position\.z: expected a number'),
    ({'pose': {'position': {'z': '0.16'}}}, 'expected a number'),
    ({'pose': {'position': {'z': [1.0]}}}, 'expected a number'),
    ({'pose': {'position': {'z': True}}}, 'expected a number'),
    ({'pose': {'position': 0.16}}, r'pose\.position: expected an object'),
    ({'has_jerk': 1}, 'expected true or false'),
    ({'header': {'frame_id': 5}}, r'header\.frame_id: expected a string'),
    ({'header': {'stamp': {'sec': 1.5}}}, 'expected an integer'),
    ({'header': {'stamp': {'nanosec': -1}}}, 'out of range for uint32'),
    ({'pose': {'positon': {}}}, "has no field 'positon'"),
])
def test_values_of_the_wrong_type_are_refused_not_written_as_garbage(values, message) -> None:
    cls = message_class('agvpm_msgs/msg/PlatformCommand')
    with pytest.raises(ValueError, match=message):
        dict_to_message(cls, values)


def test_lists_are_checked_element_by_element() -> None:
    js = message_class('sensor_msgs/msg/JointState')
    msg = dict_to_message(js, {'name': ['a', 'b'], 'position': [1, 2.5]})
    assert msg.name == ['a', 'b'] and list(msg.position) == [1.0, 2.5]
    with pytest.raises(ValueError, match=r'position\[1\]: expected a number'):
        dict_to_message(js, {'position': [1.0, 'x']})
    with pytest.raises(ValueError, match='expected a list'):
        dict_to_message(js, {'name': 'a'})
    odom = message_class('nav_msgs/msg/Odometry')
    msg = dict_to_message(odom, {'pose': {'covariance': [0.5] * 36}})
    assert list(msg.pose.covariance) == [0.5] * 36
    with pytest.raises(ValueError, match='expected 36 elements'):
        dict_to_message(odom, {'pose': {'covariance': [0.5] * 35}})


def test_a_byte_field_is_a_number() -> None:
    from diagnostic_msgs.msg import DiagnosticStatus
    status = DiagnosticStatus(level=DiagnosticStatus.ERROR, name='x')
    data = message_to_dict(status)
    assert data['level'] == 2 and data['name'] == 'x'
