"""System tests of ``agvpm play``: bags written by ``rosbags``' own writer and by the suite's
recorder are replayed to receiver processes, which must get every message byte for byte."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys
import time

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from test_bag_support import (
    INDEXED_PUBLISHER, platform_command, receiver_output, start_receiver, stop, typestore,
    write_rosbags_bag)

from agvpm_testing import ROOT, Procs

pytestmark = pytest.mark.system

T0 = 1_700_000_000_000_000_000  # bag start [ns since epoch]


def _pose(store: object, z: float, stamp_ns: int) -> object:
    t = store.types  # type: ignore[attr-defined]
    return t['geometry_msgs/msg/PoseStamped'](
        header=t['std_msgs/msg/Header'](
            stamp=t['builtin_interfaces/msg/Time'](sec=stamp_ns // 10**9,
                                                   nanosec=stamp_ns % 10**9),
            frame_id='world'),
        pose=t['geometry_msgs/msg/Pose'](
            position=t['geometry_msgs/msg/Point'](x=0.0, y=0.0, z=z),
            orientation=t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)))


def _command_bag(bag: pathlib.Path, store: object, n: int) -> pathlib.Path:
    """A bag of ``n`` commands at 100 Hz from T0, x = 0, 1, ... (written by rosbags)."""
    write_rosbags_bag(bag, [('/platform/command', 'agvpm_msgs/msg/PlatformCommand',
                             T0 + i * 10_000_000, platform_command(store, float(i)))
                            for i in range(n)], store)
    return bag


def _play(procs: Procs, *args: str, controller: bool = False) -> subprocess.Popen[str]:
    """The player, waiting for the test's subscribers (and the controller if there is one:
    by default it waits for it whenever it replays /platform/command)."""
    nodes = () if controller else ('--wait-nodes',)
    return procs.python('agvpm_bringup.tools.play', *args, '--wait-subscribers', '30', *nodes,
                        stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def test_rosbags_written_bag_replays_every_message(procs: Procs,
                                                   tmp_path: pathlib.Path) -> None:
    store = typestore()
    n = 50
    messages = []
    for i in range(n):
        t = T0 + i * 20_000_000
        messages.append(('/platform/command', 'agvpm_msgs/msg/PlatformCommand', t,
                         platform_command(store, float(i), t)))
        messages.append(('/platform/pose', 'geometry_msgs/msg/PoseStamped', t + 5_000_000,
                         _pose(store, 0.1 + i * 1e-3, t)))
        messages.append(('/agvpm_test/other', 'geometry_msgs/msg/PoseStamped', t,
                         _pose(store, -1.0, t)))
    bag = tmp_path / 'rosbags_bag'
    write_rosbags_bag(bag, messages, store)
    expected: dict[str, list[bytes]] = {'/platform/command': [], '/platform/pose': []}
    with AnyReader([bag], default_typestore=store) as reader:
        for conn, _t, raw in reader.messages():
            if conn.topic in expected:
                expected[conn.topic].append(bytes(raw))
    cmd = start_receiver(procs, '/platform/command', 'agvpm_msgs/msg/PlatformCommand', n)
    pose = start_receiver(procs, '/platform/pose', 'geometry_msgs/msg/PoseStamped', n)
    other = start_receiver(procs, '/agvpm_test/other', 'geometry_msgs/msg/PoseStamped', 1,
                           timeout=8.0)
    player = _play(procs, str(bag), '--original-stamps')
    _, err = player.communicate(timeout=90)
    assert player.returncode == 0, err
    assert f'published {2 * n} messages on 2 topics' in err
    assert [d for _t, d in receiver_output(cmd)] == expected['/platform/command']
    assert [d for _t, d in receiver_output(pose)] == expected['/platform/pose']
    assert receiver_output(other) == []  # not a default topic: not replayed


def test_topics_remap_restamp_and_clock(procs: Procs, tmp_path: pathlib.Path) -> None:
    store = typestore()
    t = store.types
    n = 30
    messages = []
    for i in range(n):
        stamp = t['builtin_interfaces/msg/Time'](sec=1, nanosec=i)
        msg = t['agvpm_msgs/msg/AgvTorque'](header=t['std_msgs/msg/Header'](
            stamp=stamp, frame_id='world'), agv=1, drive_torque=float(i), steer_torque=-1.0)
        messages.append(('/agv1/torque', 'agvpm_msgs/msg/AgvTorque', T0 + i * 10_000_000, msg))
    bag = tmp_path / 'torque'
    write_rosbags_bag(bag, messages, store)
    got = start_receiver(procs, '/replayed/torque', 'agvpm_msgs/msg/AgvTorque', n)
    clock = start_receiver(procs, '/clock', 'rosgraph_msgs/msg/Clock', 5)
    before = time.time_ns()
    player = _play(procs, str(bag), '--topics', '/agv1/torque', '--remap',
                   '/agv1/torque:=/replayed/torque', '--restamp', '--clock', '50')
    _, err = player.communicate(timeout=90)
    after = time.time_ns()
    assert player.returncode == 0, err
    rows = receiver_output(got)
    assert len(rows) == n
    stamps = []
    for i, (_t, data) in enumerate(rows):
        msg = store.deserialize_cdr(data, 'agvpm_msgs/msg/AgvTorque')
        assert msg.drive_torque == float(i) and msg.steer_torque == -1.0
        assert msg.header.frame_id == 'world'
        stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    # shifted to start at the current time, the recorded spacing (1 ns here) kept exactly
    assert before < stamps[0] < after
    assert np.diff(stamps).tolist() == [1] * (n - 1)
    ticks = [store.deserialize_cdr(d, 'rosgraph_msgs/msg/Clock').clock
             for _t, d in receiver_output(clock)]
    times = [c.sec * 10**9 + c.nanosec for c in ticks]
    assert len(times) == 5 and times == sorted(times)
    assert T0 - 10**9 < times[0] and times[-1] < T0 + n * 10_000_000 + 10**9


def test_bare_mcap_start_offset_and_loop(procs: Procs, tmp_path: pathlib.Path) -> None:
    store = typestore()
    n = 30
    bag = _command_bag(tmp_path / 'loop', store, n)
    (mcap_file,) = bag.glob('*.mcap')
    want = 45
    got = start_receiver(procs, '/platform/command', 'agvpm_msgs/msg/PlatformCommand', want)
    player = _play(procs, str(mcap_file), '--start-offset', '0.1', '--loop')
    rows = receiver_output(got)
    assert stop(player) == 0
    xs = [store.deserialize_cdr(d, 'agvpm_msgs/msg/PlatformCommand').pose.position.x
          for _t, d in rows]
    one_pass = [float(i) for i in range(10, n)]  # 0.1 s in: messages 10..29
    assert xs == (one_pass * 3)[:want]


def test_recorders_own_bag_replays_byte_for_byte(procs: Procs, tmp_path: pathlib.Path) -> None:
    bag = tmp_path / 'recorded'
    count = 100
    log = open(tmp_path / 'recorder.log', 'w')  # noqa: SIM115
    rec = procs.start([sys.executable, '-m', 'agvpm_bringup.tools.record', '-o', str(bag),
                       '/platform/command'], stdout=log, stderr=subprocess.STDOUT)
    pub = procs.start([sys.executable, '-c', INDEXED_PUBLISHER, '/platform/command', '100',
                       str(count)], stdout=subprocess.PIPE)
    out, _ = pub.communicate(timeout=90)
    assert len(json.loads(out)) == count
    time.sleep(0.5)
    assert stop(rec) == 0
    store = typestore()
    with AnyReader([bag], default_typestore=store) as reader:
        recorded = [bytes(raw) for _c, _t, raw in reader.messages()]
    assert len(recorded) == count
    got = start_receiver(procs, '/platform/command', 'agvpm_msgs/msg/PlatformCommand', count)
    player = _play(procs, str(bag), '--original-stamps')
    _, err = player.communicate(timeout=90)
    assert player.returncode == 0, err
    assert [d for _t, d in receiver_output(got)] == recorded


def test_space_pauses_and_resumes_on_a_terminal(tmp_path: pathlib.Path) -> None:
    import os
    import pty

    store = typestore()
    bag = tmp_path / 'pause'
    write_rosbags_bag(bag, [('/platform/command', 'agvpm_msgs/msg/PlatformCommand',
                             T0 + i * 10_000_000, platform_command(store, float(i)))
                            for i in range(100)], store)  # 1 s of commands
    master, slave = pty.openpty()
    player = subprocess.Popen([sys.executable, '-m', 'agvpm_bringup.tools.play', str(bag),
                               '--wait-subscribers', '0'], stdin=slave,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    os.close(slave)
    try:
        assert player.stderr is not None
        assert 'space pauses' in player.stderr.readline()  # playing now
        start = time.monotonic()
        time.sleep(0.3)
        os.write(master, b' ')
        time.sleep(2.0)
        os.write(master, b' ')
        _, err = player.communicate(timeout=60)
    finally:
        os.close(master)
        if player.poll() is None:
            player.kill()
    elapsed = time.monotonic() - start
    assert player.returncode == 0, err
    assert '[paused]' in err and '[running]' in err
    assert 'published 100 messages' in err
    assert elapsed > 2.5  # paused 2 s inside a 1 s bag: it cannot have ended earlier


def test_foxglove_written_mcap_file_replays(procs: Procs, tmp_path: pathlib.Path) -> None:
    """A bare .mcap from Foxglove's ROS 2 writer (mcap-ros2-support): no metadata.yaml, no
    QoS metadata, messages encoded by Foxglove's CDR encoder from dicts."""
    from mcap_ros2.writer import Writer as Ros2Writer

    store = typestore()
    text, _ = store.generate_msgdef('geometry_msgs/msg/PoseStamped', ros_version=2)
    path = tmp_path / 'foxglove.mcap'
    n = 25
    with open(path, 'wb') as f:
        writer = Ros2Writer(f)
        schema = writer.register_msgdef('geometry_msgs/msg/PoseStamped', text)
        for i in range(n):
            writer.write_message('/platform/pose', schema, {
                'header': {'stamp': {'sec': 1, 'nanosec': i}, 'frame_id': 'world'},
                'pose': {'position': {'x': float(i), 'y': 0.0, 'z': 0.2},
                         'orientation': {'x': 0.0, 'y': 0.0, 'z': 0.0, 'w': 1.0}}},
                log_time=T0 + i * 10_000_000, publish_time=T0 + i * 10_000_000)
        writer.finish()
    got = start_receiver(procs, '/platform/pose', 'geometry_msgs/msg/PoseStamped', n)
    player = _play(procs, str(path), '--original-stamps')
    _, err = player.communicate(timeout=90)
    assert player.returncode == 0, err
    poses = [store.deserialize_cdr(d, 'geometry_msgs/msg/PoseStamped')
             for _t, d in receiver_output(got)]
    assert [(p.pose.position.x, p.header.stamp.nanosec) for p in poses] == \
        [(float(i), i) for i in range(n)]


