"""System tests of the foundation: the generated agvpm_msgs types import from a fresh shell,
and every agvpm_msgs type crosses Fast DDS between two separate processes."""

from __future__ import annotations

import json
import os
import subprocess
import time

import pytest

from agvpm_testing import ROOT, Procs

pytestmark = pytest.mark.system

# A distinctive value per type, so that the receiver proves it got this message.
SAMPLES = {
    'agvpm_msgs/msg/PlatformCommand': {
        'header': {'frame_id': 'world'},
        'pose': {'position': {'x': 0.1, 'y': -0.2, 'z': 0.15}, 'orientation': {'w': 1.0}},
        'twist': {'angular': {'z': 0.25}}, 'accel': {'linear': {'x': 1.5}},
        'has_jerk': True, 'jerk': {'y': 3.0}},
    'agvpm_msgs/msg/AgvSetpoint': {
        'agv': 2, 'mode': 1, 'position': {'x': 0.19}, 'steer_angle': -1.25,
        'drive_rate': 12.5},
    'agvpm_msgs/msg/AgvTorque': {'agv': 3, 'drive_torque': 0.0123, 'steer_torque': -4.5e-7},
    'agvpm_msgs/msg/LegLoad': {
        'agv': 1, 'force': {'x': 1.0, 'y': -2.0, 'z': -2.6}, 'normal_force': 2.6,
        'friction_required': 0.88, 'leg_angle': 0.848},
    'agvpm_msgs/msg/MotionBaseStatus': {
        'state': 2, 'reason': 'leg 2 unreachable', 'code': 'unreachable',
        'commands_received': 7},
}


def _subset(expected: dict, got: dict) -> bool:
    for key, value in expected.items():
        if isinstance(value, dict):
            if not _subset(value, got[key]):
                return False
        elif got[key] != value:
            return False
    return True


def test_types_import_from_a_fresh_shell() -> None:
    script = (f'source {ROOT}/env.sh && python -c "import agvpm_msgs.msg as m; '
              'print(m.PlatformCommand.__name__, m.AgvSetpoint.MODE_STOP, '
              'm.MotionBaseStatus.REJECTED)"')
    env = {'PATH': '/usr/bin:/bin', 'HOME': os.environ.get('HOME', '/root')}
    out = subprocess.run(['bash', '-c', script], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ['PlatformCommand', '2', '2']


@pytest.mark.parametrize('type_name', sorted(SAMPLES))
def test_type_crosses_dds_between_two_processes(procs: Procs, type_name: str) -> None:
    topic = '/agvpm_test/' + type_name.rsplit('/', 1)[1].lower()
    echo = procs.python('agvpm_bringup.tools.echo', topic, '--type', type_name, '--count', '1',
                        '--json', '--timeout', '20', stdout=subprocess.PIPE,
                        stderr=subprocess.PIPE)
    procs.python('agvpm_bringup.tools.pub', topic, type_name, json.dumps(SAMPLES[type_name]),
                 '--rate', '20', '--count', '200')
    out, err = echo.communicate(timeout=30)
    assert echo.returncode == 0, err
    got = json.loads(out.splitlines()[0])
    assert _subset(SAMPLES[type_name], got), got


def test_pub_waits_for_the_controller_of_a_command(procs: Procs) -> None:
    """``agvpm pub`` of a /platform/command without a controller: it waits for it for
    --wait-subscribers, says so, and publishes to the subscriber there is; with
    ``--wait-nodes`` and no names it does not wait for it."""
    from test_bag_support import receiver_output, start_receiver
    values = json.dumps({'pose': {'position': {'z': 0.16}, 'orientation': {'w': 1.0}}})
    for extra, warned in (((), True), (('--wait-nodes',), False)):
        got = start_receiver(procs, '/platform/command', 'agvpm_msgs/msg/PlatformCommand', 1)
        t0 = time.monotonic()
        pub = procs.python('agvpm_bringup.tools.pub', '/platform/command',
                           'agvpm_msgs/msg/PlatformCommand', values, '--count', '1',
                           '--wait-subscribers', '3', *extra, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE)
        _, err = pub.communicate(timeout=60)
        assert pub.returncode == 0, err
        warning = ('warning: after 3 s, no /motion_base_controller subscribed: publishing '
                   'anyway')
        assert (warning in err) == warned, err
        assert time.monotonic() - t0 >= 3.0 or not warned
        assert len(receiver_output(got)) == 1


def test_pub_of_the_wrong_type_says_what_the_topic_carries(procs: Procs) -> None:
    """A subscriber of another type is never matched: the warning names the type the graph
    has for the topic instead of claiming there is no subscriber at all."""
    from test_bag_support import start_receiver
    start_receiver(procs, '/agvpm_test/typed', 'agvpm_msgs/msg/PlatformCommand', 1,
                   timeout=20.0)
    pub = procs.python('agvpm_bringup.tools.pub', '/agvpm_test/typed',
                       'geometry_msgs/msg/PoseStamped', '{}', '--count', '1',
                       '--wait-subscribers', '3', stdout=subprocess.PIPE,
                       stderr=subprocess.PIPE)
    _, err = pub.communicate(timeout=60)
    assert pub.returncode == 0, err
    assert ('/agvpm_test/typed has type agvpm_msgs/msg/PlatformCommand on the graph, not '
            'geometry_msgs/msg/PoseStamped') in err, err


def test_echo_prints_numeric_sequences_and_resolves_relative_names(procs: Procs) -> None:
    """JointState's position is an array.array in rclpy: --json used to fail on it; a topic
    given without its leading slash is the root namespace's, as ros2 topic resolves it."""
    echo = procs.python('agvpm_bringup.tools.echo', 'agvpm_test/joints', '--type',
                        'sensor_msgs/msg/JointState', '--count', '1', '--json', '--timeout',
                        '20', stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    procs.python('agvpm_bringup.tools.pub', '/agvpm_test/joints', 'sensor_msgs/msg/JointState',
                 json.dumps({'name': ['steer', 'drive'], 'position': [0.5, 1.5]}),
                 '--rate', '20', '--count', '100')
    out, err = echo.communicate(timeout=30)
    assert echo.returncode == 0, err
    got = json.loads(out.splitlines()[0])
    assert got['position'] == [0.5, 1.5] and got['name'] == ['steer', 'drive'], got
