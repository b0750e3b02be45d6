"""Platform observer: closes the loop from the AGVs' odometry back to the platform pose.

Subscribes ``/agv<i>/odom`` (the realised AGV positions b_i) and ``/platform/command``; runs
the library's forward kinematics (Newton iteration from the last solution) on the three
latest odometries (each brought to the newest odometry's time with its own velocity) and
publishes ``/platform/realized`` (``geometry_msgs/PoseStamped``) and
``/platform/tracking_error`` (``agvpm_msgs/TrackingError``: realised minus commanded, the
command taken at the odometry time by interpolating the stamped command stream). A user sees
here whether the AGVs really carry the platform where it was commanded.
"""

from __future__ import annotations

import bisect
import sys

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from agvpm_agv.nodes.common import run_node
from agvpm_agv.nodes.wire import Unpacker
from agvpm_bringup import conversions as conv
from agvpm_bringup.nodes.params import declare_suite_parameters, parameter
from agvpm_kinematics import forward_kinematics
from agvpm_kinematics.rotation import matrix_to_rotvec, normalize_quat, quat_to_matrix, \
    rotvec_to_matrix
from agvpm_msgs.msg import PlatformCommand, TrackingError


#: commands kept for the comparison (2 s at 1 kHz): at least this many, at most twice
KEEP_COMMANDS = 2000

#: what the observer reads of a command: its stamp and pose (position, quaternion x y z w)
_COMMAND = Unpacker(PlatformCommand, ['header.stamp.sec', 'header.stamp.nanosec',
                                      'pose.position.x', 'pose.position.y', 'pose.position.z',
                                      'pose.orientation.x', 'pose.orientation.y',
                                      'pose.orientation.z', 'pose.orientation.w'])
Pose = tuple[float, float, float, float, float, float, float]  # position, quaternion


class Observer(Node):
    """See the module docstring."""

    def __init__(self) -> None:
        super().__init__('platform_observer',
                         automatically_declare_parameters_from_overrides=True)
        self.config = declare_suite_parameters(self)
        self.mech = self.config.chain.mechanism
        self.rate = float(parameter(self, 'observer_rate_hz', 50.0,
                                    'rate of /platform/realized [Hz]'))
        if not self.rate > 0:
            raise ValueError('observer_rate_hz must be > 0')
        self.odom: list[tuple[int, np.ndarray, np.ndarray] | None] = [None, None, None]
        # the newest commands and their stamps (ns), oldest first; trimmed to the newest
        # KEEP_COMMANDS whenever twice that many have come (bisect needs a list)
        self.commands: list[tuple[int, Pose]] = []
        self.stamps: list[int] = []
        self.q_guess: np.ndarray | None = None
        self.R_guess: np.ndarray | None = None
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        for i in range(3):
            self.create_subscription(Odometry, f'/agv{i + 1}/odom',
                                     lambda msg, k=i: self.on_odom(k, msg), qos)
        self.create_subscription(PlatformCommand, '/platform/command', self.on_command, qos,
                                 raw=True)
        self.realized_pub = self.create_publisher(PoseStamped, '/platform/realized', qos)
        self.error_pub = self.create_publisher(TrackingError, '/platform/tracking_error', qos)
        self.create_timer(1.0 / self.rate, self.on_timer)

    def on_odom(self, k: int, msg: Odometry) -> None:
        self.odom[k] = (conv.stamp_to_ns(msg.header.stamp), conv.vec(msg.pose.pose.position),
                        conv.vec(msg.twist.twist.linear))

    def on_command(self, data: bytes) -> None:
        """A serialized command (raw subscription): its stamp and pose are kept, converted
        to arrays only where the 50 Hz comparison needs them (at 1 kHz commands this
        callback is most of the observer's work)."""
        values = _COMMAND.unpack(data)
        if values is None:
            return
        stamp_ns = values[0] * 1_000_000_000 + values[1]
        if self.stamps and stamp_ns <= self.stamps[-1]:
            return
        self.commands.append((stamp_ns, values[2:]))
        self.stamps.append(stamp_ns)
        if len(self.stamps) >= 2 * KEEP_COMMANDS:
            del self.commands[:-KEEP_COMMANDS], self.stamps[:-KEEP_COMMANDS]

    @staticmethod
    def _pose(pose: Pose) -> tuple[np.ndarray, np.ndarray] | None:
        """A command's pose (q, R), None when it is not a valid one."""
        q, quat = np.array(pose[:3]), np.array(pose[3:])
        if not (np.isfinite(q).all() and np.isfinite(quat).all()) or np.linalg.norm(quat) < 0.5:
            return None
        return q, quat_to_matrix(normalize_quat(quat))

    def _command_at(self, t_ns: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The command interpolated at t_ns (None outside the buffered stream, or next to an
        invalid command)."""
        if not self.commands:
            return None
        stamps = self.stamps
        j = bisect.bisect_left(stamps, t_ns)
        if j == 0:
            return None if t_ns < stamps[0] else self._pose(self.commands[0][1])
        if j == len(stamps):
            return self._pose(self.commands[-1][1]) if t_ns - stamps[-1] < 1e9 else None
        (t0, m0), (t1, m1) = self.commands[j - 1], self.commands[j]
        p0, p1 = self._pose(m0), self._pose(m1)
        if p0 is None or p1 is None:
            return None
        (q0, R0), (q1, R1) = p0, p1
        s = (t_ns - t0) / (t1 - t0)
        return q0 + s * (q1 - q0), rotvec_to_matrix(s * matrix_to_rotvec(R1 @ R0.T)) @ R0

    def on_timer(self) -> None:
        if self.q_guess is None:
            # FK's first initial guess: the newest valid command
            first = next((p for p in map(self._pose, (m for _, m in reversed(self.commands)))
                          if p is not None), None)
            if first is None:
                return
            self.q_guess, self.R_guess = first
        if any(o is None for o in self.odom):
            return
        # the three odometries are from different instants: bring them to the newest one
        # with their own velocities (the AGV body frame is parallel to world)
        stamp_ns = max(o[0] for o in self.odom)  # type: ignore[index]
        b = np.array([o[1] + o[2] * ((stamp_ns - o[0]) * 1e-9)  # type: ignore[index]
                      for o in self.odom])
        fk = forward_kinematics(self.mech, b, self.q_guess, self.R_guess)
        converged = bool(np.all(fk.converged))
        err = TrackingError()
        err.header.stamp = conv.ns_to_stamp(stamp_ns)
        err.header.frame_id = 'world'
        err.converged = converged
        if converged:
            q, R = np.asarray(fk.q), np.asarray(fk.R)
            self.q_guess, self.R_guess = q, R
            self.realized_pub.publish(conv.pose_stamped(err.header.stamp, q, R))
            ref = self._command_at(stamp_ns)
            if ref is None:
                return  # no command at this time: nothing to compare with
            dq = q - ref[0]
            dr = matrix_to_rotvec(R @ ref[1].T)
            err.position_error, err.rotation_error = conv.to_vector3(dq), conv.to_vector3(dr)
            err.position_error_norm = float(np.linalg.norm(dq))
            err.rotation_error_norm = float(np.linalg.norm(dr))
        self.error_pub.publish(err)


def main(args: list[str] | None = None) -> int:
    return run_node(Observer, 'platform_observer', args)


if __name__ == '__main__':
    sys.exit(main())
