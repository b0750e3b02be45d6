"""Rejection paths of the running suite: every kind of bad command is refused with its code on
/platform/status and /diagnostics, nothing non-finite is published on any topic, and the AGVs
brake smoothly to rest -- setpoint drive rates fall to 0 within the configured deceleration,
the simulated AGVs' odometry follows. A command timeout does the same.

The launcher starts the real controller, three AGV drivers, the observer and the recorder; a
:class:`Bench` in the test process publishes the commands (a cycloidal move along x from the
pose the base holds) and follows the status and the setpoints live; the checks read every
topic from the recorder's bag once the suite has stopped (recording in a separate process
keeps the test's own publisher on time). Each bad command is sent at the move's top speed
(0.5 m/s, zero acceleration), after which nothing more is sent. The helpers here
(:class:`Bench`, :class:`Suite`, :func:`move`, :func:`step_ratios`, ...) are shared with
test_stop_resume and test_fuzz_controller.
"""

from __future__ import annotations

import array
import math
import os
import pathlib
import sys
import threading
import time
from collections.abc import Callable, Iterable

import numpy as np
import pytest

from agvpm_testing import Procs, stamp_ns

pytestmark = pytest.mark.system

AGVS = (1, 2, 3)


def suite_topics() -> dict[str, type]:
    """Every topic the suite publishes (the contract's table), with its type."""
    from agvpm_msgs.msg import AgvSetpoint, AgvTorque, LegLoad, MotionBaseStatus, TrackingError
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState
    from visualization_msgs.msg import MarkerArray
    topics: dict[str, type] = {'/platform/status': MotionBaseStatus,
                               '/platform/markers': MarkerArray,
                               '/diagnostics': DiagnosticArray,
                               '/platform/realized': PoseStamped,
                               '/platform/tracking_error': TrackingError}
    for i in AGVS:
        topics.update({f'/agv{i}/setpoint': AgvSetpoint, f'/agv{i}/torque': AgvTorque,
                       f'/agv{i}/leg_load': LegLoad, f'/agv{i}/odom': Odometry,
                       f'/agv{i}/joint_states': JointState})
    return topics


