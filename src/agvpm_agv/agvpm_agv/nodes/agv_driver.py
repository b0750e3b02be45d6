"""AGV driver node: one per robot, in the namespace ``/agv<i>``.

Subscribes ``setpoint`` (``agvpm_msgs/AgvSetpoint``) and ``leg_load`` (``agvpm_msgs/LegLoad``)
and drives an :class:`agvpm_agv.sim.AgvHardware`: the simulated synchro-drive AGV by default
(parameter ``hardware: sim``). A real AGV's serial or CAN driver is a subclass of
``AgvHardware`` registered in :data:`HARDWARE`; nothing else here changes.

Publishes ``odom`` (``nav_msgs/Odometry``, frame ``world``, child ``agv<i>/base_link``),
``joint_states`` (``sensor_msgs/JointState``: ``agv<i>_steer``, ``agv<i>_drive``) and its own
status on ``/diagnostics``. Without a setpoint for ``setpoint_timeout`` seconds it stops the
AGV (decelerating within the actuator limits) and reports it; the timeout is judged on
the tick after a late one (a tick ``LATE_FRACTION`` of the timeout after the previous one
finds a process that was not running, with the setpoints of meanwhile perhaps still queued
behind it).

The callbacks only keep the newest setpoint and leg load, read from the serialized message
(``raw`` subscriptions, :mod:`agvpm_agv.nodes.wire`: no rclpy message is made); the control
loop (``control_rate_hz``) commands the hardware from them, with position feedback, and
steps it. At 1 kHz setpoints this keeps a driver's work per message to a few microseconds.
The odometry and joint states are published as bytes too (:mod:`agvpm_agv.nodes.wire`).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from agvpm_agv.nodes.common import declare_dataclass, run_node, warn_if_not_alone
from agvpm_agv.params import AgvLimits, AgvParams
from agvpm_agv.nodes.wire import JointStatePacker, Unpacker, odometry_packer
from agvpm_agv.sim import AgvHardware, SimulatedAgv
from agvpm_msgs.msg import AgvSetpoint, LegLoad


class Setpoint(NamedTuple):
    """What the driver uses of an ``AgvSetpoint`` (world frame, SI units, see the message)."""

    agv: int
    x: float
    y: float
    steer_angle: float
    steer_rate: float
    steer_acceleration: float
    drive_rate: float
    drive_acceleration: float


_SETPOINT = Unpacker(AgvSetpoint, ['agv', 'position.x', 'position.y', 'steer_angle',
                                   'steer_rate', 'steer_acceleration', 'drive_rate',
                                   'drive_acceleration'])
_LEG_FORCE = Unpacker(LegLoad, ['agv', 'force.x', 'force.y', 'force.z'])


def _make_sim(params: AgvParams, limits: AgvLimits, xy: tuple[float, float],
              steer_angle: float, timeout: float) -> AgvHardware:
    return SimulatedAgv(params, limits, position=xy, steer_angle=steer_angle,
                        command_timeout=timeout)


#: the longest wall-time gap [s] the simulated AGV catches up on in one control tick
MAX_CATCH_UP = 2.0

#: a control tick more than this fraction of setpoint_timeout after the previous one comes
#: from a process that was not running: its setpoint watchdog waits for the next tick
LATE_FRACTION = 0.5

#: hardware name -> factory(params, limits, (x, y), steer_angle, watchdog_timeout)
HARDWARE: dict[str, Callable[..., AgvHardware]] = {'sim': _make_sim}


class AgvDriver(Node):
    """Thin node around an :class:`AgvHardware` (see module docstring)."""

    def __init__(self) -> None:
        super().__init__('agv_driver')
        d = ParameterDescriptor
        self.agv = int(self.declare_parameter(
            'agv', 1, d(description='AGV index 1..3 (the namespace is /agv<i>)')).value)
        self.rate = float(self.declare_parameter(
            'control_rate_hz', 200.0, d(description='hardware update rate [Hz]')).value)
        odom_rate = float(self.declare_parameter(
            'odom_rate_hz', 50.0, d(description='odometry and joint-state rate [Hz]')).value)
        self.timeout = float(self.declare_parameter(
            'setpoint_timeout', 0.5,
            d(description='stop the AGV without a setpoint for this long [s]')).value)
        self.position_gain = float(self.declare_parameter(
            'position_gain', 4.0,
            d(description='along-track position feedback added to the drive rate [1/s]')).value)
        self.cross_track_gain = float(self.declare_parameter(
            'cross_track_gain', 2.0,
            d(description='Stanley cross-track gain of the steering correction [1/s]')).value)
        self.hardware_name = str(self.declare_parameter(
            'hardware', 'sim', d(description=f'hardware interface, one of {sorted(HARDWARE)}')
        ).value)
        self.params = AgvParams.from_dict(declare_dataclass(self, 'agv', AgvParams))
        self.limits = AgvLimits.from_dict(declare_dataclass(self, 'agv_limits', AgvLimits))
        if not 1 <= self.agv <= 3:
            raise ValueError(f'parameter agv must be 1..3, got {self.agv}')
        if self.hardware_name not in HARDWARE:
            raise ValueError(f'unknown hardware {self.hardware_name!r}; known: {sorted(HARDWARE)}')
        if not (self.rate > 0 and odom_rate > 0 and self.timeout > 0):
            raise ValueError('control_rate_hz, odom_rate_hz and setpoint_timeout must be > 0')

        self.hw: AgvHardware | None = None  # created at the first setpoint (homing)
        self.last_setpoint: Setpoint | None = None
        self.leg_force: tuple[float, float, float] | None = None  # newest, not yet applied
        self.last_setpoint_time = -math.inf
        self.setpoints = 0
        self.timed_out = False
        self.odom_every = max(1, round(self.rate / odom_rate))
        self.ticks = 0
        self.last_update = 0.0
        self.deferred = False  # the last tick was late and left the watchdog to this one
        self.prefix = f'agv{self.agv}'
        self.odom_wire = odometry_packer(f'{self.prefix}/base_link')
        self.joints_wire = JointStatePacker([f'{self.prefix}_steer', f'{self.prefix}_drive'])

        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(AgvSetpoint, 'setpoint', self.on_setpoint, qos, raw=True)
        self.create_subscription(LegLoad, 'leg_load', self.on_leg_load, qos, raw=True)
        self.odom_pub = self.create_publisher(Odometry, 'odom', qos)
        self.joint_pub = self.create_publisher(JointState, 'joint_states', qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(1.0 / self.rate, self.on_control)
        self.create_timer(1.0, self.on_diagnostics)
        warn_if_not_alone(self)
        self.get_logger().info(
            f'{self.prefix}: hardware {self.hardware_name}, waiting for setpoints')

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def on_setpoint(self, data: bytes) -> None:
        """A serialized ``AgvSetpoint`` (raw subscription)."""
        values = _SETPOINT.unpack(data)
        msg = None if values is None else Setpoint(*values)
        if msg is None or msg.agv != self.agv or not all(map(math.isfinite, msg[1:])):
            self.get_logger().warn(f'{self.prefix}: ignoring an invalid setpoint', once=True)
            return
        if self.hw is None:
            self.hw = HARDWARE[self.hardware_name](
                self.params, self.limits, (msg.x, msg.y), msg.steer_angle, self.timeout)
            self.get_logger().info(f'{self.prefix}: homed at ({msg.x:.4f}, {msg.y:.4f}) m')
        self.last_setpoint = msg
        self.last_setpoint_time = self._now()
        self.setpoints += 1
        if self.timed_out:
            self.get_logger().info(f'{self.prefix}: setpoints resumed')
            self.timed_out = False
            self.on_diagnostics()  # report the change now, not at the next 1 Hz tick

    def _command(self, msg: Setpoint) -> None:
        """Setpoint plus position feedback on the setpoint's b_i.

        Along the wheel heading the error feeds the drive rate (gain ``position_gain``);
        across it, while the setpoint moves, it turns the wheels by the Stanley angle
        ``atan(cross_track_gain * e / (speed + 0.05 m/s))`` (clipped to 0.3 rad) toward the
        path. At rest there is no cross-track correction (a synchro drive would have to steer
        on the spot for a sub-millimetre error).
        """
        assert self.hw is not None
        state = self.hw.read_state()
        err_x = msg.x - float(state.x)
        err_y = msg.y - float(state.y)
        c, s = math.cos(msg.steer_angle), math.sin(msg.steer_angle)
        along = err_x * c + err_y * s
        cross = -err_x * s + err_y * c
        drive_rate = msg.drive_rate + self.position_gain * along / self.params.wheel_radius
        speed = self.params.wheel_radius * msg.drive_rate  # signed, along the heading
        steer = msg.steer_angle
        if abs(speed) > self.params.hold_speed:
            delta = math.atan(self.cross_track_gain * cross / (abs(speed) + 0.05))
            delta = max(-0.3, min(0.3, delta))
            steer += delta if speed > 0 else -delta
        self.hw.command(steer, msg.steer_rate, drive_rate,
                        steer_acceleration=msg.steer_acceleration,
                        drive_acceleration=msg.drive_acceleration)

    def on_leg_load(self, data: bytes) -> None:
        """A serialized ``LegLoad`` (raw subscription)."""
        values = _LEG_FORCE.unpack(data)
        if values is not None and values[0] == self.agv and all(map(math.isfinite, values[1:])):
            self.leg_force = values[1:]  # applied on the next control tick

    def on_control(self) -> None:
        if self.hw is None:
            return
        now = time.monotonic()
        # A tick half a timeout after the previous one: this process was not running
        # (waiting for the CPU), and setpoints that came meanwhile may still be queued behind
        # this tick. The watchdog then decides on the next tick, after they have been taken
        # (once: a driver whose every tick is late still judges every second one).
        late = bool(self.last_update) and now - self.last_update > LATE_FRACTION * self.timeout
        defer = late and not self.deferred
        self.deferred = defer
        if (not self.timed_out and not defer
                and self._now() - self.last_setpoint_time > self.timeout):
            self.timed_out = True
            self.hw.stop()
            self.get_logger().warn(
                f'{self.prefix}: no setpoint for {self.timeout:.2f} s: stopping the AGV')
            self.on_diagnostics()
        elif self.last_setpoint is not None and not self.timed_out:
            self._command(self.last_setpoint)  # the newest setpoint, position loop closed
        if self.leg_force is not None:
            set_leg_force = getattr(self.hw, 'set_leg_force', None)
            if set_leg_force is not None:
                set_leg_force(np.array(self.leg_force))
            self.leg_force = None
        # advance by the wall time really elapsed, in steps of at most one control period:
        # a real AGV moves on while its driver process waits for the CPU (a late timer must
        # not slow the simulated AGV down or make it lose time); the simulated AGV's own
        # watchdog stops it after setpoint_timeout as the hardware's would. At most
        # MAX_CATCH_UP at once (a process stopped for longer, SIGSTOP say, resumes at rest).
        elapsed = (min(MAX_CATCH_UP, now - self.last_update) if self.last_update
                   else 1.0 / self.rate)
        self.last_update = now
        steps = max(1, math.ceil(elapsed * self.rate - 1e-9))
        for _ in range(steps):
            state = self.hw.update(elapsed / steps)
        self.ticks += 1
        if self.ticks % self.odom_every == 0:
            self._publish_state(state)

    def _publish_state(self, state: object) -> None:
        sec, nanosec = divmod(self.get_clock().now().nanoseconds, 1_000_000_000)
        r = self.params.wheel_radius
        steer = float(state.steer_angle)  # type: ignore[attr-defined]
        speed = r * float(state.drive_rate)  # type: ignore[attr-defined]
        # Odometry (frame world, child agv<i>/base_link): the AGV body keeps a fixed
        # orientation; the twist is in the child frame, which is parallel to world
        self.odom_pub.publish(self.odom_wire.pack((
            sec, nanosec, float(state.x), float(state.y),  # type: ignore[attr-defined]
            speed * math.cos(steer), speed * math.sin(steer))))
        self.joint_pub.publish(self.joints_wire.pack(
            sec, nanosec,
            (steer, float(state.drive_angle)),  # type: ignore[attr-defined]
            (float(state.steer_rate), float(state.drive_rate)),  # type: ignore[attr-defined]
            (float(state.steer_torque), float(state.drive_torque))))  # type: ignore[attr-defined]

    def on_diagnostics(self) -> None:
        status = DiagnosticStatus()
        status.name = f'agvpm: {self.prefix} driver'
        status.hardware_id = f'{self.prefix} ({self.hardware_name})'
        if self.hw is None:
            status.level, status.message = DiagnosticStatus.WARN, 'waiting for the first setpoint'
        elif self.timed_out:
            status.level, status.message = DiagnosticStatus.WARN, 'setpoint timeout: stopped'
        else:
            status.level, status.message = DiagnosticStatus.OK, 'tracking setpoints'
        values = {'setpoints': str(self.setpoints)}
        if self.hw is not None:
            st = self.hw.read_state()
            values.update(x=f'{float(st.x):.5f}', y=f'{float(st.y):.5f}',
                          steer_angle=f'{float(st.steer_angle):.5f}',
                          drive_rate=f'{float(st.drive_rate):.4f}', stopped=str(st.stopped))
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [status]
        self.diag_pub.publish(arr)


def main(args: list[str] | None = None) -> int:
    return run_node(AgvDriver, 'agv_driver', args)


if __name__ == '__main__':
    sys.exit(main())
