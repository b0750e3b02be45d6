"""The suite's own serialization (agvpm_agv.nodes.wire, conversions.*_wire) against
rclpy's: every packed message deserializes with rclpy to exactly the fields it was given,
and rclpy serializes what it read to as many bytes."""

from __future__ import annotations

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