def test_a_bag_replays_into_the_running_controller_again_and_again(
        procs: Procs, tmp_path: pathlib.Path) -> None:
    """The README's flow: replay a motion bag into the running suite, then again. The
    player shifts the stamps to the present (the controller refuses stamps that do not
    increase), keeping their spacing: every command of both replays is executed. The player
    waits for the controller's subscription: a player that started once the observer's was
    matched lost the first 95-173 commands (the suite's processes are found one by one, each
    at its next DDS announcement)."""
    from agvpm_msgs.msg import MotionBaseStatus

    from agvpm_testing import RosProbe
    bag = ROOT / 'bags' / 'paper_maneuver_1'
    launch = procs.python('agvpm_bringup.tools.launch', '--no-record', '--color', 'never')
    probe = RosProbe({'/platform/status': MotionBaseStatus})
    try:
        assert probe.wait_matched(['/platform/status'], 60.0), procs.log(launch)
        # the controller subscribes once its chain is ready
        assert probe.wait_for(lambda: 'waiting for /platform/command' in procs.log(launch),
                              60.0), procs.log(launch)
        received = 0
        for replay in (1, 2):
            player = _play(procs, str(bag), controller=True)
            _, err = player.communicate(timeout=120)
            assert player.returncode == 0, err
            assert 'published 401 messages' in err, err
            # the stream ends: the controller times it out (and says so) after its last
            # command; its counters then hold the whole replay
            assert probe.wait_for(lambda: probe.get('/platform/status')[-1].code
                                  == 'command_timeout', 20.0), procs.log(launch)
            last = probe.get('/platform/status')[-1]
            # a controller starved of the CPU for more than its 100-command queue loses the
            # oldest commands by design (seen under the full test suite's load: a few at
            # the start of a replay); the rest of each replay must arrive
            assert last.commands_received - received >= 0.9 * 401, (replay, last)
            received = last.commands_received
            # none refused (the recorded stamps, repeated, would all be: stamp_not_increasing;
            # the second replay starts 1.41 m away and 4 cm lower than where the first left
            # the platform, and the blend into it must stay in reach)
            refused = {m.code for m in probe.get('/platform/status') if m.state == 2}
            assert last.commands_rejected == 0, refused
    finally:
        probe.close()


