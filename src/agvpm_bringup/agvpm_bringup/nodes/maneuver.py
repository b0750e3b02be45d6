"""Maneuver publisher node ``/maneuver``: plays a maneuver of the library on
``/platform/command`` (``agvpm_msgs/PlatformCommand``) on a wall-clock schedule, then exits.

Usage: ``agvpm maneuver --ros-args [--params-file P] -p maneuver:=paper1 -p rate_hz:=100.0
[-p repeat:=N] [-p start_delay:=1.0]``, or a general 6-dof segment from the start pose
(default the paper's; ``segment.start_position``, ``segment.start_rotation``):
``-p maneuver:=segment -p segment.translation:=[0.1,0.0,0.02]
-p segment.rotation:=[0.0,0.0,0.2] -p segment.duration:=2.0``.

The trajectory is sampled by the library (``agvpm_kinematics``: ``paper_maneuver_1``,
``paper_maneuver_2``, ``segment``) at ``rate_hz``. Sample k is stamped
``header.stamp = t0 + t_k`` (t0: ROS time of the start) and published when the wall clock
reaches that time: deadlines are absolute (t0 + t_k on the monotonic clock), so the
schedule does not drift however long the maneuver. A late command is still published (no
sample is dropped). ``repeat: N`` plays the maneuver N times, alternately forward and
time-reversed, so that the commanded pose stays continuous.

Before trajectory time 0 (``start_delay`` after the wait), the node waits up to
``wait_for_subscribers`` seconds for a subscriber of ``/platform/command``, for the nodes of
``wait_for_nodes`` (default the controller) to subscribe it, and for subscribers on
``wait_for_topics`` (default the drivers' ``/agv<i>/setpoint``); ``[]`` waits for none.

Parameters are declared with descriptions (``agvpm maneuver --ros-args -p ...``). The
mechanism (which fixes the start height of the paper's maneuvers) comes from the parameter
file given with ``--params-file`` (else the installed one).
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import statistics
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from agvpm_agv.nodes.common import help_requested
from agvpm_bringup.tools.cli import MANEUVERS
from agvpm_msgs.msg import PlatformCommand

TOPIC = '/platform/command'
#: s to wait at the end for every subscriber's acknowledgement of every command
ACK_WAIT = 3.5


def trajectory_to_commands(traj: Any, start_ns: int, frame_id: str = 'world'
                           ) -> list[PlatformCommand]:
    """One ``PlatformCommand`` per trajectory sample (field copies, no physics).

    Parameters
    ----------
    traj : agvpm_kinematics.Trajectory
        ``t`` (N,) [s]; ``q``, ``q_dot``, ``q_ddot``, ``q_dddot`` (N, 3) platform mass centre,
        world [m, m/s, m/s^2, m/s^3]; ``R`` (N, 3, 3) platform_to_world; ``omega``,
        ``omega_dot``, ``omega_ddot`` (N, 3) platform angular velocity and its derivatives,
        world [rad/s, rad/s^2, rad/s^3].
    start_ns : int
        ROS time of trajectory time 0 [ns]; sample k is stamped ``start_ns + t_k``.
    frame_id : str
        ``header.frame_id`` of every command.

    Returns
    -------
    list of PlatformCommand
        N commands with pose (orientation as a unit quaternion (x, y, z, w)), twist, accel
        and jerk filled in and ``has_jerk`` true.
    """
    from agvpm_kinematics import matrix_to_quat

    t = np.asarray(traj.t, dtype=np.float64)
    stamps = int(start_ns) + np.round(t * 1e9).astype(np.int64)
    quat = matrix_to_quat(np.asarray(traj.R, dtype=np.float64)).tolist()
    q, qd, qdd, qddd = (np.asarray(a, dtype=np.float64).tolist()
                        for a in (traj.q, traj.q_dot, traj.q_ddot, traj.q_dddot))
    w, wd, wdd = (np.asarray(a, dtype=np.float64).tolist()
                  for a in (traj.omega, traj.omega_dot, traj.omega_ddot))
    out = []
    for k, ns in enumerate(stamps.tolist()):
        msg = PlatformCommand()
        msg.header.stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        msg.header.frame_id = frame_id
        p, o = msg.pose.position, msg.pose.orientation
        p.x, p.y, p.z = q[k]
        o.x, o.y, o.z, o.w = quat[k]
        v, a = msg.twist, msg.accel
        v.linear.x, v.linear.y, v.linear.z = qd[k]
        v.angular.x, v.angular.y, v.angular.z = w[k]
        a.linear.x, a.linear.y, a.linear.z = qdd[k]
        a.angular.x, a.angular.y, a.angular.z = wd[k]
        msg.has_jerk = True
        msg.jerk.x, msg.jerk.y, msg.jerk.z = qddd[k]
        msg.angular_jerk.x, msg.angular_jerk.y, msg.angular_jerk.z = wdd[k]
        out.append(msg)
    return out


def back_and_forth(traj: Any, repeat: int) -> Any:
    """``traj`` played ``repeat`` times, every second time reversed in time, end to end.

    The reversed play of x(t), t in [0, T], is x(T - t): positions, orientations and
    accelerations are mirrored in time, velocities and jerks also change sign. Consecutive
    plays share their junction sample, which appears once.

    Parameters
    ----------
    traj : agvpm_kinematics.Trajectory
        Trajectory with fields as in :func:`trajectory_to_commands`, starting at ``t[0]``.
    repeat : int
        Number of plays, >= 1.

    Returns
    -------
    agvpm_kinematics.Trajectory
        Same type, ``repeat * (N - 1) + 1`` samples.
    """
    if repeat < 1:
        raise ValueError(f'repeat must be >= 1, got {repeat}')
    if repeat == 1:
        return traj
    t = np.asarray(traj.t, dtype=np.float64)
    span = t[-1] - t[0]
    even = {'q': 1, 'q_dot': -1, 'q_ddot': 1, 'q_dddot': -1, 'R': 1, 'omega': -1,
            'omega_dot': 1, 'omega_ddot': -1}
    parts: dict[str, list[np.ndarray]] = {k: [] for k in (*even, 't')}
    for n in range(repeat):
        tail = slice(None) if n == 0 else slice(1, None)
        if n % 2 == 0:
            tn = t - t[0]
        else:
            tn = span - (t[::-1] - t[0])
        parts['t'].append((t[0] + n * span + tn)[tail])
        for name, sign in even.items():
            arr = np.asarray(getattr(traj, name), dtype=np.float64)
            parts[name].append((arr if n % 2 == 0 else sign * arr[::-1])[tail])
    return dataclasses.replace(traj, **{k: np.concatenate(v) for k, v in parts.items()})


def params_file_from_args(args: Sequence[str]) -> str | None:
    """The last ``--params-file FILE`` among the ROS arguments of a command line."""
    found, ros, k = None, False, 0
    while k < len(args):
        a = args[k]
        if a == '--ros-args':
            ros = True
        elif a == '--':
            ros = False
        elif ros and a == '--params-file' and k + 1 < len(args):
            found = args[k + 1]
            k += 1
        k += 1
    return found


def load_mechanism(params_file: str | None) -> tuple[Any, str]:
    """The mechanism of the parameter file, and where it came from.

    Reads ``params_file`` (default: the installed ``share/agvpm_bringup/config/agvpm.yaml``)
    with ``agvpm_bringup.config.load_chain_config`` when the package provides it, else with
    the library's ``agvpm_dynamics.chain.ChainConfig.from_yaml`` (section ``mechanism``);
    the paper's mechanism (``Mechanism.default()``) when there is no file.
    """
    from agvpm_kinematics import Mechanism

    if params_file is None:
        try:
            from agvpm_bringup.tools.launch import default_params_file

            path = default_params_file()
            params_file = str(path) if path.is_file() else None
        except Exception:  # noqa: BLE001 -- no ament index: stay with the default
            params_file = None
    if params_file is None:
        return Mechanism.default(), 'Mechanism.default() (no parameter file)'
    try:
        loader = importlib.import_module('agvpm_bringup.config').load_chain_config
    except (ImportError, AttributeError):
        from agvpm_dynamics.chain import ChainConfig

        loader = ChainConfig.from_yaml
    config = loader(params_file)
    mech = config if isinstance(config, Mechanism) else config.mechanism
    return mech, params_file


def build_trajectory(mech: Any, maneuver: str, rate_hz: float, *, duration: float = 0.0,
                     translation: Sequence[float] = (0.0, 0.0, 0.0),
                     rotation: Sequence[float] = (0.0, 0.0, 0.0), segment_duration: float = 2.0,
                     start_position: Sequence[float] | None = None,
                     start_rotation: Sequence[float] = (0.0, 0.0, 0.0)) -> Any:
    """Sample the named maneuver of the library (one library call).

    Parameters
    ----------
    mech : agvpm_kinematics.Mechanism
        Geometry (fixes the start height of the paper's maneuvers).
    maneuver : {'paper1', 'paper2', 'segment'}
        ``paper_maneuver_1``, ``paper_maneuver_2``, or ``segment`` from the start pose.
    rate_hz : float
        Sample rate [Hz].
    duration : float
        Length of paper1/paper2 [s]; 0: the library's default.
    translation : sequence of 3 float
        segment: displacement of the mass centre, world [m].
    rotation : sequence of 3 float
        segment: rotation vector (fixed axis), world [rad].
    segment_duration : float
        segment: duration of the move, which starts at t = 0 [s].
    start_position : sequence of 3 float or None
        segment: start position of the mass centre, world [m]; None: the paper's start pose
        (level, above the origin, legs at 48.6 deg).
    start_rotation : sequence of 3 float
        segment: start orientation as a rotation vector, world [rad].

    Returns
    -------
    agvpm_kinematics.Trajectory
    """
    import agvpm_kinematics as kin

    if maneuver in ('paper1', 'paper2'):
        fn = kin.paper_maneuver_1 if maneuver == 'paper1' else kin.paper_maneuver_2
        return fn(mech, rate_hz=rate_hz, **({'duration': duration} if duration > 0 else {}))
    if maneuver == 'segment':
        if start_position is None:
            start_position = (0.0, 0.0, kin.height_for_leg_angle(mech))
        t = kin.sample_times(rate_hz, segment_duration)
        return kin.segment(t, 0.0, segment_duration, start_position,
                           kin.rotvec_to_matrix(np.asarray(start_rotation, dtype=np.float64)),
                           translation, rotation)
    raise ValueError(f'unknown maneuver {maneuver!r}; one of {", ".join(MANEUVERS)}')


class ManeuverPublisher(Node):
    """Publishes one sampled maneuver (see the module docstring)."""

    def __init__(self, args: Sequence[str]) -> None:
        super().__init__('maneuver')

        def declare(name: str, default: Any, description: str) -> Any:
            return self.declare_parameter(name, default, ParameterDescriptor(
                description=description, dynamic_typing=True)).value

        self.maneuver = str(declare('maneuver', 'paper1',
                                    'maneuver to play: ' + ', '.join(MANEUVERS)))
        self.rate_hz = float(declare('rate_hz', 100.0, 'sampling and publishing rate [Hz]'))
        self.repeat = int(declare('repeat', 1, 'number of plays, alternately forward and '
                                  'time-reversed [1]'))
        self.start_delay = float(declare('start_delay', 1.0, 'delay between the first '
                                         'subscriber and trajectory time 0 [s]'))
        self.wait_subscribers = float(declare(
            'wait_for_subscribers', 10.0,
            f'wait up to this long for a subscriber of {TOPIC} (0: do not wait) [s]'))
        duration = float(declare('duration', 0.0, 'length of paper1/paper2; 0: the '
                                 "library's default [s]"))
        translation = [float(v) for v in declare(
            'segment.translation', [0.0, 0.0, 0.0],
            'segment: displacement of the platform mass centre, world [m]')]
        rotation = [float(v) for v in declare(
            'segment.rotation', [0.0, 0.0, 0.0],
            'segment: rotation vector of the platform (axis times angle), world [rad]')]
        segment_duration = float(declare('segment.duration', 2.0, 'segment: duration [s]'))
        start_position = [float(v) for v in declare(
            'segment.start_position', [0.0, 0.0, 0.0],
            'segment: start position of the mass centre, world [m]; all zero: the paper '
            'start pose (level above the origin, legs at 48.6 deg)')]
        start_rotation = [float(v) for v in declare(
            'segment.start_rotation', [0.0, 0.0, 0.0],
            'segment: start orientation as a rotation vector, world [rad]')]
        self.frame_id = str(declare('frame_id', 'world', 'header.frame_id of the commands'))
        # ([] on the command line reads as "not set": None)
        self.wait_nodes = ['/' + str(v).lstrip('/') for v in declare(
            'wait_for_nodes', ['/motion_base_controller'],
            f'before starting, also wait (within wait_for_subscribers) until each of these '
            f'nodes subscribes {TOPIC}: by default the controller ([]: none)') or []]
        self.wait_topics = [str(v) for v in declare(
            'wait_for_topics', ['/agv1/setpoint', '/agv2/setpoint', '/agv3/setpoint'],
            'before starting, also wait (within wait_for_subscribers) until each of these '
            'topics has a subscriber: by default the three AGV drivers ([]: none)') or []]
        if not (self.rate_hz > 0.0 and math.isfinite(self.rate_hz)):
            raise ValueError(f'rate_hz must be positive, got {self.rate_hz}')
        if self.repeat < 1:
            raise ValueError(f'repeat must be >= 1, got {self.repeat}')
        if any(len(v) != 3 for v in (translation, rotation, start_position, start_rotation)):
            raise ValueError('segment.translation, .rotation, .start_position and '
                             '.start_rotation need 3 numbers each')
        mech, source = load_mechanism(params_file_from_args(args))
        traj = build_trajectory(
            mech, self.maneuver, self.rate_hz, duration=duration, translation=translation,
            rotation=rotation, segment_duration=segment_duration,
            start_position=start_position if any(start_position) else None,
            start_rotation=start_rotation)
        self.traj = back_and_forth(traj, self.repeat)
        t = np.asarray(self.traj.t, dtype=np.float64)
        self.offsets_ns = np.round((t - t[0]) * 1e9).astype(np.int64)
        self.get_logger().info(
            f'{self.maneuver} x{self.repeat}: {len(t)} commands over {t[-1] - t[0]:.3f} s at '
            f'{self.rate_hz:g} Hz; mechanism {mech.layout} from {source}')
        # keep-last 5000: a recorder starved for seconds is repaired from this history
        self.pub = self.create_publisher(PlatformCommand, TOPIC, QoSProfile(
            depth=5000, reliability=ReliabilityPolicy.RELIABLE))

    def run(self, executor: SingleThreadedExecutor) -> int:
        """Wait for a subscriber, then publish every command at its time; the exit status."""
        log = self.get_logger()
        deadline = time.monotonic() + self.wait_subscribers

        def missing() -> list[str]:
            """What is not there yet: topics without a subscriber, nodes not subscribed."""
            out = [TOPIC] if self.pub.get_subscription_count() == 0 else []
            out += [t for t in self.wait_topics if self.count_subscribers(t) == 0]
            if self.wait_nodes:
                subscribed = {f'{i.node_namespace.rstrip("/")}/{i.node_name}'
                              for i in self.get_subscriptions_info_by_topic(TOPIC)}
                out += [f'{n} on {TOPIC}' for n in self.wait_nodes if n not in subscribed]
            return out

        while self.wait_subscribers > 0.0 and missing() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        if self.wait_subscribers > 0.0 and (absent := missing()):
            log.warning(f'no subscriber: {", ".join(absent)} after '
                        f'{self.wait_subscribers:g} s: publishing anyway')
        # t0: ROS time and monotonic time of trajectory time t[0], taken together.
        t0_ns = self.get_clock().now().nanoseconds + round(self.start_delay * 1e9)
        t0_mono = time.monotonic_ns() + round(self.start_delay * 1e9)
        t_first = float(np.asarray(self.traj.t)[0])
        msgs = trajectory_to_commands(self.traj, t0_ns - round(t_first * 1e9), self.frame_id)
        lateness = []
        for msg, offset in zip(msgs, self.offsets_ns.tolist(), strict=True):
            due = t0_mono + offset
            while (remaining := due - time.monotonic_ns()) > 0:
                time.sleep(min(remaining * 1e-9, 0.1))
            self.pub.publish(msg)
            lateness.append((time.monotonic_ns() - due) * 1e-9)
            if not rclpy.ok():
                return 0
        span = (time.monotonic_ns() - t0_mono) * 1e-9
        # the readers acknowledge on the writer's heartbeat, every 3 s with Fast DDS's
        # defaults: 2 s (as before) timed out in 2 of 3 demos with every command delivered
        if not self.pub.wait_for_all_acked(Duration(seconds=ACK_WAIT)):
            log.info(f'not every subscriber acknowledged every command within {ACK_WAIT:g} s '
                     '(one may have gone)')
        late = sorted(lateness)
        log.info(f'published {len(msgs)} commands in {span:.3f} s; lateness median '
                 f'{statistics.median(late) * 1e3:.3f} ms, p99 '
                 f'{late[min(len(late) - 1, int(0.99 * len(late)))] * 1e3:.3f} ms, max '
                 f'{late[-1] * 1e3:.3f} ms')
        return 0


def main(args: list[str] | None = None) -> int:
    args = list(sys.argv if args is None else args)
    if help_requested(args, 'maneuver', __doc__):
        return 0
    rclpy.init(args=args)
    node = None
    executor = SingleThreadedExecutor()
    status = 0
    try:
        node = ManeuverPublisher(args)
        executor.add_node(node)
        status = node.run(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, TypeError) as exc:
        rclpy.logging.get_logger('maneuver').fatal(str(exc))
        status = 2
    finally:
        executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
