"""System tests of ``agvpm record``: the real recorder process records real publisher processes;
the bag is then read with the independent readers (``rosbags.highlevel.AnyReader``, the
``mcap`` library's reader, and Foxglove's ``mcap-ros2-support`` decoder)."""

from __future__ import annotations

import json
import pathlib
import signal
import subprocess
import sys
import time

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.rosbag2.metadata import parse_qos
from test_bag_support import INDEXED_PUBLISHER, stop, typestore

from agvpm_bringup.tools.rosutil import message_class
from agvpm_testing import Procs

pytestmark = pytest.mark.system

N = 40  # messages per topic
RATE = 40.0  # Hz

# topic: (type, values published, path of a distinctive field, its value)
SAMPLES = {
    '/platform/command': ('agvpm_msgs/msg/PlatformCommand', {
        'header': {'frame_id': 'world'},
        'pose': {'position': {'x': 0.1, 'y': -0.2, 'z': 0.15}, 'orientation': {'w': 1.0}},
        'has_jerk': True, 'jerk': {'y': 3.0}}, ('jerk', 'y'), 3.0),
    '/platform/pose': ('geometry_msgs/msg/PoseStamped', {
        'header': {'frame_id': 'world'}, 'pose': {'position': {'z': 0.16},
                                                  'orientation': {'w': 1.0}}},
        ('pose', 'position', 'z'), 0.16),
    '/agv1/setpoint': ('agvpm_msgs/msg/AgvSetpoint', {
        'agv': 1, 'mode': 1, 'position': {'x': 0.19}, 'steer_angle': -1.25},
        ('steer_angle',), -1.25),
    '/agv2/torque': ('agvpm_msgs/msg/AgvTorque', {'agv': 2, 'drive_torque': 0.0123},
                     ('drive_torque',), 0.0123),
    '/agv3/leg_load': ('agvpm_msgs/msg/LegLoad', {
        'agv': 3, 'force': {'z': -2.6}, 'normal_force': 2.6}, ('force', 'z'), -2.6),
    '/platform/status': ('agvpm_msgs/msg/MotionBaseStatus', {
        'state': 2, 'reason': 'leg 2 unreachable', 'code': 'unreachable'},
        ('reason',), 'leg 2 unreachable'),
    '/agvpm_test/vector': ('geometry_msgs/msg/Vector3', {'x': 1.5, 'z': -7.0}, ('z',), -7.0),
}
QOS_KEYS = ['history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions']


def _nested(type_name: str, seen: set[str] | None = None) -> set[str]:
    """Nested types of an installed type from its rclpy class, as ``pkg/Name``."""
    seen = set() if seen is None else seen
    for field_type in message_class(type_name).get_fields_and_field_types().values():
        base = field_type
        if base.startswith('sequence<'):
            base = base[len('sequence<'):].split(',')[0].rstrip('>')
        base = base.split('[')[0]
        if '/' in base and base not in seen:
            seen.add(base)
            _nested(base, seen)
    return seen


def _start_recorder(procs: Procs, tmp_path: pathlib.Path, *args: str,
                    cwd: pathlib.Path | None = None) -> subprocess.Popen[str]:
    log = open(tmp_path / 'recorder.log', 'w')  # noqa: SIM115  (kept open for the process)
    return procs.start([sys.executable, '-m', 'agvpm_bringup.tools.record', *args],
                       stdout=log, stderr=subprocess.STDOUT, cwd=cwd)


def _log(tmp_path: pathlib.Path) -> str:
    return (tmp_path / 'recorder.log').read_text()


def _publish(procs: Procs, topic: str, type_name: str, values: dict[str, object],
             count: int = N, wait: float = 30.0) -> subprocess.Popen[str]:
    return procs.python('agvpm_bringup.tools.pub', topic, type_name, json.dumps(values),
                        '--rate', str(RATE), '--count', str(count), '--wait-subscribers',
                        str(wait), '--wait-nodes', stdout=subprocess.DEVNULL)


def _field(msg: object, path: tuple[str, ...]) -> object:
    for name in path:
        msg = getattr(msg, name)
    return msg


