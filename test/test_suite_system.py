"""System test of the node suite: the launcher starts the real processes (controller, three
AGV drivers, observer), the maneuver publisher plays the paper's maneuver 1, and a probe in
the test process checks every published setpoint, torque and leg load against the library
chain for the same commands, the final AGV positions against the inverse kinematics, and the
realised platform pose against the command."""

from __future__ import annotations

import math
import os
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np
import pytest

from agvpm_testing import CpuSteal, Procs, RosProbe, stamp_ns

pytestmark = pytest.mark.system

AGVS = (1, 2, 3)


def _topics() -> dict[str, type]:
    from agvpm_msgs.msg import (AgvSetpoint, AgvTorque, LegLoad, MotionBaseStatus,
                                PlatformCommand, TrackingError)
    from nav_msgs.msg import Odometry
    topics: dict[str, type] = {'/platform/command': PlatformCommand,
                               '/platform/status': MotionBaseStatus,
                               '/platform/tracking_error': TrackingError}
    for i in AGVS:
        topics[f'/agv{i}/setpoint'] = AgvSetpoint
        topics[f'/agv{i}/torque'] = AgvTorque
        topics[f'/agv{i}/leg_load'] = LegLoad
        topics[f'/agv{i}/odom'] = Odometry
    return topics


def _params(chain: str) -> pathlib.Path:
    """The default parameters with a 2 s command timeout and a 3 s driver setpoint timeout
    (longer, as by default, so that the controller's soft stop at the end comes first): this
    test compares every output with the library, and a process starved of CPU by other work
    on the machine must not turn that into a soft stop or a watchdog stop (both have tests
    of their own). ``chain``: 'compiled' (the default) or 'float' (compiled_chain false)."""
    from agvpm_bringup.config import default_params_file
    text = default_params_file().read_text()
    assert text.count('command_timeout: 0.25') == 1
    assert text.count('setpoint_timeout: 0.5 ') == 1
    assert text.count('compiled_chain: true ') == 1
    path = pathlib.Path(tempfile.mkdtemp(prefix='agvpm_suite_')) / 'params.yaml'
    path.write_text(text.replace('command_timeout: 0.25', 'command_timeout: 2.0')
                    .replace('setpoint_timeout: 0.5 ', 'setpoint_timeout: 3.0 ')
                    .replace('compiled_chain: true ',
                             f'compiled_chain: {str(chain == "compiled").lower()} '))
    return path


PARAMS = None
CHAIN = ''


@pytest.fixture(params=['compiled', 'float'])
def suite(procs: Procs, request):  # type: ignore[no-untyped-def]
    global PARAMS, CHAIN
    CHAIN = request.param
    PARAMS = _params(CHAIN)
    launch = procs.python('agvpm_bringup.tools.launch', '--no-record', '--color', 'never',
                          '--params', str(PARAMS))
    probe = RosProbe(_topics())
    try:
        yield launch, probe
    finally:
        probe.close()


