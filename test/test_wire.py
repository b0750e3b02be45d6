"""The suite's own serialization (agvpm_agv.nodes.wire, conversions.*_wire) against
rclpy's: every packed message deserializes with rclpy to exactly the fields it was given,
and rclpy serializes what it read to as many bytes."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from agvpm_bringup import conversions as conv
from agvpm_bringup.tools.rosutil import message_to_dict
from agvpm_agv.nodes.wire import Packer, Unpacker
from agvpm_msgs.msg import AgvSetpoint, AgvTorque, LegLoad

TYPES = {'AgvSetpoint': AgvSetpoint, 'AgvTorque': AgvTorque, 'LegLoad': LegLoad}


def _get(msg, path: str):
    for part in path.split('.'):
        msg = getattr(msg, part)
    return msg


@pytest.mark.parametrize('type_name', sorted(TYPES))
def test_packed_bytes_are_what_rclpy_reads_and_writes(type_name: str) -> None:
    cls = TYPES[type_name]
    packer = Packer(cls, {'header.frame_id': 'world'})
    rng = np.random.default_rng(1)
    for _ in range(50):
        values = []
        for path in packer.fields:
            if path.endswith('sec'):
                values.append(int(rng.integers(0, 2**31 - 1)))
            elif path in ('agv', 'mode'):
                values.append(int(rng.integers(0, 256)))
            else:
                values.append(float(rng.normal() * 10.0 ** rng.integers(-8, 8)))
        data = packer.pack(values)
        msg = deserialize_message(data, cls)
        assert msg.header.frame_id == 'world'
        assert [_get(msg, path) for path in packer.fields] == values
        # rclpy's own bytes of that message: the same length (its padding bytes are not
        # compared: Fast CDR leaves them undefined)
        ref = serialize_message(msg)
        assert len(ref) == len(data)
        assert deserialize_message(ref, cls) == msg


def _leaves(d: dict, prefix: str = '') -> list[str]:
    out = []
    for key, value in d.items():
        if isinstance(value, dict):
            out += _leaves(value, prefix + key + '.')
        elif key != 'frame_id':
            out.append(prefix + key)
    return out


def test_every_numeric_field_is_packed() -> None:
    for type_name, cls in TYPES.items():
        packer = Packer(cls, {'header.frame_id': 'world'})
        assert list(packer.fields) == _leaves(message_to_dict(cls())), type_name


def test_bad_use_is_refused() -> None:
    with pytest.raises(ValueError, match='string fields'):
        Packer(AgvTorque, {})
    packer = Packer(AgvTorque, {'header.frame_id': 'world'})
    with pytest.raises(ValueError, match='5 values expected'):
        packer.pack([1, 2, 3])


def test_the_controller_messages_carry_the_arrays() -> None:
    rng = np.random.default_rng(2)
    b, b_dot, b_ddot, force, moment = rng.normal(size=(5, 3, 3))
    steer, rate, acc, drive, drive_acc, tau_d, tau_s, normal, mu, angle, elev = \
        rng.normal(size=(11, 3))
    stamp = (1_797_000_000, 123_456_789)
    setpoints = conv.setpoint_wire(stamp, 2, b, b_dot, b_ddot, steer, rate, acc, drive,
                                   drive_acc)
    torques = conv.torque_wire(stamp, tau_d, tau_s)
    loads = conv.leg_load_wire(stamp, force, moment, normal, mu, angle, elev)
    for i in range(3):
        s = deserialize_message(setpoints[i], AgvSetpoint)
        t = deserialize_message(torques[i], AgvTorque)
        ld = deserialize_message(loads[i], LegLoad)
        for m in (s, t, ld):
            assert (m.header.stamp.sec, m.header.stamp.nanosec) == stamp
            assert m.header.frame_id == 'world' and m.agv == i + 1
        assert s.mode == 2
        assert [s.position.x, s.position.y, s.position.z] == b[i].tolist()
        assert [s.velocity.x, s.velocity.y, s.velocity.z] == b_dot[i].tolist()
        assert [s.acceleration.x, s.acceleration.y, s.acceleration.z] == b_ddot[i].tolist()
        assert [s.steer_angle, s.steer_rate, s.steer_acceleration, s.drive_rate,
                s.drive_acceleration] == [steer[i], rate[i], acc[i], drive[i], drive_acc[i]]
        assert [t.drive_torque, t.steer_torque] == [tau_d[i], tau_s[i]]
        assert [ld.force.x, ld.force.y, ld.force.z] == force[i].tolist()
        assert [ld.moment.x, ld.moment.y, ld.moment.z] == moment[i].tolist()
        assert [ld.normal_force, ld.friction_required, ld.leg_angle, ld.leg_elevation] == \
            [normal[i], mu[i], angle[i], elev[i]]


@pytest.mark.parametrize('frame_id', ['', 'world', 'a much longer frame id', 'x' * 300])
def test_unpacker_reads_what_rclpy_wrote(frame_id: str) -> None:
    rng = np.random.default_rng(len(frame_id))
    for name, cls in TYPES.items():
        unpacker = Unpacker(cls)
        for _ in range(20):
            msg = cls()
            msg.header.frame_id = frame_id
            msg.header.stamp.sec = int(rng.integers(0, 2**31 - 1))
            msg.header.stamp.nanosec = int(rng.integers(0, 10**9))
            msg.agv = int(rng.integers(0, 256))
            for path in unpacker.fields[3:]:
                *parents, leaf = path.split('.')
                holder = msg
                for part in parents:
                    holder = getattr(holder, part)
                if isinstance(getattr(holder, leaf), float):
                    setattr(holder, leaf, float(rng.normal() * 10.0 ** rng.integers(-8, 8)))
                else:
                    setattr(holder, leaf, int(rng.integers(0, 3)))
            data = serialize_message(msg)
            assert unpacker.unpack(data) == tuple(_get(msg, p) for p in unpacker.fields), name
            # garbage is refused, never misread
            # (truncated, no header, big-endian header, a string length beyond the end)
            for bad in (data[:len(data) - 1], data[:10], b'', b'\x00\x00\x00\x00' + data[4:],
                        data[:12] + (len(data)).to_bytes(4, 'little') + data[16:]):
                assert unpacker.unpack(bad) is None, name


def test_unpacker_of_selected_fields() -> None:
    from agvpm_msgs.msg import PlatformCommand
    cmd = PlatformCommand()
    cmd.header.stamp.sec, cmd.header.stamp.nanosec = 12, 345
    cmd.header.frame_id = 'world'
    cmd.pose.position.z = 0.15
    unpacker = Unpacker(PlatformCommand, ['header.stamp.sec', 'header.stamp.nanosec',
                                          'pose.position.z'])
    assert unpacker.unpack(serialize_message(cmd)) == (12, 345, 0.15)
    with pytest.raises(ValueError, match='wire order'):
        Unpacker(PlatformCommand, ['pose.position.z', 'header.stamp.sec'])
    with pytest.raises(ValueError, match='no numeric fields'):
        Unpacker(PlatformCommand, ['header.frame_id'])


# -- fixed-size arrays, constants, odometry and joint states --------------------------------

def test_arrays_of_primitives_are_leaves_packed_and_read_as_rclpy_does() -> None:
    from nav_msgs.msg import Odometry
    rng = np.random.default_rng(3)
    for frame_id, child in (('', ''), ('world', 'agv1/base_link'), ('w' * 13, 'c' * 301)):
        packer = Packer(Odometry, {'header.frame_id': frame_id, 'child_frame_id': child})
        assert 'pose.covariance[35]' in packer.fields and 'twist.covariance[0]' in packer.fields
        assert len(packer.fields) == 2 + 7 + 36 + 6 + 36
        unpacker = Unpacker(Odometry)
        assert unpacker.fields == packer.fields
        for _ in range(20):
            values = [int(rng.integers(0, 2**31 - 1)), int(rng.integers(0, 10**9))] + [
                float(rng.normal() * 10.0 ** rng.integers(-8, 8))
                for _ in packer.fields[2:]]
            data = packer.pack(values)
            msg = deserialize_message(data, Odometry)
            assert (msg.header.frame_id, msg.child_frame_id) == (frame_id, child)
            assert list(msg.pose.covariance) == values[9:45]
            assert list(msg.twist.covariance) == values[51:]
            assert msg.twist.twist.angular.z == values[50]
            ref = serialize_message(msg)
            assert len(ref) == len(data)
            assert unpacker.unpack(ref) == tuple(values)
            assert unpacker.unpack(ref[:-1]) is None


def test_the_driver_odometry_is_what_the_readers_expect() -> None:
    from agvpm_agv.nodes.wire import ODOMETRY_READ, odometry_packer, odometry_unpacker
    from nav_msgs.msg import Odometry
    packer = odometry_packer('agv2/base_link')
    assert packer.fields == ('header.stamp.sec', 'header.stamp.nanosec',
                             'pose.pose.position.x', 'pose.pose.position.y',
                             'twist.twist.linear.x', 'twist.twist.linear.y')
    data = packer.pack((17, 999_999_999, 1.25, -0.5, 0.3, -0.75))
    msg = deserialize_message(data, Odometry)
    assert msg.header.frame_id == 'world' and msg.child_frame_id == 'agv2/base_link'
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (17, 999_999_999)
    p, o, v = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    assert (p.x, p.y, p.z) == (1.25, -0.5, 0.0)
    assert (o.x, o.y, o.z, o.w) == (0.0, 0.0, 0.0, 1.0)
    assert (v.linear.x, v.linear.y, v.linear.z) == (0.3, -0.75, 0.0)
    assert (v.angular.x, v.angular.y, v.angular.z) == (0.0, 0.0, 0.0)
    assert not any(msg.pose.covariance) and not any(msg.twist.covariance)
    assert odometry_unpacker().fields == ODOMETRY_READ
    assert odometry_unpacker().unpack(data) == (17, 999_999_999, 1.25, -0.5, 0.0, 0.3,
                                                -0.75, 0.0)


def test_packer_constants_and_selected_fields() -> None:
    from nav_msgs.msg import Odometry
    strings = {'header.frame_id': 'world', 'child_frame_id': 'x'}
    packer = Packer(Odometry, strings, constants={'pose.covariance[7]': 2.5},
                    fields=('header.stamp.sec', 'pose.pose.orientation.w'))
    msg = deserialize_message(packer.pack((5, 0.5)), Odometry)
    assert msg.header.stamp.sec == 5 and msg.pose.pose.orientation.w == 0.5
    assert msg.pose.covariance[7] == 2.5 and sum(msg.pose.covariance) == 2.5
    with pytest.raises(ValueError, match='no numeric fields'):
        Packer(Odometry, strings, fields=('pose.covariance[36]',))
    with pytest.raises(ValueError, match='both constant and packed'):
        Packer(Odometry, strings, constants={'header.stamp.sec': 1},
               fields=('header.stamp.sec',))
    with pytest.raises(ValueError, match='wire order'):
        Packer(Odometry, strings, fields=('pose.pose.position.x', 'header.stamp.sec'))


@pytest.mark.parametrize('frame_id', ['', 'base', 'x' * 257])
def test_joint_states_packed_and_read_as_rclpy_does(frame_id: str) -> None:
    from agvpm_agv.nodes.wire import JointStatePacker, read_joint_state
    from sensor_msgs.msg import JointState
    rng = np.random.default_rng(len(frame_id))
    for names in ([], ['a'], ['agv1_steer', 'agv1_drive'], ['ab', 'cde', 'f' * 9, '']):
        packer = JointStatePacker(names, frame_id)
        n = len(names)
        for _ in range(10):
            sec, nsec = int(rng.integers(0, 2**31 - 1)), int(rng.integers(0, 10**9))
            pos, vel, eff = (rng.normal(size=n).tolist() for _ in range(3))
            data = packer.pack(sec, nsec, pos, vel, eff)
            msg = deserialize_message(data, JointState)
            assert msg.header.frame_id == frame_id and msg.name == names
            assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (sec, nsec)
            assert (list(msg.position), list(msg.velocity), list(msg.effort)) == \
                (pos, vel, eff)
            ref = serialize_message(msg)
            if n:   # Fast CDR pads a message with empty sequences beyond its content
                assert len(ref) == len(data)
            assert read_joint_state(ref) == (sec, nsec, names, pos, vel, eff)
            assert read_joint_state(data) == (sec, nsec, names, pos, vel, eff)
    with pytest.raises(ValueError, match='2 positions'):
        JointStatePacker(['a', 'b']).pack(0, 0, [1.0], [1.0], [1.0])


def test_joint_state_reader_refuses_garbage() -> None:
    from agvpm_agv.nodes.wire import JointStatePacker, read_joint_state
    from sensor_msgs.msg import JointState
    msg = JointState()
    msg.name = ['agv1_steer', 'agv1_drive']
    msg.position, msg.velocity, msg.effort = [1.0, 2.0], [3.0, 4.0], [5.0, 6.0]
    data = JointStatePacker(msg.name).pack(0, 0, msg.position, msg.velocity, msg.effort)
    for cut in range(len(data)):       # every truncation
        assert read_joint_state(data[:cut]) is None, cut
    assert read_joint_state(b'\x00\x00\x00\x00' + data[4:]) is None   # big endian
    body = bytearray(data)
    body[20:24] = (2**31).to_bytes(4, 'little')                  # absurd name count
    assert read_joint_state(bytes(body)) is None
    ser = bytearray(serialize_message(msg))
    first = ser.index(struct.pack('<d', 1.0))
    # the position count: just before, or 4 bytes of padding before
    at = first - 4 if ser[first - 4:first] == (2).to_bytes(4, 'little') else first - 8
    assert ser[at:at + 4] == (2).to_bytes(4, 'little')
    ser[at:at + 4] = (1000).to_bytes(4, 'little')                # positions beyond the end
    assert read_joint_state(bytes(ser)) is None