def test_recorded_bag_is_complete_for_rosbags_and_mcap(procs: Procs,
                                                       tmp_path: pathlib.Path) -> None:
    bag = tmp_path / 'bag'
    rec = _start_recorder(procs, tmp_path, '-o', str(bag), *SAMPLES)
    pubs = [_publish(procs, topic, t, values) for topic, (t, values, _, _) in SAMPLES.items()]
    for pub in pubs:
        assert pub.wait(timeout=90) == 0
    time.sleep(0.5)
    assert stop(rec) == 0, _log(tmp_path)
    assert sorted(p.name for p in bag.iterdir()) == ['bag_0.mcap', 'metadata.yaml']

    store = typestore()
    with AnyReader([bag], default_typestore=store) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
        seen = dict.fromkeys(SAMPLES, 0)
        for conn, log_time, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            _, _, path, value = SAMPLES[conn.topic]
            assert _field(msg, path) == value
            seen[conn.topic] += 1
            if hasattr(msg, 'header'):
                # stamped by the publisher just before publishing; received after that
                stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                assert 0 <= log_time - stamp < 2 * 10**9
    assert counts == dict.fromkeys(SAMPLES, N) and seen == counts
    assert types == {topic: t for topic, (t, *_rest) in SAMPLES.items()}

    with open(bag / 'bag_0.mcap', 'rb') as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        stats = summary.statistics
        assert stats.message_count == N * len(SAMPLES)
        assert {summary.channels[c].topic: n for c, n in stats.channel_message_counts.items()} \
            == dict.fromkeys(SAMPLES, N)
        assert stats.channel_count == len(SAMPLES) and stats.chunk_count >= 1
        assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            type_name = SAMPLES[channel.topic][0]
            assert channel.message_encoding == 'cdr'
            assert (schema.name, schema.encoding) == (type_name, 'ros2msg')
            text = schema.data.decode()
            sections = {line[5:] for line in text.splitlines() if line.startswith('MSG: ')}
            assert sections == _nested(type_name)
            qos = yaml.safe_load(channel.metadata['offered_qos_profiles'])
            assert isinstance(qos, list) and len(qos) == 1 and list(qos[0]) == QOS_KEYS
            assert (qos[0]['reliability'], qos[0]['durability']) == ('reliable', 'volatile')
            (parsed,) = parse_qos(channel.metadata['offered_qos_profiles'])
            assert parsed.reliability.name == 'RELIABLE'
            assert channel.metadata['topic_type_hash'] == store.hash_rihs01(type_name)
        for _schema, _channel, message in reader.iter_messages():
            assert message.log_time >= message.publish_time
        (meta,) = [m for m in reader.iter_metadata() if m.name == 'rosbag2']
        assert yaml.safe_load(meta.metadata['serialized_metadata'])['version'] == 9
    # Foxglove's own ros2msg parser and CDR decoder (mcap-ros2-support) reads every message
    with open(bag / 'bag_0.mcap', 'rb') as f:
        decoded = dict.fromkeys(SAMPLES, 0)
        for _s, channel, _m, msg in make_reader(
                f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            _, _, path, value = SAMPLES[channel.topic]
            assert _field(msg, path) == value
            decoded[channel.topic] += 1
    assert decoded == dict.fromkeys(SAMPLES, N)

    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['bag_0.mcap']
    assert {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count']} == dict.fromkeys(SAMPLES, N)


def test_default_topics_late_topics_and_default_directory(procs: Procs,
                                                          tmp_path: pathlib.Path) -> None:
    rec = _start_recorder(procs, tmp_path, cwd=tmp_path)
    t, values, *_ = SAMPLES['/platform/command']
    first = [_publish(procs, '/platform/command', t, values),
             _publish(procs, '/agvpm_test/not_suite', t, values, wait=2.0)]
    for pub in first:
        assert pub.wait(timeout=90) == 0
    # a suite topic that appears only now is found by the running recorder
    late = procs.python('agvpm_bringup.tools.pub', '/agv2/odom', 'nav_msgs/msg/Odometry',
                        '{"child_frame_id": "agv2"}', '--rate', str(RATE), '--count', str(N),
                        '--wait-subscribers', '30', stdout=subprocess.DEVNULL)
    assert late.wait(timeout=90) == 0
    time.sleep(0.5)
    assert stop(rec) == 0, _log(tmp_path)
    (bag,) = (tmp_path / 'runs').glob('*/bag')
    assert len(bag.parent.name) == len('20250101T000000Z') and bag.parent.name.endswith('Z')
    with AnyReader([bag], default_typestore=typestore()) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts == {'/platform/command': N, '/agv2/odom': N}


def test_split_by_size_loses_nothing_across_files(procs: Procs,
                                                  tmp_path: pathlib.Path) -> None:
    bag = tmp_path / 'split'
    count = 1500
    rec = _start_recorder(procs, tmp_path, '-o', str(bag), '--split-size', '0.01',
                          '/platform/command')
    pub = procs.start([sys.executable, '-c', INDEXED_PUBLISHER, '/platform/command', '500',
                       str(count)], stdout=subprocess.PIPE)
    out, _ = pub.communicate(timeout=90)
    assert pub.returncode == 0 and len(json.loads(out)) == count
    time.sleep(0.5)
    assert stop(rec) == 0, _log(tmp_path)
    files = sorted(bag.glob('*.mcap'), key=lambda p: int(p.stem.rsplit('_', 1)[1]))
    assert len(files) >= 3, [p.stat().st_size for p in files]
    assert [p.name for p in files] == [f'split_{i}.mcap' for i in range(len(files))]
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['relative_file_paths'] == [p.name for p in files]
    for path in files:
        with open(path, 'rb') as f:
            summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics is not None
    store = typestore()
    with AnyReader([bag], default_typestore=store) as reader:
        xs = [reader.deserialize(raw, c.msgtype).pose.position.x
              for c, _t, raw in reader.messages()]
    assert xs == [float(i) for i in range(count)]


def test_signals_during_the_stop_never_cut_the_bag(procs: Procs,
                                                  tmp_path: pathlib.Path) -> None:
    """A publisher that goes on (one a launcher does not stop) keeps the final drain busy; a
    second signal gives up waiting at once, and a hail of further ones, landing while the
    last chunk and metadata are written, cuts nothing: the bag is whole."""
    bag = tmp_path / 'hail'
    rec = _start_recorder(procs, tmp_path, '-o', str(bag), '/platform/command')
    t, values, *_ = SAMPLES['/platform/command']
    procs.python('agvpm_bringup.tools.pub', '/platform/command', t, json.dumps(values),
                 '--rate', '200', '--wait-subscribers', '30', '--wait-nodes',
                 stdout=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and 'recording /platform/command' not in _log(tmp_path):
        time.sleep(0.05)
    time.sleep(1.5 + 1.5)                # pub's settle time, then a chunk or two of messages
    rec.send_signal(signal.SIGINT)
    time.sleep(0.3)                      # in the final drain: the publisher goes on
    sent = time.monotonic()
    while rec.poll() is None and time.monotonic() - sent < 5.0:
        rec.send_signal(signal.SIGTERM)
        time.sleep(0.002)
    assert rec.wait(timeout=10) == 0, _log(tmp_path)
    assert time.monotonic() - sent < 2.0, 'the second signal did not end the wait'
    assert (bag / 'metadata.yaml').exists(), _log(tmp_path)
    assert 'Traceback' not in _log(tmp_path), _log(tmp_path)
    with AnyReader([bag], default_typestore=typestore()) as reader:
        (conn,) = reader.connections
        assert conn.msgcount > 100
        assert sum(1 for _ in reader.messages()) == conn.msgcount


def test_sigterm_also_finishes_the_bag(procs: Procs, tmp_path: pathlib.Path) -> None:
    bag = tmp_path / 'term'
    rec = _start_recorder(procs, tmp_path, '-o', str(bag), '/platform/command')
    t, values, *_ = SAMPLES['/platform/command']
    assert _publish(procs, '/platform/command', t, values).wait(timeout=90) == 0
    time.sleep(0.5)
    assert stop(rec, signal.SIGTERM) == 0, _log(tmp_path)
    with AnyReader([bag], default_typestore=typestore()) as reader:
        assert [c.msgcount for c in reader.connections] == [N]