# On the shared virtual machine the hypervisor takes 30-50 % of the CPU while the suite is
# busy (agvpm_testing.CpuSteal) and a process then waits up to about a second for a core;
# when that stalls the maneuver publisher itself for seconds, the command stream is no longer
# the maneuver: two reruns.
@pytest.mark.flaky(reruns=2, reruns_delay=2)
def test_maneuver_through_the_running_suite(suite, procs: Procs) -> None:  # type: ignore[no-untyped-def]
    from agvpm_bringup.config import SuiteConfig, default_params_file
    from agvpm_bringup.conversions import command_motion, quat
    from agvpm_msgs.msg import AgvSetpoint
    from agvpm_kinematics import platform_ik
    from agvpm_kinematics.rotation import normalize_quat

    launch, probe = suite
    steal = CpuSteal()
    # every output topic matched with the probe before the first command (the maneuver
    # itself waits only for the drivers and the controller)
    outputs = [t for t in _topics() if t != '/platform/command']
    assert probe.wait_matched(outputs, 60.0), (
        [t for t in outputs if probe.subscriptions[t].get_publisher_count() == 0],
        procs.log(launch))
    # before the first command the status says so, at least once a second
    assert probe.wait_for(lambda: any(m.reason == 'waiting for the first command'  # type: ignore[attr-defined]
                                      for m in probe.get('/platform/status')), 5.0)
    maneuver = procs.python('agvpm_bringup.nodes.maneuver', '--ros-args', '--params-file',
                            str(PARAMS), '-p', 'maneuver:=paper1',
                            '-p', 'rate_hz:=100.0', '-p', 'wait_for_subscribers:=30.0',
                            # the probe is the only subscriber of tracking_error: wait for it
                            '-p', 'wait_for_topics:=[/agv1/setpoint, /agv2/setpoint, '
                            '/agv3/setpoint, /platform/tracking_error]')
    maneuver.wait(timeout=60)
    assert maneuver.returncode == 0, procs.log(maneuver)
    assert launch.poll() is None, 'the suite died during the maneuver:\n' + procs.log(launch)
    n_cmd = 401
    done = probe.wait_for(
        lambda: all(probe.count(f'/agv{i}/leg_load') >= n_cmd for i in AGVS), 10.0)
    assert done, ({i: probe.count(f'/agv{i}/leg_load') for i in AGVS}, procs.log(launch))
    time.sleep(1.5)  # let the simulated AGVs settle on the last setpoint
    if os.environ.get('AGVPM_DEBUG_DUMP'):
        import pickle
        from agvpm_bringup.tools.rosutil import message_to_dict
        with open(os.environ['AGVPM_DEBUG_DUMP'], 'wb') as fh:
            pickle.dump({'log': procs.log(launch),
                         **{t: [(r, message_to_dict(m)) for r, m in probe.messages[t]]
                            for t in probe.messages}}, fh)

    commands = probe.get('/platform/command')
    assert len(commands) == n_cmd
    # the controller ran the chain the parameter asked for (both give the library's
    # results: compared below with the float stepper)
    assert f'chain {CHAIN}' in procs.log(launch), procs.log(launch)
    statuses = probe.get('/platform/status')
    codes = [s.code for s in statuses]
    changes = [c for j, c in enumerate(codes) if j == 0 or c != codes[j - 1]]
    # the only status change expected: the command timeout after the maneuver's end
    assert changes in (['', 'command_timeout'], ['']), changes

    # the library chain for the same commands, seeded like the controller (no driver had
    # reported a heading before the first command: initial_heading_deg = 0), on floats
    config = SuiteConfig.from_yaml(default_params_file())
    assert not config.compiled_chain
    stepper = config.chain_stepper(np.zeros(3))
    expected = {}
    for msg in commands:
        m = command_motion(msg, normalize_quat(quat(msg.pose.orientation)))
        res = stepper.step(m.t, m.q, m.R, m.v, m.w, m.a, m.alpha, m.jerk, m.angular_jerk)
        expected[stamp_ns(msg.header.stamp)] = res

    worst = 0.0
    for k, i in enumerate(AGVS):
        setpoints = [s for s in probe.get(f'/agv{i}/setpoint')
                     if s.mode == AgvSetpoint.MODE_TRACK]
        torques = {stamp_ns(t.header.stamp): t for t in probe.get(f'/agv{i}/torque')}
        loads = {stamp_ns(t.header.stamp): t for t in probe.get(f'/agv{i}/leg_load')}
        got_stamps = {stamp_ns(s.header.stamp) for s in setpoints}
        missing = [j for j, c in enumerate(commands) if stamp_ns(c.header.stamp) not in got_stamps]
        assert len(setpoints) == n_cmd, (f'agv{i}: {len(setpoints)} tracking setpoints; '
                                         f'commands without one: {missing}')
        for sp in setpoints:
            stamp = stamp_ns(sp.header.stamp)
            res = expected[stamp]  # KeyError: a setpoint stamped with no command's stamp
            got = np.array([sp.position.x, sp.position.y, sp.velocity.x, sp.velocity.y,
                            sp.acceleration.x, sp.acceleration.y, sp.steer_angle,
                            sp.steer_rate, sp.steer_acceleration, sp.drive_rate,
                            sp.drive_acceleration, torques[stamp].drive_torque,
                            torques[stamp].steer_torque, loads[stamp].force.x,
                            loads[stamp].force.y, loads[stamp].force.z,
                            loads[stamp].friction_required])
            want = np.array([*res.ik.b[k, :2], *res.ik.b_dot[k, :2], *res.ik.b_ddot[k, :2],
                             res.motion.steer_angle[k], res.motion.steer_rate[k],
                             res.motion.steer_acceleration[k], res.motion.drive_rate[k],
                             res.motion.drive_acceleration[k], res.torques.drive_torque[k],
                             res.torques.steer_torque[k], *res.forces.force_on_agv[k],
                             res.forces.mu[k]])
            assert np.all(np.isfinite(got))
            err = np.max(np.abs(got - want) / np.maximum(1.0, np.abs(want)))
            worst = max(worst, float(err))
    print(f'worst relative difference published vs library: {worst:.3g}')
    assert worst < 1e-12

    # the simulated AGVs end where the inverse kinematics puts them for the final pose
    last = commands[-1]
    m = command_motion(last, normalize_quat(quat(last.pose.orientation)))
    b_final = platform_ik(config.chain.mechanism, m.q, m.R).b
    end_err = []
    for k, i in enumerate(AGVS):
        odom = probe.get(f'/agv{i}/odom')[-1]
        end_err.append(math.hypot(odom.pose.pose.position.x - b_final[k, 0],
                                  odom.pose.pose.position.y - b_final[k, 1]))
    print('final AGV position errors [mm]:', ', '.join(f'{e * 1e3:.3f}' for e in end_err))
    # A driver process that waited for the CPU publishes no odometry meanwhile (and runs
    # its position loop late): the realised pose is then that old, and the AGV may end
    # with a cross-track error that it does not correct at rest (see agv_driver).
    t0 = stamp_ns(commands[0].header.stamp)
    stall = max(_largest_stamp_gap(probe.get(f'/agv{i}/odom'), t0, stamp_ns(last.header.stamp))
                for i in AGVS)
    print(f'CPU steal during the test {steal.fraction():.0%}; largest pause of the drivers\' '
          f'odometry (as stamped) during the maneuver {stall * 1e3:.0f} ms')
    assert max(end_err) < (2e-3 if stall < 0.1 else 5e-3)

    # the realised platform pose tracks the command
    errors = [e for e in probe.get('/platform/tracking_error') if e.converged]
    assert len(errors) > 50
    pos = np.array([e.position_error_norm for e in errors])
    rot = np.array([e.rotation_error_norm for e in errors])
    print(f'tracking error: position max {pos.max() * 1e3:.2f} mm, median '
          f'{np.median(pos) * 1e3:.2f} mm; rotation max {math.degrees(rot.max()):.3f} deg')
    worst_at = sorted(zip(pos, [(stamp_ns(e.header.stamp) - t0) * 1e-9 for e in errors],
                          strict=True))[-5:]
    print('largest position errors [mm] at command time [s]:',
          ', '.join(f'{p * 1e3:.1f}@{s:.2f}' for p, s in worst_at))
    # The peak error is latency times speed (up to 1 m/s here): about 15 mm on a quiet
    # machine, more when other work delays the processes; the median and the settled error
    # do not depend on the load. A driver process that waited for the CPU publishes no
    # odometry meanwhile, and the realised pose is that old: the peak is then stall times
    # speed, reported but not bounded here.
    assert np.median(pos) < 5e-3
    if stall < 0.1:
        assert pos.max() < 0.3
    assert pos[-10:].max() < (3e-3 if stall < 0.1 else 6e-3)