class Bench:
    """The test's side of the ROS graph: raw recordings of topics (bytes kept, decoded on
    demand, so that recording costs little), a command publisher, the stop/resume clients.

    ``bench.received(topic)`` is the list of (monotonic receive time [s], message).
    """

    def __init__(self, topics: dict[str, type], name: str = 'agvpm_test_bench') -> None:
        import rclpy
        from agvpm_msgs.msg import PlatformCommand
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from std_srvs.srv import Trigger

        self.types = topics
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.lock = threading.Lock()
        self.raw: dict[str, list[tuple[float, bytes]]] = {t: [] for t in topics}
        self._decoded: dict[str, list[tuple[float, object]]] = {t: [] for t in topics}
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        for topic, cls in topics.items():
            self.node.create_subscription(cls, topic, self._cb(topic), qos, raw=True)
        self.pub = self.node.create_publisher(
            PlatformCommand, '/platform/command',
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self.clients = {s: self.node.create_client(Trigger, f'/platform/{s}')
                        for s in ('stop', 'resume')}
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.running = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _cb(self, topic: str) -> Callable[[bytes], None]:
        def on_msg(data: bytes) -> None:
            with self.lock:
                self.raw[topic].append((time.monotonic(), data))
        return on_msg

    def _spin(self) -> None:
        while self.running:
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 -- context shut down while spinning
                if not self.running:
                    return
                raise

    def count(self, topic: str) -> int:
        with self.lock:
            return len(self.raw[topic])

    def received(self, topic: str, since: float = -math.inf) -> list[tuple[float, object]]:
        """Messages of ``topic`` received at or after ``since`` (monotonic [s]), decoded."""
        from rclpy.serialization import deserialize_message
        with self.lock:
            raw = list(self.raw[topic])
        done = self._decoded[topic]
        for t, data in raw[len(done):]:
            done.append((t, deserialize_message(data, self.types[topic])))
        return [(t, m) for t, m in done if t >= since]

    def last(self, topic: str) -> object | None:
        """The last message of ``topic`` (decoded), or None."""
        from rclpy.serialization import deserialize_message
        with self.lock:
            if not self.raw[topic]:
                return None
            data = self.raw[topic][-1][1]
        return deserialize_message(data, self.types[topic])

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def wait_for(self, predicate: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.02)
        return bool(predicate())

    def call(self, service: str, timeout: float = 10.0) -> object:
        from std_srvs.srv import Trigger
        client = self.clients[service]
        assert client.wait_for_service(timeout_sec=timeout), f'/platform/{service} missing'
        future = client.call_async(Trigger.Request())
        assert self.wait_for(future.done, timeout), f'/platform/{service} did not answer'
        return future.result()

    def close(self) -> None:
        import rclpy
        self.running = False
        self.thread.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


# -- command streams ---------------------------------------------------------------------------

def config():  # type: ignore[no-untyped-def]
    from agvpm_bringup.config import SuiteConfig, default_params_file
    return SuiteConfig.from_yaml(default_params_file())


def start_pose(cfg) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    """The paper's start pose (legs at 48.6 deg), level."""
    from agvpm_kinematics.maneuvers import height_for_leg_angle
    return np.array([0.0, 0.0, height_for_leg_angle(cfg.chain.mechanism)]), np.eye(3)


def move(q0: np.ndarray, R0: np.ndarray, dq: Iterable[float], duration: float,
         rest: float = 0.3, tail: float = 0.5, rate_hz: float = 100.0,
         rotvec: Iterable[float] = (0.0, 0.0, 0.0)):  # type: ignore[no-untyped-def]
    """A cycloidal move by ``dq`` [m] (and ``rotvec`` [rad]) over ``duration`` [s], after
    ``rest`` s at the start pose and followed by ``tail`` s at the end pose."""
    from agvpm_kinematics.maneuvers import segment
    t = np.arange(0.0, rest + duration + tail + 1e-9, 1.0 / rate_hz)
    return segment(t, rest, rest + duration, q0, R0, list(dq), list(rotvec))


def commands(traj, start_ns: int) -> list:  # type: ignore[no-untyped-def]
    """One PlatformCommand per sample (with jerk), stamped start_ns + t_k."""
    from agvpm_bringup.conversions import motion_command
    from agvpm_bringup.governor import PlatformMotion
    out = []
    for k in range(traj.t.shape[0]):
        m = PlatformMotion(float(traj.t[k]), traj.q[k], traj.R[k], traj.q_dot[k],
                           traj.omega[k], traj.q_ddot[k], traj.omega_dot[k], traj.q_dddot[k],
                           traj.omega_ddot[k])
        out.append(motion_command(m, start_ns + round(float(traj.t[k]) * 1e9)))
    return out


def play(bench: Bench, msgs: list, start: float, times: np.ndarray) -> None:  # type: ignore[type-arg]
    """Publish msgs[k] at monotonic time start + times[k] (absolute deadlines)."""
    for msg, t in zip(msgs, times, strict=True):
        delay = start + float(t) - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        bench.pub.publish(msg)


def held_pose(bench: Bench, cfg, q_guess: np.ndarray, R_guess: np.ndarray  # type: ignore[no-untyped-def]
              ) -> tuple[np.ndarray, np.ndarray]:
    """The pose the base holds: forward kinematics of the last setpoints' AGV points."""
    from agvpm_kinematics import forward_kinematics
    b = np.array([[m.position.x, m.position.y, m.position.z] for m in  # type: ignore[attr-defined]
                  (bench.last(f'/agv{i}/setpoint') for i in AGVS)])
    fk = forward_kinematics(cfg.chain.mechanism, b, q_guess, R_guess)
    assert bool(fk.converged)
    return np.asarray(fk.q), np.asarray(fk.R)


# -- checks ------------------------------------------------------------------------------------

def step_ratios(setpoints: list, cfg) -> dict[str, float]:  # type: ignore[no-untyped-def,type-arg]
    """Worst ratio, over consecutive setpoints of one AGV, of each step to its limit
    (> 1: violated), from the published fields and stamps alone. A heading step right after
    a setpoint at rest in TRACK mode (the AGV steers in place before its first motion) is
    reported apart as ``presteer`` [rad]. Limits: agv_limits (steer rate and acceleration,
    speed, rolling acceleration) and controller.max_agv_jerk; a rate change may exceed
    limit * dt by the jerk's quarter step (the trapezoid of two samples)."""
    lim, agv = cfg.chain.agv_limits, cfg.chain.agv
    r = agv.wheel_radius
    acc, jerk = lim.max_acceleration / r, cfg.governor.max_agv_jerk / r
    worst = dict.fromkeys(('steer_rate', 'steer_rate_change', 'heading_change', 'speed',
                           'drive_rate_change', 'drive_acceleration',
                           'drive_acceleration_change', 'position_change', 'presteer'), 0.0)
    for a, b in zip(setpoints, setpoints[1:], strict=False):
        dt = (stamp_ns(b.header.stamp) - stamp_ns(a.header.stamp)) * 1e-9
        assert dt > 0, 'setpoint stamps must increase'
        ratios = {
            'steer_rate': abs(b.steer_rate) / lim.max_steer_rate,
            'steer_rate_change': abs(b.steer_rate - a.steer_rate)
            / (lim.max_steer_acceleration * dt),
            'speed': abs(b.drive_rate) * r / lim.max_speed,
            'drive_rate_change': abs(b.drive_rate - a.drive_rate)
            / (acc * dt + jerk * dt * dt / 4),
            'drive_acceleration': abs(b.drive_acceleration) / acc,
            'drive_acceleration_change': abs(b.drive_acceleration - a.drive_acceleration)
            / (jerk * dt),
            'position_change': math.hypot(b.position.x - a.position.x,
                                          b.position.y - a.position.y) / (lim.max_speed * dt),
        }
        heading = abs(b.steer_angle - a.steer_angle)
        if b.mode == b.MODE_TRACK and abs(a.drive_rate) * r < agv.hold_speed \
                and a.steer_rate == 0.0:
            worst['presteer'] = max(worst['presteer'], heading)
        else:
            ratios['heading_change'] = heading / (lim.max_steer_rate * dt
                                                  + lim.max_steer_acceleration * dt * dt / 4)
        for key, value in ratios.items():
            worst[key] = max(worst[key], value)
    return worst


def assert_smooth(worst: dict[str, float], what: str) -> None:
    bad = {k: v for k, v in worst.items() if k != 'presteer' and v > 1.0 + 1e-9}
    assert not bad, f'{what}: setpoint steps beyond the limits: {bad}'


def finite(value: object) -> bool:
    """True when every float in a ROS message (recursively: fields, sequences, arrays) is
    finite."""
    if isinstance(value, float):
        return math.isfinite(value)
    if hasattr(value, 'get_fields_and_field_types'):
        return all(finite(getattr(value, name)) for name in value.__slots__)  # type: ignore[attr-defined]
    if isinstance(value, (list, tuple)):
        return all(finite(v) for v in value)
    if isinstance(value, (np.ndarray, array.array)):
        arr = np.asarray(value)
        return not np.issubdtype(arr.dtype, np.floating) or bool(np.isfinite(arr).all())
    return True


def nonfinite(recorded: dict[str, list[tuple[int, object]]]) -> dict[str, int]:
    """Number of messages per topic holding a NaN or an infinity (every float field)."""
    return {t: n for t, msgs in recorded.items()
            if (n := sum(not finite(m) for _, m in msgs))}


def diagnostic_code(arr: object) -> str | None:
    """The controller's ``code`` value in a DiagnosticArray (None: not the controller's)."""
    for s in arr.status:  # type: ignore[attr-defined]
        if s.name == 'agvpm: motion_base_controller':
            return next((kv.value for kv in s.values if kv.key == 'code'), None)
    return None


def s_curve(speed: float, dec: float, jerk: float, a0: float = 0.0) -> tuple[float, float]:
    """Stop time and distance from ``speed`` with along-path acceleration ``a0`` (closed
    form): the acceleration ramped to -dec at ``jerk``, held, ramped out at ``jerk``."""
    tau = (a0 + dec) / jerk
    dist = speed * tau + a0 * tau ** 2 / 2 - jerk * tau ** 3 / 6
    s = speed + a0 * tau - jerk * tau ** 2 / 2
    ramp = dec / jerk
    cruise = (s - dec * ramp / 2) / dec
    dist += s * cruise - dec * cruise ** 2 / 2
    s -= dec * cruise
    dist += s * ramp - dec * ramp ** 2 / 2 + jerk * ramp ** 3 / 6
    return tau + cruise + ramp, dist


# -- the running suite ------------------------------------------------------------------------

CONTROLLER_TOPICS = ('/platform/status', '/platform/markers', '/diagnostics',
                     *(f'/agv{i}/{t}' for i in AGVS for t in ('setpoint', 'torque', 'leg_load')))


class Suite:
    """The launcher (controller, drivers, observer, recorder; ``only``: a subset) and a
    Bench following ``live`` topics; :meth:`stop` ends the suite and reads the whole bag."""

    def __init__(self, live: Iterable[str], run_dir: pathlib.Path, timeout: float = 60.0,
                 only: str | None = None) -> None:
        self.procs = Procs()
        self.run_dir = run_dir
        self.launch = self.procs.python('agvpm_bringup.tools.launch', '--runs-dir', str(run_dir),
                                        '--color', 'never',
                                        *(('--only', only) if only else ()))
        types = suite_topics()
        self.bench = Bench({t: types[t] for t in live})
        node = self.bench.node
        recorded = set(types) if only is None else set(CONTROLLER_TOPICS)

        def ready() -> bool:
            subscribed = {t for t in recorded if any(
                i.node_name == 'agvpm_recorder' for i in node.get_subscriptions_info_by_topic(t))}
            return (subscribed == recorded
                    and node.count_subscribers('/platform/command') >= 1 + (only is None)
                    and (only is not None or all(node.count_subscribers(f'/agv{i}/setpoint') >= 2
                                                 for i in AGVS)))
        try:
            assert self.bench.wait_for(ready, timeout), self.procs.log(self.launch)
        except BaseException:
            self.close()
            raise
        self.recorded: dict[str, list[tuple[int, object]]] = {}

    def alive(self) -> bool:
        return self.launch.poll() is None

    def log(self) -> str:
        return self.procs.log(self.launch)

    def stop(self) -> dict[str, list[tuple[int, object]]]:
        """Stop the suite; every recorded message per topic as (log time [ns], message)."""
        from rclpy.serialization import deserialize_message

        from agvpm_bringup.tools.bagio.reader import Bag
        self.close()
        types = suite_topics()
        (bag_dir,) = self.run_dir.glob('*/bag')
        out: dict[str, list[tuple[int, object]]] = {t: [] for t in types}
        for topic, log_ns, _pub, data in Bag(bag_dir).messages([t for t in types]):
            out[topic].append((log_ns, deserialize_message(data, types[topic])))
        self.recorded = out
        return out

    def close(self) -> None:
        self.bench.close()
        self.procs.stop_all()


def window(recorded: dict[str, list[tuple[int, object]]], start_ns: int, end_ns: int
           ) -> dict[str, list[tuple[int, object]]]:
    """The recorded messages received in [start_ns, end_ns) (system time [ns])."""
    return {t: [(n, m) for n, m in msgs if start_ns <= n < end_ns]
            for t, msgs in recorded.items()}


# -- the tests ---------------------------------------------------------------------------------

def _bad(kind: str, msg, previous, cfg):  # type: ignore[no-untyped-def]
    """The bad command of ``kind`` made from the valid ``msg`` (``previous``: the one before)."""
    from agvpm_kinematics.maneuvers import height_for_leg_angle
    m = msg
    if kind == 'non_finite':
        m.twist.linear.y = math.nan
    elif kind == 'bad_quaternion':
        m.pose.orientation.w *= 1.01
    elif kind == 'unreachable':
        m.pose.position.z += 0.1
    elif kind == 'leg_angle_limit':
        m.pose.position.z = height_for_leg_angle(cfg.chain.mechanism, math.radians(44.0))
    elif kind == 'friction_limit':
        m.accel.linear.x, m.accel.linear.z = 3.0, -4.0
    elif kind == 'agv_speed_limit':
        m.twist.linear.x = 2.0
    elif kind == 'agv_acceleration_limit':
        m.accel.linear.z = 8.0
    elif kind == 'stamp_repeated':
        m.header.stamp = previous.header.stamp
    elif kind == 'stamp_backwards':
        from agvpm_bringup.conversions import ns_to_stamp
        m.header.stamp = ns_to_stamp(stamp_ns(previous.header.stamp) - 50_000_000)
    elif kind == 'malformed':   # bytes that are not a whole PlatformCommand (raw publish)
        from rclpy.serialization import serialize_message
        return serialize_message(m)[:-9]
    return m


KINDS = {  # kind -> (expected code, expected state)
    'non_finite': ('non_finite', 2), 'bad_quaternion': ('bad_quaternion', 2),
    'unreachable': ('unreachable', 2), 'leg_angle_limit': ('leg_angle_limit', 2),
    'friction_limit': ('friction_limit', 2), 'agv_speed_limit': ('agv_speed_limit', 2),
    'agv_acceleration_limit': ('agv_acceleration_limit', 2),
    'stamp_repeated': ('stamp_not_increasing', 2),
    'stamp_backwards': ('stamp_not_increasing', 2), 'malformed': ('malformed', 2),
    'timeout': ('command_timeout', 3)}
SPEED = 0.5  # m/s, top speed of each move, where the bad command comes
K_BAD = 81  # the last good command (80) is the one at the top speed (zero acceleration)


def _episode(suite: Suite, kind: str, pose, cfg, ep: dict) -> None:  # type: ignore[no-untyped-def,type-arg]
    """One move with one bad command (or a silence); fills in what the checks need."""
    bench = suite.bench
    gov = cfg.governor
    q0, R0 = pose
    traj = move(q0, R0, (SPEED / 2, 0.0, 0.0), 1.0)  # top speed at 0.8 s
    msgs = commands(traj, bench.now_ns())
    last = bench.last('/platform/status')
    ep.update(start_ns=bench.now_ns(), rejected0=getattr(last, 'commands_rejected', 0))
    received0 = getattr(last, 'commands_received', 0)
    t0 = time.monotonic()
    play(bench, msgs[:K_BAD], t0, traj.t[:K_BAD])
    ep['good_stamp'] = good = stamp_ns(msgs[K_BAD - 1].header.stamp)
    if kind != 'timeout':
        time.sleep(max(0.0, t0 + float(traj.t[K_BAD]) - time.monotonic()))
        bench.pub.publish(_bad(kind, msgs[K_BAD], msgs[K_BAD - 1], cfg))
    ep['bad_ns'] = bench.now_ns()
    stop_time, _ = s_curve(SPEED, gov.stop_deceleration, gov.stop_jerk)

    assert bench.wait_for(lambda: any(stamp_ns(m.header.stamp) == good  # type: ignore[attr-defined]
                                      for _, m in bench.received('/agv1/setpoint', t0)), 10.0), \
        'the controller did not execute the move'

    def at_rest() -> bool:
        sps = [bench.last(f'/agv{i}/setpoint') for i in AGVS]
        return all(sp is not None and stamp_ns(sp.header.stamp) > good + int(stop_time * 1e9)
                   and sp.drive_rate == 0.0 for sp in sps)  # type: ignore[attr-defined]
    assert bench.wait_for(at_rest, 10.0), 'the AGV setpoints did not come to rest'

    def settled() -> bool:
        odom = [bench.last(f'/agv{i}/odom') for i in AGVS]
        return all(o is not None and math.hypot(o.twist.twist.linear.x,  # type: ignore[attr-defined]
                                                o.twist.twist.linear.y) < 2e-3 for o in odom)
    bench.wait_for(settled, 6.0)  # the simulated AGVs catch up (checked from the bag)
    sent = K_BAD + (kind != 'timeout')

    def acknowledged() -> bool:
        st = bench.last('/platform/status')
        return st is not None and st.commands_received >= received0 + sent  # type: ignore[attr-defined]
    assert bench.wait_for(acknowledged, 5.0), 'the controller did not take every command'
    time.sleep(0.2)  # the diagnostics pass by
    ep['status'] = bench.last('/platform/status')
    ep['end_ns'] = bench.now_ns()
    ep['pose'] = held_pose(bench, cfg, q0, R0)
    ep['time'] = time.monotonic() - t0


@pytest.fixture(scope='module')
def episodes(tmp_path_factory):  # type: ignore[no-untyped-def]
    """Every kind of bad command in turn through one running suite, then its recording."""
    cfg = config()
    suite = Suite(['/platform/status'] + [f'/agv{i}/{t}' for i in AGVS
                                          for t in ('setpoint', 'odom')],
                  tmp_path_factory.mktemp('runs'))
    done: dict[str, object] = {}
    try:
        pose = start_pose(cfg)
        for kind in KINDS:
            for attempt in (1, 2):
                ep: dict[str, object] = {'attempt': attempt}
                done[kind] = ep
                try:
                    _episode(suite, kind, pose, cfg, ep)
                    break
                except Exception as exc:  # noqa: BLE001 -- reported by that kind's test
                    ep['error'] = f'{exc!r}\n{suite.log()[-3000:]}'
                    ep['end_ns'] = suite.bench.now_ns()
                    # a load spike (the test's own publisher stalled past the command
                    # timeout, ...): once more from where the base comes to rest
                    suite.bench.wait_for(lambda: all(
                        getattr(suite.bench.last(f'/agv{i}/setpoint'), 'drive_rate', 1.0)
                        == 0.0 for i in AGVS), 10.0)
                    time.sleep(0.5)
                    pose = held_pose(suite.bench, cfg, *pose)
            if 'error' in ep:
                break
            pose = ep['pose']
        alive = suite.alive()
        log = suite.log()
        recorded = suite.stop()
    finally:
        suite.close()
    yield done, recorded, alive, log, cfg


@pytest.mark.parametrize('kind', list(KINDS))
def test_bad_command_is_refused_and_the_agvs_brake(episodes, kind: str) -> None:  # type: ignore[no-untyped-def]
    done, recorded, alive, log, cfg = episodes
    assert alive, 'the suite died:\n' + log[-3000:]
    ep = done.get(kind)
    assert ep, 'not run (an earlier episode failed)'
    gov = cfg.governor
    code, st = KINDS[kind]
    rec = window(recorded, ep['start_ns'], ep['end_ns'])
    if os.environ.get('AGVPM_DEBUG') or 'error' in ep:
        prev = None
        for n, m in rec['/platform/status']:
            if (m.code, m.state) != prev:
                print(f'  {(n - ep["start_ns"]) * 1e-9:.3f} s rx {m.commands_received} rej '
                      f'{m.commands_rejected} {m.state} {m.code}: {m.reason}')
                prev = (m.code, m.state)
        for n, m in rec['/diagnostics']:
            for x in m.status:
                if x.name == 'agvpm: motion_base_controller':
                    print(f'  diag {(n - ep["start_ns"]) * 1e-9:.3f}',
                          [kv.value for kv in x.values])
        print('  end', (ep['end_ns'] - ep['start_ns']) * 1e-9)
    assert 'error' not in ep, ep['error']

    # the status: refused once, with the code and a reason; /diagnostics says so too (the
    # recorder's receive times may lag on a loaded machine: a longer window for them)
    last = ep['status']
    assert (last.code, last.state) == (code, st), (last.code, last.state, last.reason)
    assert last.reason
    assert last.commands_rejected == ep['rejected0'] + (kind != 'timeout')
    diag = [diagnostic_code(m) for n, m in recorded['/diagnostics']
            if ep['bad_ns'] <= n < ep['end_ns'] + 2_000_000_000]
    assert code in diag, diag

    # nothing non-finite on any topic during the episode
    assert not nonfinite(rec), nonfinite(rec)

    # the AGVs brake: drive rates fall monotonically to 0 within the soft-stop deceleration
    # (a pure translation: the AGVs decelerate like the platform), smoothly throughout
    stop_time, stop_distance = s_curve(SPEED, gov.stop_deceleration, gov.stop_jerk)
    report = []
    r = cfg.chain.agv.wheel_radius
    for i in AGVS:
        sps = [m for _, m in rec[f'/agv{i}/setpoint']]
        worst = step_ratios(sps, cfg)
        assert_smooth(worst, f'{kind}, agv{i}')
        brake = [m for m in sps if stamp_ns(m.header.stamp) >= ep['good_stamp']]
        assert all(m.mode == (m.MODE_STOP if kind == 'timeout' else m.MODE_HOLD)
                   for m in brake[1:]), kind
        v = np.array([abs(m.drive_rate) * r for m in brake])
        t = np.array([stamp_ns(m.header.stamp) for m in brake]) * 1e-9
        assert abs(v[0] - SPEED) < 1e-6
        assert np.all(np.diff(v) <= 1e-12), 'an AGV sped up while braking'
        # brake stamps continue the command time base, seconds since the epoch as floats in
        # the governor: each stamp is known to 0.24 us (a ulp at 1.8e9 s)
        ulp = math.ulp(t[0])
        assert np.all(-np.diff(v) <= gov.stop_deceleration * (np.diff(t) + 2 * ulp) + 1e-12)
        decel = float(np.max(-np.diff(v) / np.diff(t)))
        rest = int(np.argmax(v == 0.0))
        assert v[rest] == 0.0
        t_rest = t[rest] - t[0]
        d_rest = math.hypot(brake[rest].position.x - brake[0].position.x,
                            brake[rest].position.y - brake[0].position.y)
        # at rest on the first tick after the closed-form stop time, at its distance (up
        # to the partial-jerk integration step at the end of the ramp-in)
        assert stop_time - 1e-9 <= t_rest <= stop_time + t[rest] - t[rest - 1] + 1e-9, (
            t_rest, stop_time)
        assert abs(d_rest - stop_distance) <= 2e-4, (d_rest, stop_distance)
        # the simulated AGV follows: it never runs away, and from its speed peak (it may lag
        # its setpoints on a loaded machine) its speed falls to rest
        t_brake = next(n for n, m in rec[f'/agv{i}/setpoint']
                       if stamp_ns(m.header.stamp) > ep['good_stamp']) * 1e-9
        odom = [(n * 1e-9 - t_brake, math.hypot(m.twist.twist.linear.x, m.twist.twist.linear.y))
                for n, m in rec[f'/agv{i}/odom']]
        speeds = np.array([s for _, s in odom])
        peak = int(np.argmax(speeds))
        rest_speed = 0.01  # m/s: the drivers' position loop may still creep at a few mm/s
        at_rest = peak + int(np.argmax(speeds[peak:] < rest_speed))
        # (the drivers' position feedback makes a lagging AGV catch up faster than its
        # setpoint; measured up to 1.5 x at load average 13 on 2 cores)
        assert speeds[peak] <= cfg.chain.agv_limits.max_speed, speeds[peak]
        assert speeds[-1] < rest_speed and speeds[at_rest] < rest_speed, speeds[-1]
        # (the simulated drivers lag their setpoints when starved of CPU: measured up to
        # 2.8 s after the closed-form stop at load average 10 on 2 cores)
        assert odom[at_rest][0] < stop_time + 5.0, (odom[peak][0], odom[at_rest][0])
        early = float(speeds[peak])
        report.append(f'agv{i}: stop {t_rest:.3f} s / {d_rest * 1e3:.1f} mm, max decel '
                      f'{decel:.4f}; odometry peak {early:.3f} m/s at {odom[peak][0]:+.2f} s, '
                      f'rest (<1 cm/s) at {odom[at_rest][0]:.2f} s, final '
                      f'{speeds[-1] * 1e3:.1f} mm/s; worst step '
                      f'{max(v for k, v in worst.items() if k != "presteer"):.2f}')
    print(f'\n{kind}: {code!r} (closed form {stop_time:.3f} s / {stop_distance * 1e3:.1f} mm, '
          f'episode {ep["time"]:.1f} s, attempt {ep["attempt"]}); ' + '; '.join(report))


if __name__ == '__main__':
    import subprocess
    sys.exit(subprocess.call([sys.executable, '-m', 'pytest', '-s', __file__]))
