"""Motion-base controller: platform commands in, per-AGV setpoints, torques and leg loads out.

Subscribes ``/platform/command`` (``agvpm_msgs/PlatformCommand``) and ``/platform/pose``
(``geometry_msgs/PoseStamped``, for pose-only sources; velocity and acceleration are
estimated, see :mod:`agvpm_bringup.pose_filter`). For every executed command it publishes,
per AGV i, ``/agv<i>/setpoint``, ``/agv<i>/torque`` and ``/agv<i>/leg_load`` with
``header.stamp`` equal to the command's stamp, and ``/platform/status``; ``/diagnostics`` at
1 Hz and ``/platform/markers`` at ``markers_rate_hz``.

A command that cannot be executed safely is refused with a reason on ``/platform/status``
and ``/diagnostics``; the AGVs then brake smoothly (see :mod:`agvpm_bringup.governor`). The
same happens on a command timeout and on ``/platform/stop``; ``/platform/resume`` blends
back into the command stream. The node itself is thin: message to arrays, one call of the
library chain (:class:`agvpm_dynamics.chain.ChainStepper`), arrays to messages.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
import traceback

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from agvpm_agv.nodes.common import run_node
from agvpm_bringup import conversions as conv
from agvpm_bringup.config import SuiteConfig
from agvpm_bringup.nodes.params import declare_suite_parameters, parameter
from agvpm_bringup.governor import Governor, Mode, PlatformMotion, validate_command
from agvpm_bringup.nodes.markers import marker_array
from agvpm_bringup.pose_filter import PoseDifferentiator
from agvpm_bringup.safety import assess, ChainOutputs, solve
from agvpm_dynamics.chain import ChainStepper
from agvpm_kinematics.rotation import normalize_quat
from agvpm_msgs.msg import AgvSetpoint, AgvTorque, LegLoad, MotionBaseStatus, PlatformCommand

_MODE_TO_SETPOINT = {Mode.TRACK: AgvSetpoint.MODE_TRACK, Mode.BLEND: AgvSetpoint.MODE_TRACK,
                     Mode.BRAKE: AgvSetpoint.MODE_HOLD, Mode.HOLD: AgvSetpoint.MODE_HOLD,
                     Mode.IDLE: AgvSetpoint.MODE_HOLD}


class Controller(Node):
    """See the module docstring."""

    def __init__(self) -> None:
        super().__init__('motion_base_controller',
                         automatically_declare_parameters_from_overrides=True)
        self.config: SuiteConfig = declare_suite_parameters(self)
        self.tick_rate = float(parameter(
            self, 'controller_rate_hz', 100.0, 'rate of the soft-stop / timeout loop [Hz]'))
        markers_rate = float(parameter(
            self, 'markers_rate_hz', 10.0, 'rate of /platform/markers [Hz]'))
        self.driver_timeout = float(parameter(
            self, 'driver_timeout', 0.5,
            'report an AGV driver missing after no odometry for this long [s]'))
        self.initial_heading = float(parameter(
            self, 'initial_heading_deg', 0.0,
            'wheel heading (REP 103) assumed for an AGV whose driver has not reported its '
            'steer angle before the first command [deg]'))
        if not (self.tick_rate > 0 and markers_rate > 0 and self.driver_timeout > 0):
            raise ValueError('controller_rate_hz, markers_rate_hz, driver_timeout must be > 0')

        self.governor = Governor(self.config.governor)
        self.stepper: ChainStepper | None = None  # made at the first command (see _seed)
        self.driver_heading: list[float | None] = [None, None, None]
        self.last_solved_t: float | None = None
        self.hold_ticks = 0
        self.pose_filter = PoseDifferentiator(self.config.governor.quaternion_tolerance)
        self.last_stamp_ns: int | None = None
        self.last_command_wall = time.monotonic()
        self.last_outputs: ChainOutputs | None = None
        self.received = 0
        self.rejected = 0
        self.state = MotionBaseStatus.OK
        self.code = ''
        self.reason = 'waiting for the first command'
        self.driver_seen = [-math.inf] * 3
        self.driver_fault_reported = [False] * 3

        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.setpoint_pubs = [self.create_publisher(AgvSetpoint, f'/agv{i}/setpoint', qos)
                              for i in (1, 2, 3)]
        self.torque_pubs = [self.create_publisher(AgvTorque, f'/agv{i}/torque', qos)
                            for i in (1, 2, 3)]
        self.load_pubs = [self.create_publisher(LegLoad, f'/agv{i}/leg_load', qos)
                          for i in (1, 2, 3)]
        self.status_pub = self.create_publisher(MotionBaseStatus, '/platform/status', qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.marker_pub = self.create_publisher(MarkerArray, '/platform/markers', 10)
        self.create_subscription(PlatformCommand, '/platform/command', self.on_command, qos)
        self.create_subscription(PoseStamped, '/platform/pose', self.on_pose, qos)
        for i in (1, 2, 3):
            self.create_subscription(Odometry, f'/agv{i}/odom',
                                     lambda _msg, k=i - 1: self._driver_alive(k), 10)
            self.create_subscription(JointState, f'/agv{i}/joint_states',
                                     lambda msg, k=i - 1: self._on_joint_state(k, msg), 10)
        self.create_service(Trigger, '/platform/stop', self.on_stop)
        self.create_service(Trigger, '/platform/resume', self.on_resume)
        self.create_timer(1.0 / self.tick_rate, self.on_tick)
        self.create_timer(1.0, self.on_diagnostics)
        self.create_timer(1.0 / markers_rate, self.on_markers)
        self.get_logger().info(
            f'layout {self.config.chain.mechanism.layout}; waiting for /platform/command')

    # -- inputs ---------------------------------------------------------------------------
    def on_command(self, msg: PlatformCommand) -> None:
        self._guarded(self._on_command, msg)

    def on_pose(self, msg: PoseStamped) -> None:
        self._guarded(self._on_pose, msg)

    def on_tick(self) -> None:
        self._guarded(self._on_tick)

    def _guarded(self, fn, *args) -> None:  # type: ignore[no-untyped-def]
        """A motion base must not lose its controller to one bad input: an unexpected
        error refuses the command (soft stop) and is logged with its traceback."""
        try:
            fn(*args)
        except Exception as exc:  # noqa: BLE001
            self.get_logger().error(f'internal error, command refused: {exc!r}\n'
                                    + traceback.format_exc())
            self.rejected += 1
            self.governor.refuse()
            self._set_status(MotionBaseStatus.REJECTED, 'internal_error', repr(exc))
            self._publish_status(None)

    def _on_command(self, msg: PlatformCommand) -> None:
        self.received += 1
        self.last_command_wall = time.monotonic()
        stamp_ns, q, quat, vectors = conv.command_arrays(msg)
        problem = validate_command(stamp_ns, self.last_stamp_ns, q, quat, vectors,
                                   self.config.governor.quaternion_tolerance)
        if problem is not None:
            self._refuse(msg.header.stamp, *problem)
            return
        self.last_stamp_ns = stamp_ns
        self._execute(conv.command_motion(msg, normalize_quat(quat)), msg.header.stamp)

    def _on_pose(self, msg: PoseStamped) -> None:
        self.received += 1
        self.last_command_wall = time.monotonic()
        stamp_ns = conv.stamp_to_ns(msg.header.stamp)
        q, quat = conv.vec(msg.pose.position), conv.quat(msg.pose.orientation)
        problem = validate_command(stamp_ns, self.last_stamp_ns, q, quat, np.zeros((1, 3)),
                                   self.config.governor.quaternion_tolerance)
        if problem is not None:
            self._refuse(msg.header.stamp, *problem)
            return
        self.last_stamp_ns = stamp_ns
        motion = self.pose_filter.update(stamp_ns * 1e-9, q, normalize_quat(quat))
        self._execute(motion, msg.header.stamp)

    # -- decisions ------------------------------------------------------------------------
    def _execute(self, cmd: PlatformMotion, stamp: object) -> None:
        motion = self.governor.on_command(cmd)
        if motion is None:
            # stop requested, or still braking: the command is noted but not executed
            if self.governor.stop_requested:
                self._set_status(MotionBaseStatus.STOPPED, 'stop_requested',
                                 'stop requested: commands are ignored until /platform/resume')
            self._publish_status(stamp)
            return
        out = self._solve(motion)
        problem = assess(out, self.config)
        if problem is not None:
            self._refuse(stamp, *problem)
            return
        self.governor.accepted(motion)
        self._publish(out, stamp, _MODE_TO_SETPOINT[self.governor.mode])
        if self.governor.mode == Mode.BLEND:
            self._set_status(MotionBaseStatus.LIMITED, 'blending',
                             'blending back into the command stream')
        else:
            warn = out.warning(self.config)
            if warn is None:
                self._set_status(MotionBaseStatus.OK, '', '')
            else:
                self._set_status(MotionBaseStatus.LIMITED, *warn)
        self._publish_status(stamp)

    def _solve(self, motion: PlatformMotion) -> ChainOutputs:
        """One chain call. The chain's clock must increase; the soft-stop loop runs on its
        own ticks, so a motion at or before the last solved time is nudged forward by 1 us
        (it only affects the eq 24 difference, used when a command has no jerk)."""
        if self.last_solved_t is not None and motion.t <= self.last_solved_t:
            motion = dataclasses.replace(motion, t=self.last_solved_t + 1e-6)
        self.last_solved_t = motion.t
        return solve(self._stepper(), motion, self.config.workspace)

    def _stepper(self) -> ChainStepper:
        """The streaming chain, seeded at first use with the wheel headings the drivers
        report (``joint_states``), else ``initial_heading_deg``: a streaming controller
        cannot look ahead to each AGV's first motion, and a NaN heading must never be
        published."""
        if self.stepper is None:
            fallback = math.radians(self.initial_heading)
            seed = [fallback if h is None else h for h in self.driver_heading]
            self.stepper = self.config.chain_stepper(np.array(seed))
            self.get_logger().info(
                'wheel headings at start [deg]: '
                + ', '.join(f'{math.degrees(h):.1f}' for h in seed))
        return self.stepper

    def _on_joint_state(self, k: int, msg: JointState) -> None:
        if msg.position and math.isfinite(msg.position[0]):
            self.driver_heading[k] = float(msg.position[0])

    def _refuse(self, stamp: object, code: str, reason: str) -> None:
        self.rejected += 1
        if self.code != code:
            self.get_logger().warn(f'command refused ({code}): {reason}')
        self.governor.refuse()
        self._set_status(MotionBaseStatus.REJECTED, code, reason)
        self._publish_status(stamp)

    def _on_tick(self) -> None:
        dt = 1.0 / self.tick_rate
        silent = time.monotonic() - self.last_command_wall
        if (self.governor.mode in (Mode.TRACK, Mode.BLEND)
                and silent > self.config.governor.command_timeout):
            self.governor.timeout()
            self._set_status(MotionBaseStatus.STOPPED, 'command_timeout',
                             f'no command for {self.config.governor.command_timeout:g} s: '
                             'soft stop')
            self.get_logger().warn('command timeout: soft stop')
        motion = self.governor.brake_step(dt)
        if motion is None:
            self.hold_ticks += 1
            if (self.governor.mode == Mode.HOLD and self.governor.executed is not None
                    and self.hold_ticks % max(1, round(self.tick_rate / 10.0)) == 0):
                # at 10 Hz: keep the drivers holding position (their watchdog stays quiet)
                motion = self.governor.executed
            else:
                return
        out = self._solve(motion)
        if assess(out, self.config) is not None:
            motion = self.governor.freeze()
            if motion is None:
                return
            out = self._solve(motion)
            if assess(out, self.config) is not None:
                return  # nothing safe to publish; the drivers' watchdogs stop the AGVs
        stamp = conv.ns_to_stamp(self.get_clock().now().nanoseconds)
        self._publish(out, stamp, AgvSetpoint.MODE_STOP if self.state == MotionBaseStatus.STOPPED
                      else AgvSetpoint.MODE_HOLD)
        self._publish_status(stamp)

    def on_stop(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        self.governor.request_stop()
        self._set_status(MotionBaseStatus.STOPPED, 'stop_requested',
                         'stop requested: soft stop, commands ignored until /platform/resume')
        self._publish_status(conv.ns_to_stamp(self.get_clock().now().nanoseconds))
        resp.success, resp.message = True, 'soft stop'
        return resp

    def on_resume(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        self.governor.resume()
        resp.success, resp.message = True, 'resumed: blending into the next commands'
        return resp

    # -- outputs --------------------------------------------------------------------------
    def _publish(self, out: ChainOutputs, stamp: object, mode: int) -> None:
        if not out.all_finite():
            self.get_logger().error('internal: non-finite chain output withheld')
            return
        self.last_outputs = out
        setpoints = conv.setpoint_messages(stamp, mode, out.b, out.b_dot, out.b_ddot,
                                           out.steer_angle, out.steer_rate,
                                           out.steer_acceleration, out.drive_rate,
                                           out.drive_acceleration)
        torques = conv.torque_messages(stamp, out.drive_torque, out.steer_torque)
        loads = conv.leg_load_messages(stamp, out.force, out.moment, out.normal_force, out.mu,
                                       out.leg_angle, out.elevation)
        for i in range(3):
            self.torque_pubs[i].publish(torques[i])
            self.load_pubs[i].publish(loads[i])
        for i in range(3):
            self.setpoint_pubs[i].publish(setpoints[i])

    def _set_status(self, state: int, code: str, reason: str) -> None:
        self.state, self.code, self.reason = state, code, reason

    def _publish_status(self, stamp: object) -> None:
        msg = MotionBaseStatus()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.state, msg.code, msg.reason = self.state, self.code, self.reason
        if self.last_stamp_ns is not None:
            msg.last_command_stamp = conv.ns_to_stamp(self.last_stamp_ns)
        msg.commands_received, msg.commands_rejected = self.received, self.rejected
        if self.last_outputs is not None:
            msg.max_friction_required = float(np.max(self.last_outputs.mu))
            msg.min_leg_elevation = float(np.min(self.last_outputs.elevation))
        self.status_pub.publish(msg)

    def _driver_alive(self, k: int) -> None:
        self.driver_seen[k] = time.monotonic()
        if self.driver_fault_reported[k]:
            self.driver_fault_reported[k] = False
            self.get_logger().info(f'agv{k + 1} driver is back')
            self.on_diagnostics()

    def on_diagnostics(self) -> None:
        now = time.monotonic()
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        main = DiagnosticStatus(name='agvpm: motion_base_controller',
                                hardware_id='motion_base')
        level = {MotionBaseStatus.OK: DiagnosticStatus.OK,
                 MotionBaseStatus.LIMITED: DiagnosticStatus.WARN,
                 MotionBaseStatus.STOPPED: DiagnosticStatus.WARN}.get(self.state,
                                                                       DiagnosticStatus.ERROR)
        main.level = level
        main.message = self.reason or 'tracking commands'
        main.values = [KeyValue(key='state', value=str(self.state)),
                       KeyValue(key='code', value=self.code),
                       KeyValue(key='mode', value=self.governor.mode.value),
                       KeyValue(key='commands_received', value=str(self.received)),
                       KeyValue(key='commands_rejected', value=str(self.rejected))]
        arr.status.append(main)
        for k in range(3):
            link = DiagnosticStatus(name=f'agvpm: agv{k + 1} link', hardware_id=f'agv{k + 1}')
            age = now - self.driver_seen[k]
            if age > self.driver_timeout:
                link.level = DiagnosticStatus.ERROR
                link.message = ('no odometry from the driver yet' if math.isinf(age)
                                else f'driver silent for {age:.2f} s')
                if not self.driver_fault_reported[k] and not math.isinf(age):
                    self.driver_fault_reported[k] = True
                    self.get_logger().error(f'agv{k + 1} driver lost ({age:.2f} s silent)')
            else:
                link.level, link.message = DiagnosticStatus.OK, 'driver alive'
            link.values = [KeyValue(key='odometry_age',
                                    value='inf' if math.isinf(age) else f'{age:.3f}')]
            arr.status.append(link)
        self.diag_pub.publish(arr)

    def on_markers(self) -> None:
        if self.last_outputs is not None:
            stamp = self.get_clock().now().to_msg()
            self.marker_pub.publish(marker_array(stamp, self.last_outputs, self.config))
        # a driver that falls silent is reported within driver_timeout, not at 1 Hz only
        now = time.monotonic()
        if any(not self.driver_fault_reported[k] and not math.isinf(self.driver_seen[k])
               and now - self.driver_seen[k] > self.driver_timeout for k in range(3)):
            self.on_diagnostics()


def main(args: list[str] | None = None) -> int:
    return run_node(Controller, 'motion_base_controller', args)


if __name__ == '__main__':
    sys.exit(main())