def _largest_stamp_gap(msgs: list[object], start_ns: int, end_ns: int) -> float:
    """Largest step [s] between the header stamps of ``msgs`` within [start, end]."""
    stamps = sorted(s for s in (stamp_ns(m.header.stamp) for m in msgs)  # type: ignore[attr-defined]
                    if start_ns <= s <= end_ns)
    return float(np.max(np.diff([start_ns, *stamps, end_ns]))) * 1e-9


if __name__ == '__main__':
    sys.exit(subprocess.call([sys.executable, '-m', 'pytest', '-s', __file__]))


def test_a_second_controller_on_the_domain_says_so(procs: Procs) -> None:
    """Two suites on one ROS domain drive the same AGVs twice: a controller that finds
    another of its name on the graph logs an error (it does not refuse: a controller killed
    a moment ago stays on the graph for its 20 s DDS lease, and its restart must run)."""
    from agvpm_bringup.config import default_params_file
    args = ('agvpm_bringup.nodes.controller', '--ros-args', '--params-file',
            str(default_params_file()))
    first = procs.python(*args)
    second = procs.python(*args)
    deadline = time.monotonic() + 60.0
    wanted = 'other /motion_base_controller on ROS domain'
    while time.monotonic() < deadline and not all(
            wanted in procs.log(p) for p in (first, second)):
        time.sleep(0.2)
    for p in (first, second):
        assert wanted in procs.log(p) and p.poll() is None, procs.log(p)


def test_controller_without_numba_says_so_and_runs_on_floats(procs: Procs) -> None:
    from agvpm_bringup.config import default_params_file
    env = dict(os.environ, AGVPM_JIT='0')   # as if numba were missing
    ctl = procs.python('agvpm_bringup.nodes.controller', '--ros-args', '--params-file',
                       str(default_params_file()), env=env)
    deadline = time.monotonic() + 30.0
    while 'waiting for /platform/command' not in procs.log(ctl) and ctl.poll() is None \
            and time.monotonic() < deadline:
        time.sleep(0.1)
    log = procs.log(ctl)
    assert ctl.poll() is None, log
    assert 'compiled chain unavailable' in log and 'chain float' in log, log
