"""Messages to arrays and back, for the agvpm_bringup nodes (the only place that knows both).

Every function here is a plain field copy: no physics. Frames and units are those of the
message definitions in agvpm_msgs (world frame, SI units, quaternions (x, y, z, w)).
"""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, PoseStamped, Quaternion, Vector3
from numpy.typing import NDArray
from std_msgs.msg import Header

from agvpm_bringup.governor import PlatformMotion
from agvpm_agv.nodes.wire import Packer, Unpacker
from agvpm_kinematics.rotation import matrix_to_quat, quat_to_matrix
from agvpm_msgs.msg import AgvSetpoint, AgvTorque, LegLoad, PlatformCommand

FloatArray = NDArray[np.float64]


def stamp_to_ns(stamp: Time) -> int:
    """``builtin_interfaces/Time`` -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    """Integer nanoseconds -> ``builtin_interfaces/Time``."""
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def vec(v: Vector3 | Point) -> FloatArray:
    """``Vector3``/``Point`` -> array (3,)."""
    return np.array([v.x, v.y, v.z], dtype=np.float64)


def quat(q: Quaternion) -> FloatArray:
    """``Quaternion`` -> array (4,) in (x, y, z, w) order."""
    return np.array([q.x, q.y, q.z, q.w], dtype=np.float64)


def to_vector3(a: FloatArray) -> Vector3:
    """Array (3,) -> ``Vector3``."""
    return Vector3(x=float(a[0]), y=float(a[1]), z=float(a[2]))


def to_point(a: FloatArray) -> Point:
    """Array (3,) -> ``Point``."""
    return Point(x=float(a[0]), y=float(a[1]), z=float(a[2]))


def to_quaternion(q: FloatArray) -> Quaternion:
    """Array (4,) (x, y, z, w) -> ``Quaternion``."""
    return Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def command_arrays(msg: PlatformCommand) -> tuple[int, FloatArray, FloatArray, FloatArray]:
    """The raw content of a command, before validation.

    Returns
    -------
    stamp_ns : int
        header.stamp [ns].
    q : ndarray (3,)
        Position, world [m].
    quat : ndarray (4,)
        Orientation (x, y, z, w), not normalised.
    vectors : ndarray (6, 3)
        q_dot, omega, q_ddot, omega_dot, q_dddot, omega_ddot (the last two zero unless
        ``has_jerk``), world.
    """
    v, w, a, al, j, aj = (msg.twist.linear, msg.twist.angular, msg.accel.linear,
                          msg.accel.angular, msg.jerk, msg.angular_jerk)
    vectors = np.array([[v.x, v.y, v.z], [w.x, w.y, w.z], [a.x, a.y, a.z],
                        [al.x, al.y, al.z], [j.x, j.y, j.z], [aj.x, aj.y, aj.z]],
                       dtype=np.float64)
    p, o = msg.pose.position, msg.pose.orientation
    return stamp_to_ns(msg.header.stamp), np.array([p.x, p.y, p.z], dtype=np.float64), \
        np.array([o.x, o.y, o.z, o.w], dtype=np.float64), vectors


def command_motion(msg: PlatformCommand, quat_unit: FloatArray,
                   arrays: tuple[int, FloatArray, FloatArray, FloatArray] | None = None
                   ) -> PlatformMotion:
    """A validated command as a :class:`PlatformMotion` (time in seconds of its stamp).

    ``arrays``: the command's :func:`command_arrays`, if already made.
    """
    return arrays_motion(command_arrays(msg) if arrays is None else arrays, quat_unit,
                         bool(msg.has_jerk))


def arrays_motion(arrays: tuple[int, FloatArray, FloatArray, FloatArray],
                  quat_unit: FloatArray, has_jerk: bool) -> PlatformMotion:
    """:func:`command_motion` from a command's :func:`command_arrays` and ``has_jerk``."""
    stamp_ns, q, _, v = arrays
    return PlatformMotion(
        t=stamp_ns * 1e-9, q=q, R=quat_to_matrix(quat_unit), v=v[0], w=v[1], a=v[2],
        alpha=v[3], jerk=v[4] if has_jerk else None,
        angular_jerk=v[5] if has_jerk else None)


_COMMAND = Unpacker(PlatformCommand)


