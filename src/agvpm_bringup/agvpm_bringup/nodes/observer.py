"""Platform observer: closes the loop from the AGVs' odometry back to the platform pose.

Subscribes ``/agv<i>/odom`` (the realised AGV positions b_i) and ``/platform/command``; at
``observer_rate_hz`` it runs the forward kinematics on the three latest odometries (each
brought to the newest odometry's time with its own velocity; Newton started from the command
at that time, see :mod:`agvpm_bringup.closed_loop`) and publishes ``/platform/realized``
(``geometry_msgs/PoseStamped``) and ``/platform/tracking_error`` (``agvpm_msgs/TrackingError``:
realised minus commanded, the command taken at the odometry time by interpolating the
stamped command stream; ``converged`` false when there is no realised pose to trust:
odometries more than ``observer_max_odometry_spread_s`` apart, or no solution on the IK's
assembly mode). A user sees here whether the AGVs really carry the platform where it was
commanded.
"""

from __future__ import annotations

import sys

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry as OdometryMsg
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from agvpm_agv.nodes.common import run_node
from agvpm_agv.nodes.wire import Unpacker, odometry_unpacker
from agvpm_bringup import conversions as conv
from agvpm_bringup.closed_loop import CommandHistory, Odometry, PoseTracker
from agvpm_bringup.nodes.params import declare_suite_parameters, parameter
from agvpm_kinematics.rotation import matrix_to_rotvec
from agvpm_msgs.msg import PlatformCommand, TrackingError


#: commands kept for the comparison (2 s at 1 kHz): at least this many, at most twice
KEEP_COMMANDS = 2000

#: what the observer reads of a command: its stamp and pose (position, quaternion x y z w)
_COMMAND = Unpacker(PlatformCommand, ['header.stamp.sec', 'header.stamp.nanosec',
                                      'pose.position.x', 'pose.position.y', 'pose.position.z',
                                      'pose.orientation.x', 'pose.orientation.y',
                                      'pose.orientation.z', 'pose.orientation.w'])


#: stamp, position and velocity of an /agv<i>/odom (agvpm_agv.nodes.wire.ODOMETRY_READ)
_ODOMETRY = odometry_unpacker()


class Observer(Node):
    """See the module docstring."""

    def __init__(self) -> None:
        super().__init__('platform_observer',
                         automatically_declare_parameters_from_overrides=True)
        self.config = declare_suite_parameters(self)
        self.rate = float(parameter(self, 'observer_rate_hz', 50.0,
                                    'rate of /platform/realized [Hz]'))
        if not self.rate > 0:
            raise ValueError('observer_rate_hz must be > 0')
        spread = float(parameter(
            self, 'observer_max_odometry_spread_s', 0.2,
            'largest time between the oldest and newest of the three odometries for a '
            'realised pose [s]'))
        self.tracker = PoseTracker(self.config.chain.mechanism, max_spread_s=spread)
        self.commands = CommandHistory(keep=KEEP_COMMANDS)
        self.odom: list[Odometry | None] = [None, None, None]
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        for i in range(3):
            self.create_subscription(OdometryMsg, f'/agv{i + 1}/odom',
                                     lambda data, k=i: self.on_odom(k, data), qos, raw=True)
        self.create_subscription(PlatformCommand, '/platform/command', self.on_command, qos,
                                 raw=True)
        self.realized_pub = self.create_publisher(PoseStamped, '/platform/realized', qos)
        self.error_pub = self.create_publisher(TrackingError, '/platform/tracking_error', qos)
        self.create_timer(1.0 / self.rate, self.on_timer)

    def on_odom(self, k: int, data: bytes) -> None:
        """A serialized ``nav_msgs/Odometry`` of AGV ``k`` (raw subscription; rclpy's
        message would cost ~40 times as much)."""
        values = _ODOMETRY.unpack(data)
        if values is None:
            self.get_logger().warn(f'ignoring a malformed /agv{k + 1}/odom message', once=True)
            return
        self.odom[k] = Odometry(values[0] * 1_000_000_000 + values[1], np.array(values[2:5]),
                                np.array(values[5:8]))

    def on_command(self, data: bytes) -> None:
        """A serialized command (raw subscription): its stamp and pose are kept, converted
        to arrays only where the 50 Hz comparison needs them (at 1 kHz commands this
        callback is most of the observer's work)."""
        values = _COMMAND.unpack(data)
        if values is not None:
            self.commands.append(values[0] * 1_000_000_000 + values[1], values[2:])

    def on_timer(self) -> None:
        odoms = self.odom
        if odoms[0] is None or odoms[1] is None or odoms[2] is None:
            return
        realized = self.tracker.update((odoms[0], odoms[1], odoms[2]), self.commands)
        err = TrackingError()
        err.header.frame_id = 'world'
        if realized is None:
            # no realised pose to trust: odometries too far apart in time, or no solution on
            # the IK's assembly mode (see agvpm_bringup.closed_loop)
            err.header.stamp = conv.ns_to_stamp(max(o.stamp_ns for o in odoms))
            err.converged = False
            self.error_pub.publish(err)
            return
        q, R = realized.q, realized.R
        err.header.stamp = conv.ns_to_stamp(realized.stamp_ns)
        err.converged = True
        self.realized_pub.publish(conv.pose_stamped(err.header.stamp, q, R))
        ref = realized.command
        if ref is None:
            return  # no command at this time: nothing to compare with
        dq = q - ref[0]
        dr = matrix_to_rotvec(R @ ref[1].T)
        err.position_error, err.rotation_error = conv.to_vector3(dq), conv.to_vector3(dr)
        err.position_error_norm = float(np.linalg.norm(dq))
        err.rotation_error_norm = float(np.linalg.norm(dr))
        self.error_pub.publish(err)


def main(args: list[str] | None = None) -> int:
    return run_node(Observer, 'platform_observer', args, prog='observer')


if __name__ == '__main__':
    sys.exit(main())