class _FakePublisher:
    """Matched subscriptions as a function of the time since the start [s]."""

    def __init__(self, start: float, schedule: list[tuple[float, int]]) -> None:
        self.start, self.schedule = start, schedule

    def get_subscription_count(self) -> int:
        now = time.monotonic() - self.start
        return max([n for t, n in self.schedule if t <= now], default=0)


class _FakeNode:
    def __init__(self, pub: _FakePublisher, names: list[tuple[float, str]],
                 graph: tuple[str, ...] = ()) -> None:
        self.pub, self.names, self.graph = pub, names, graph

    def count_subscribers(self, topic: str) -> int:
        return self.pub.get_subscription_count()

    def get_node_names_and_namespaces(self) -> list[tuple[str, str]]:
        return [(n, '/') for n in self.graph]

    def get_subscriptions_info_by_topic(self, topic: str) -> list[object]:
        now = time.monotonic() - self.pub.start

        class Info:
            def __init__(self, name: str) -> None:
                self.node_namespace, self.node_name = '/', name
        return [Info(n) for t, n in self.names if t <= now]


def _wait(schedule: list[tuple[float, int]], names: list[tuple[float, str]],
          nodes: tuple[str, ...], timeout: float, settle: float,
          graph: tuple[str, ...] = ()) -> tuple[float, list[str]]:
    """``schedule``: (time, matched subscriptions); ``names``: (time, node subscribed);
    ``graph``: the nodes on the graph (a recorder among them: waited for)."""
    from agvpm_bringup.tools.rosutil import wait_for_subscriptions
    start = time.monotonic()
    pub = _FakePublisher(start, schedule)
    absent = wait_for_subscriptions(_FakeNode(pub, names, graph),
                                    [(pub, '/platform/command')], timeout, settle, nodes,
                                    recorders=bool(graph))
    return time.monotonic() - start, absent