def command_wire(data: bytes) -> tuple[tuple[int, FloatArray, FloatArray, FloatArray], bool,
                                      tuple[int, int]] | None:
    """A serialized ``PlatformCommand`` (raw subscription) as its :func:`command_arrays`,
    ``has_jerk`` and its stamp (sec, nanosec); None when the bytes are not one (see
    :class:`agvpm_agv.nodes.wire.Unpacker`)."""
    v = _COMMAND.unpack(data)
    if v is None:
        return None
    sec, nsec = v[0], v[1]
    # fields: stamp (2), pose (3 + 4), twist (6), accel (6), has_jerk, jerk (3), angular (3)
    vectors = np.array(v[9:21] + v[22:28], dtype=np.float64).reshape(6, 3)
    return ((sec * 1_000_000_000 + nsec, np.array(v[2:5], dtype=np.float64),
             np.array(v[5:9], dtype=np.float64), vectors), bool(v[21]), (sec, nsec))


def motion_command(m: PlatformMotion, stamp_ns: int) -> PlatformCommand:
    """A :class:`PlatformMotion` as a ``PlatformCommand`` stamped ``stamp_ns``."""
    msg = PlatformCommand()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = 'world'
    msg.pose.position = to_point(m.q)
    msg.pose.orientation = to_quaternion(matrix_to_quat(m.R))
    msg.twist.linear, msg.twist.angular = to_vector3(m.v), to_vector3(m.w)
    msg.accel.linear, msg.accel.angular = to_vector3(m.a), to_vector3(m.alpha)
    if m.jerk is not None and m.angular_jerk is not None:
        msg.has_jerk = True
        msg.jerk, msg.angular_jerk = to_vector3(m.jerk), to_vector3(m.angular_jerk)
    return msg


def pose_stamped(stamp: Time, q: FloatArray, R: FloatArray) -> PoseStamped:
    """Platform pose as ``PoseStamped`` in frame ``world``."""
    msg = PoseStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = 'world'
    msg.pose.position = to_point(q)
    msg.pose.orientation = to_quaternion(matrix_to_quat(R))
    return msg


_WORLD = {'header.frame_id': 'world'}
_SETPOINT = Packer(AgvSetpoint, _WORLD)
_TORQUE = Packer(AgvTorque, _WORLD)
_LEG_LOAD = Packer(LegLoad, _WORLD)


def setpoint_wire(stamp: tuple[int, int], mode: int, b: FloatArray, b_dot: FloatArray,
                  b_ddot: FloatArray, steer_angle: FloatArray, steer_rate: FloatArray,
                  steer_acceleration: FloatArray, drive_rate: FloatArray,
                  drive_acceleration: FloatArray) -> list[bytes]:
    """Three serialized ``AgvSetpoint`` (frame ``world``) from per-AGV arrays (b*: (3, 3)
    world; the rest (3,)); ``stamp`` as (sec, nanosec). See :mod:`agvpm_agv.nodes.wire`."""
    pack = _SETPOINT.pack
    sec, nsec = stamp
    pos, vel, acc = b.tolist(), b_dot.tolist(), b_ddot.tolist()
    angle, rate, steer_acc = steer_angle.tolist(), steer_rate.tolist(), \
        steer_acceleration.tolist()
    drive, drive_acc = drive_rate.tolist(), drive_acceleration.tolist()
    return [pack((sec, nsec, i + 1, mode, *pos[i], *vel[i], *acc[i], angle[i], rate[i],
                  steer_acc[i], drive[i], drive_acc[i])) for i in range(3)]


def torque_wire(stamp: tuple[int, int], drive_torque: FloatArray,
                steer_torque: FloatArray) -> list[bytes]:
    """Three serialized ``AgvTorque`` from per-AGV arrays (3,) [N m] (see
    :func:`setpoint_wire`)."""
    pack = _TORQUE.pack
    sec, nsec = stamp
    drive, steer = drive_torque.tolist(), steer_torque.tolist()
    return [pack((sec, nsec, i + 1, drive[i], steer[i])) for i in range(3)]


def leg_load_wire(stamp: tuple[int, int], force: FloatArray, moment: FloatArray,
                  normal_force: FloatArray, mu: FloatArray, leg_angle: FloatArray,
                  elevation: FloatArray) -> list[bytes]:
    """Three serialized ``LegLoad`` from per-AGV arrays (force, moment (3, 3) world; the
    rest (3,)) (see :func:`setpoint_wire`)."""
    pack = _LEG_LOAD.pack
    sec, nsec = stamp
    f, m, n = force.tolist(), moment.tolist(), normal_force.tolist()
    mu_, angle, elev = mu.tolist(), leg_angle.tolist(), elevation.tolist()
    return [pack((sec, nsec, i + 1, *f[i], *m[i], n[i], mu_[i], angle[i], elev[i]))
            for i in range(3)]


def _header(stamp: Time) -> Header:
    return Header(stamp=stamp, frame_id='world')
