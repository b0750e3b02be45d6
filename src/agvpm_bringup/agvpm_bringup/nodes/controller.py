"""Motion-base controller: platform commands in, per-AGV setpoints, torques and leg loads out.

Subscribes ``/platform/command`` (``agvpm_msgs/PlatformCommand``) and ``/platform/pose``
(``geometry_msgs/PoseStamped``, for pose-only sources; velocity and acceleration are
estimated, see :mod:`agvpm_bringup.pose_filter`). For every executed command it publishes,
per AGV i, ``/agv<i>/setpoint``, ``/agv<i>/torque`` and ``/agv<i>/leg_load`` with
``header.stamp`` equal to the command's stamp; ``/platform/status`` at once on every
refusal and every change of state or code, otherwise at most ``status_rate_hz`` and at
least every ``STATUS_HEARTBEAT`` s (from the start: ``waiting for the first command``);
``/diagnostics`` at 1 Hz and ``/platform/markers`` at ``markers_rate_hz``.

A command that cannot be executed safely is refused with a reason on ``/platform/status``
and ``/diagnostics`` (published at once when the reason changes, at most at 10 Hz); the AGVs
then brake smoothly (see :mod:`agvpm_bringup.governor`). The same happens on a command
timeout and on ``/platform/stop``; ``/platform/resume`` blends back into the command stream.
Every AGV setpoint passes the final limiter of :mod:`agvpm_bringup.safety`: in TRACK mode a
command whose setpoints would jump is refused, in the governor's own modes (brake, hold,
blend) the setpoints are limited. Setpoints made on the controller's tick (brake, hold) are
stamped in the command stream's time base, continuing it, so that the setpoint stream has
one time base.

A driver whose odometry stops for ``driver_timeout`` is reported lost on ``/diagnostics``
and ``/rosout``; one judgement within ``LATE_TICKS`` ticks of a tick that came
``LATE_FRACTION`` of that timeout late is skipped (the controller itself was not running, and
the odometry of meanwhile may still be queued), never two in a row.

A controller started while the drivers already report odometry at rest (a restart) starts
from where the AGVs stand: the pose measured from their odometry positions and joint-state
headings (see :mod:`agvpm_bringup.safety`), and blends into the first command from there.

The node is thin: messages to arrays, one call of :class:`agvpm_bringup.safety.Supervisor`
(which holds every decision and the library chain), arrays to messages. The per-command
topics skip rclpy's message objects: ``/platform/command`` is read raw and the setpoints,
torques and leg loads are published as bytes (:mod:`agvpm_agv.nodes.wire`); bytes that are
not a whole command are refused as ``malformed``. The chain runs compiled
(``compiled_chain``, default on: ``ChainStepper(compiled=True)``, the same results bit for
bit, about twice as fast), made ready before the node subscribes to anything: loaded from
numba's cache in ~0.5 s, compiled in ~20-30 s where the cache is cold (``make setup`` fills
it); without numba the controller says so and runs the float path.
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

from agvpm_agv.nodes.common import run_node, warn_if_not_alone
from agvpm_agv.nodes.wire import odometry_unpacker, read_joint_state
from agvpm_bringup import conversions as conv
from agvpm_bringup.config import SuiteConfig
from agvpm_bringup.nodes.markers import marker_array
from agvpm_bringup.nodes.params import declare_suite_parameters, parameter
from agvpm_dynamics.chain import ChainStepper
from agvpm_bringup.pose_filter import PoseDifferentiator
from agvpm_bringup.safety import Outcome, Supervisor
from agvpm_msgs.msg import AgvSetpoint, AgvTorque, LegLoad, MotionBaseStatus, PlatformCommand


#: stamp, position and velocity of an /agv<i>/odom (agvpm_agv.nodes.wire.ODOMETRY_READ)
_ODOMETRY = odometry_unpacker()

#: a tick more than this fraction of driver_timeout after the previous one comes from a
#: process that was not running; the driver links are judged again LATE_TICKS ticks later
LATE_FRACTION = 0.5
LATE_TICKS = 3
#: s: /platform/status is published at least this often, also before the first command
STATUS_HEARTBEAT = 1.0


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
        self.status_rate = float(parameter(
            self, 'status_rate_hz', 50.0,
            'rate of /platform/status while nothing changes; every refusal and every change '
            'of state or code is published at once; 0: one status per command [Hz]'))
        self.driver_timeout = float(parameter(
            self, 'driver_timeout', 0.5,
            'report an AGV driver missing after no odometry for this long [s]'))
        self.initial_heading = float(parameter(
            self, 'initial_heading_deg', 0.0,
            'wheel heading (REP 103) assumed for an AGV whose driver has not reported its '
            'steer angle before the first command [deg]'))
        compiled_chain = bool(parameter(
            self, 'compiled_chain', True,
            'run the chain compiled (numba; the same results, about twice as fast); falls '
            'back to the float path where numba is missing'))
        if not (self.tick_rate > 0 and markers_rate > 0 and self.driver_timeout > 0):
            raise ValueError('controller_rate_hz, markers_rate_hz, driver_timeout must be > 0')
        if not self.status_rate >= 0:
            raise ValueError('status_rate_hz must be >= 0')
        self.chain_path = 'float'
        if compiled_chain:
            self.config = self._compiled(self.config)

        self.sup = Supervisor(self.config, self.tick_rate)
        self.sup.heading_seed = np.full(3, math.radians(self.initial_heading))
        self.sup.odometry_timeout = self.driver_timeout
        self.pose_filter = PoseDifferentiator(self.config.governor.quaternion_tolerance)
        self.driver_seen = [-math.inf] * 3
        self.last_tick = math.inf  # monotonic time of the last tick (none yet: not late)
        self.starved_until = -math.inf
        self.links_deferred = False  # the last link judgement was skipped (at most one is)
        self.driver_fault_reported = [False] * 3
        self.last_diagnostics = -math.inf
        self.diagnostics_code: str | None = None
        # the last /platform/status: wall time, state, code, commands rejected and received
        self.status_published: tuple[float, int, str, int, int] | None = None

        # Reliable keep-last 5000 (5 s at 1 kHz, the most Fast DDS keeps without an XML
        # profile) for what a reliable reader must not lose: a reader (the recorder) starved
        # of CPU for seconds is repaired from the writer's history once it runs again. A
        # volatile writer frees acknowledged samples, so this costs memory only while a
        # reader lags. Commands: 100 (0.1 s at 1 kHz, 1 s at 100 Hz): a controller that falls
        # further behind loses the oldest commands rather than executing them late (the
        # setpoint limiter keeps the setpoints smooth across the gap).
        qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        command_qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.setpoint_pubs = [self.create_publisher(AgvSetpoint, f'/agv{i}/setpoint', qos)
                              for i in (1, 2, 3)]
        self.torque_pubs = [self.create_publisher(AgvTorque, f'/agv{i}/torque', qos)
                            for i in (1, 2, 3)]
        self.load_pubs = [self.create_publisher(LegLoad, f'/agv{i}/leg_load', qos)
                          for i in (1, 2, 3)]
        self.status_pub = self.create_publisher(MotionBaseStatus, '/platform/status', qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.marker_pub = self.create_publisher(MarkerArray, '/platform/markers', 10)
        # raw: read without rclpy making a message (agvpm_agv.nodes.wire)
        self.create_subscription(PlatformCommand, '/platform/command', self.on_command,
                                 command_qos, raw=True)
        self.create_subscription(PoseStamped, '/platform/pose', self.on_pose, command_qos)
        for i in (1, 2, 3):
            self.create_subscription(Odometry, f'/agv{i}/odom',
                                     lambda data, k=i - 1: self._on_odom(k, data), 10, raw=True)
            self.create_subscription(JointState, f'/agv{i}/joint_states',
                                     lambda data, k=i - 1: self._on_joint_state(k, data), 10,
                                     raw=True)
        self.create_service(Trigger, '/platform/stop', self.on_stop)
        self.create_service(Trigger, '/platform/resume', self.on_resume)
        self.create_timer(1.0 / self.tick_rate, self.on_tick)
        self.create_timer(1.0, self.on_diagnostics)
        self.create_timer(1.0 / markers_rate, self.on_markers)
        self.get_logger().info(
            f'layout {self.config.chain.mechanism.layout}, chain {self.chain_path}; waiting '
            'for /platform/command')
        warn_if_not_alone(self)

    def _compiled(self, config: SuiteConfig) -> SuiteConfig:
        """``config`` with compiled steppers, once they are ready (compiled or loaded from
        numba's cache here, before any subscription exists); unchanged if they cannot be."""
        start = time.monotonic()
        try:
            ChainStepper(config.chain, compiled=True)
        except Exception as exc:  # no numba, or it failed: the float path is complete
            self.get_logger().warn(f'compiled chain unavailable ({exc}); chain on floats')
            return config
        self.chain_path = f'compiled (ready in {time.monotonic() - start:.2f} s)'
        return dataclasses.replace(config, compiled_chain=True)

    # -- inputs ---------------------------------------------------------------------------
    def on_command(self, data: bytes) -> None:
        """A serialized ``PlatformCommand`` (raw subscription)."""
        self._guarded(self._on_command, data)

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
            try:
                self._output(self.sup.internal_error(exc), None)
            except Exception:  # noqa: BLE001 -- never let the controller die
                self.get_logger().error('internal error while reporting an internal error\n'
                                        + traceback.format_exc())

    def _on_command(self, data: bytes) -> None:
        parsed = conv.command_wire(data)
        if parsed is None:
            self._output(self.sup.malformed(f'a /platform/command message of {len(data)} B '
                                            'could not be read'), None)
            return
        arrays, has_jerk, stamp = parsed
        stamp_ns, q, quat, vectors = arrays
        outcome = self.sup.command(stamp_ns, q, quat, vectors,
                                   lambda unit: conv.arrays_motion(arrays, unit, has_jerk),
                                   time.monotonic(), self.get_clock().now().nanoseconds)
        self._output(outcome, stamp)

    def _on_pose(self, msg: PoseStamped) -> None:
        stamp_ns = conv.stamp_to_ns(msg.header.stamp)
        q, quat = conv.vec(msg.pose.position), conv.quat(msg.pose.orientation)
        outcome = self.sup.command(stamp_ns, q, quat, np.zeros((1, 3)),
                                   lambda unit: self.pose_filter.update(stamp_ns * 1e-9, q, unit),
                                   time.monotonic(), self.get_clock().now().nanoseconds)
        self._output(outcome, (msg.header.stamp.sec, msg.header.stamp.nanosec))

    def _on_tick(self) -> None:
        now = time.monotonic()
        self._note_late(now)
        self.last_tick = now
        self._output(self.sup.tick(now), None)
        last = self.status_published
        if last is not None and last[4] != self.sup.received and self._status_due():
            self._publish_status()  # the counters of the commands since the last one
        elif last is None or now - last[0] >= STATUS_HEARTBEAT:
            self._publish_status()  # at least every STATUS_HEARTBEAT s, from the start
        if self.diagnostics_code != self.sup.code and now - self.last_diagnostics >= 0.1:
            self.on_diagnostics()

    def _note_late(self, now: float) -> None:
        """A tick LATE_FRACTION of driver_timeout late: this process was not running, and
        odometry of meanwhile may still be queued behind the timers (see on_diagnostics)."""
        if now - self.last_tick > LATE_FRACTION * self.driver_timeout:
            self.starved_until = now + LATE_TICKS / self.tick_rate

    def _on_odom(self, k: int, data: bytes) -> None:
        """A serialized ``nav_msgs/Odometry`` of AGV ``k`` (raw subscription)."""
        values = _ODOMETRY.unpack(data)
        if values is None:
            self.get_logger().warn(f'ignoring a malformed /agv{k + 1}/odom message', once=True)
            return
        # the twist is in the child frame, which is parallel to world (see the driver)
        self.sup.odometry(k, np.array(values[2:5]), np.array(values[5:8]), time.monotonic())
        self._driver_alive(k)

    def _on_joint_state(self, k: int, data: bytes) -> None:
        """A serialized ``sensor_msgs/JointState`` of AGV ``k``: its first position is the
        steer angle (raw subscription)."""
        joints = read_joint_state(data)
        if joints is None:
            self.get_logger().warn(f'ignoring a malformed /agv{k + 1}/joint_states message',
                                   once=True)
        elif joints[3]:
            self.sup.joint_state(k, joints[3][0], time.monotonic())

    def on_stop(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        self._guarded(self.sup.stop)
        self._guarded(self._publish_status)
        resp.success, resp.message = True, 'soft stop'
        return resp

    def on_resume(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        self._guarded(self.sup.resume)
        self._guarded(self._publish_status)
        resp.success, resp.message = True, 'resumed: blending into the next commands'
        return resp

    # -- outputs --------------------------------------------------------------------------
    def _output(self, outcome: Outcome, command_stamp: tuple[int, int] | None) -> None:
        """Log, then publish what the supervisor decided."""
        logger = self.get_logger()
        for level, text in self.sup.log:
            # one call site per severity: rclpy refuses two severities from one line
            if level == 'error':
                logger.error(text)
            elif level == 'warn':
                logger.warning(text)
            else:
                logger.info(text)
        self.sup.log.clear()
        out = outcome.sample
        # (sec, nanosec): the command's own, or one made on the tick in its time base
        sec_nsec = (command_stamp if outcome.from_command and command_stamp is not None
                    else divmod(int(outcome.stamp_ns), 1_000_000_000))
        if out is not None:
            # serialized here (agvpm_agv.nodes.wire): a fifth of the cost of rclpy's messages
            setpoints = conv.setpoint_wire(sec_nsec, int(outcome.mode), out.b, out.b_dot,
                                           out.b_ddot, out.steer_angle, out.steer_rate,
                                           out.steer_acceleration, out.drive_rate,
                                           out.drive_acceleration)
            torques = conv.torque_wire(sec_nsec, out.drive_torque, out.steer_torque)
            loads = conv.leg_load_wire(sec_nsec, out.force, out.moment, out.normal_force,
                                       out.mu, out.leg_angle, out.elevation)
            for i in range(3):
                self.torque_pubs[i].publish(torques[i])
                self.load_pubs[i].publish(loads[i])
            for i in range(3):
                self.setpoint_pubs[i].publish(setpoints[i])
        if outcome.status and self._status_due():
            self._publish_status()

    def _status_due(self) -> bool:
        """Whether the status after this input is published: every refusal and every change
        of state or code at once, otherwise at most ``status_rate_hz``."""
        last, sup = self.status_published, self.sup
        return (self.status_rate == 0.0 or last is None
                or (int(sup.state), sup.code, sup.rejected) != last[1:4]
                or time.monotonic() - last[0] >= 1.0 / self.status_rate)

    def _publish_status(self) -> None:
        sup = self.sup
        msg = MotionBaseStatus()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.state, msg.code, msg.reason = int(sup.state), sup.code, sup.reason
        self.status_published = (time.monotonic(), msg.state, msg.code, sup.rejected,
                                 sup.received)
        if sup.last_stamp_ns is not None:
            msg.last_command_stamp = conv.ns_to_stamp(sup.last_stamp_ns)
        msg.commands_received, msg.commands_rejected = sup.received, sup.rejected
        if sup.last_outputs is not None:
            msg.max_friction_required = float(np.max(sup.last_outputs.mu))
            msg.min_leg_elevation = float(np.min(sup.last_outputs.elevation))
        self.status_pub.publish(msg)

    def _driver_alive(self, k: int) -> None:
        self.driver_seen[k] = time.monotonic()
        if self.driver_fault_reported[k]:
            self.driver_fault_reported[k] = False
            self.get_logger().info(f'agv{k + 1} driver is back')
            self.on_diagnostics()

    def on_diagnostics(self) -> None:
        now = time.monotonic()
        sup = self.sup
        self.last_diagnostics, self.diagnostics_code = now, sup.code
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        main = DiagnosticStatus(name='agvpm: motion_base_controller',
                                hardware_id='motion_base')
        level = {MotionBaseStatus.OK: DiagnosticStatus.OK,
                 MotionBaseStatus.LIMITED: DiagnosticStatus.WARN,
                 MotionBaseStatus.STOPPED: DiagnosticStatus.WARN}.get(int(sup.state),
                                                                       DiagnosticStatus.ERROR)
        main.level = level
        main.message = sup.reason or 'tracking commands'
        main.values = [KeyValue(key='state', value=str(int(sup.state))),
                       KeyValue(key='code', value=sup.code),
                       KeyValue(key='mode', value=sup.governor.mode.value),
                       KeyValue(key='commands_received', value=str(sup.received)),
                       KeyValue(key='commands_rejected', value=str(sup.rejected))]
        arr.status.append(main)
        # just after a late tick, skip one judgement of the links (not two in a row: a
        # controller starved all the time still reports a silent driver)
        defer = now < self.starved_until and not self.links_deferred
        self.links_deferred = defer
        for k in range(3):
            link = DiagnosticStatus(name=f'agvpm: agv{k + 1} link', hardware_id=f'agv{k + 1}')
            age = now - self.driver_seen[k]
            if age > self.driver_timeout and (self.driver_fault_reported[k] or not defer):
                # never heard (a simulated AGV reports no odometry before its first
                # setpoint homes it): a warning; heard, then silent: an error
                link.level = DiagnosticStatus.WARN if math.isinf(age) else DiagnosticStatus.ERROR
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
        if self.sup.last_outputs is not None:
            stamp = self.get_clock().now().to_msg()
            self.marker_pub.publish(marker_array(stamp, self.sup.last_outputs, self.config))
        # a driver that falls silent is reported within driver_timeout, not at 1 Hz only
        now = time.monotonic()
        self._note_late(now)
        if any(
                not self.driver_fault_reported[k] and not math.isinf(self.driver_seen[k])
                and now - self.driver_seen[k] > self.driver_timeout for k in range(3)):
            self.on_diagnostics()


def main(args: list[str] | None = None) -> int:
    return run_node(Controller, 'motion_base_controller', args, prog='controller')


if __name__ == '__main__':
    sys.exit(main())