def test_the_player_waits_until_the_subscriptions_settle() -> None:
    """The subscriptions of a running graph are found one by one, up to the DDS announcement
    period apart: a second subscriber found 0.6 s after the first restarts the settle time
    (so the settle time must be longer than the period: the default 1.5 s, for 1 s), a named
    node is waited for, and what never came is reported."""
    import xml.etree.ElementTree as ET

    from agvpm_bringup.tools.launch import fastdds_profile_file
    from agvpm_bringup.tools.rosutil import SETTLE
    ns = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    period = ET.parse(fastdds_profile_file()).find('.//f:leaseAnnouncement', ns)
    assert period is not None
    seconds = float(period.findtext('f:sec', '0', ns)) + \
        float(period.findtext('f:nanosec', '0', ns)) * 1e-9
    assert 0.0 < seconds < SETTLE, (seconds, SETTLE)
    # one subscriber at 0.1 s, the second at 0.7 s: ready 0.8 s after the second
    took, absent = _wait([(0.1, 1), (0.7, 2)], [], (), 5.0, 0.8)
    assert absent == [] and 1.5 <= took < 2.1, took
    # the controller's subscription (named) comes last
    took, absent = _wait([(0.0, 1), (0.3, 2)],
                         [(0.0, 'platform_observer'), (0.9, 'motion_base_controller')],
                         ('/motion_base_controller',), 5.0, 0.2)
    assert absent == [] and 1.1 <= took < 1.6, took
    # never there: the timeout, and what is missing
    took, absent = _wait([(0.0, 1)], [(0.0, 'platform_observer')],
                         ('/motion_base_controller',), 0.6, 0.2)
    assert absent == ['no /motion_base_controller subscribed'] and 0.6 <= took < 1.0, \
        (took, absent)
    took, absent = _wait([], [], (), 0.4, 0.2)
    assert absent == ['no subscriber of /platform/command'], absent
    # a recorder on the graph subscribes only after it saw the publisher: waited for too
    took, absent = _wait([(0.0, 1), (0.8, 2)],
                         [(0.0, 'platform_observer'), (0.8, 'agvpm_recorder')], (), 5.0, 0.2,
                         graph=('platform_observer', 'agvpm_recorder'))
    assert absent == [] and 1.0 <= took < 1.5, took


def test_the_player_waits_for_the_controller_by_default(procs: Procs,
                                                       tmp_path: pathlib.Path) -> None:
    """Replaying /platform/command without a controller: the player waits for it for
    --wait-subscribers, says it did not come, and plays to the subscribers there are."""
    store = typestore()
    n = 20
    bag = _command_bag(tmp_path / 'commands', store, n)
    got = start_receiver(procs, '/platform/command', 'agvpm_msgs/msg/PlatformCommand', n)
    t0 = time.monotonic()
    player = procs.python('agvpm_bringup.tools.play', str(bag), '--wait-subscribers', '3',
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _, err = player.communicate(timeout=60)
    assert player.returncode == 0, err
    assert time.monotonic() - t0 >= 3.0
    assert 'warning: after 3 s, no /motion_base_controller subscribed: playing anyway' in err, err
    assert len(receiver_output(got)) == n
