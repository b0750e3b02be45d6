"""Unit tests of the bag layer (agvpm_bringup.tools.bagio), checked against independent
readers and writers: ``rosbags`` (type store, RIHS01 hashes, CDR serializer, AnyReader,
QoS parser) and the ``mcap`` library's reader; rclpy only for the installed type classes."""

from __future__ import annotations

import pathlib
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.writer import Writer
from rosbags.highlevel import AnyReader
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from agvpm_bringup.tools.bagio import BagError, msgdef, qos
from agvpm_bringup.tools.bagio.metadata import TopicMeta
from agvpm_bringup.tools.bagio.reader import Bag
from agvpm_bringup.tools.bagio.recover import recover
from agvpm_bringup.tools.bagio.writer import BagWriter
from agvpm_bringup.tools.rosutil import message_class

MSG_DIR = pathlib.Path(__file__).resolve().parents[2] / 'agvpm_msgs' / 'msg'
TYPES = ['agvpm_msgs/msg/PlatformCommand', 'agvpm_msgs/msg/AgvSetpoint',
         'agvpm_msgs/msg/AgvTorque', 'agvpm_msgs/msg/LegLoad', 'agvpm_msgs/msg/MotionBaseStatus',
         'geometry_msgs/msg/PoseStamped', 'diagnostic_msgs/msg/DiagnosticArray',
         'visualization_msgs/msg/MarkerArray', 'nav_msgs/msg/Odometry',
         'sensor_msgs/msg/JointState', 'rosgraph_msgs/msg/Clock']


def _store():
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in sorted(MSG_DIR.glob('*.msg')):
        types.update(get_types_from_msg(path.read_text(), f'agvpm_msgs/msg/{path.stem}'))
    store.register(types)
    return store


def _nested(type_name: str, seen: set[str] | None = None) -> set[str]:
    """Nested message types of an installed type, from the rclpy classes (not the .msg)."""
    seen = set() if seen is None else seen
    for field_type in message_class(type_name).get_fields_and_field_types().values():
        base = field_type.split('<')[0]
        if base.startswith('sequence'):
            base = field_type[len('sequence<'):].split(',')[0].rstrip('>')
        base = base.split('[')[0]
        if '/' in base and base not in seen:
            seen.add(base)
            _nested(base.replace('/', '/msg/', 1) if base.count('/') == 1 else base, seen)
    return seen


def _topic(name: str, type_name: str) -> TopicMeta:
    return TopicMeta(name, type_name, msgdef.full_definition(type_name), [qos.profile()],
                     msgdef.type_hash(type_name))


@pytest.mark.parametrize('type_name', TYPES)
def test_full_definition_has_every_nested_type_and_hashes_like_rosidl(type_name: str) -> None:
    text = msgdef.full_definition(type_name)
    sections = [line[5:] for line in text.splitlines() if line.startswith('MSG: ')]
    assert len(sections) == len(set(sections))
    assert set(sections) == _nested(type_name)
    # rosbags parses the text on its own and computes the RIHS01 hash from what it parsed;
    # rosidl computed the installed hash from the .msg files at build time.
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(text, type_name))
    assert store.hash_rihs01(type_name) == msgdef.type_hash(type_name)
    assert msgdef.type_hash(type_name).startswith('RIHS01_')


def test_full_definition_order_is_rosbag2s_depth_first_sorted() -> None:
    text = msgdef.full_definition('agvpm_msgs/msg/PlatformCommand')
    sections = [line[5:] for line in text.splitlines() if line.startswith('MSG: ')]
    assert sections == ['geometry_msgs/Accel', 'geometry_msgs/Vector3', 'geometry_msgs/Pose',
                        'geometry_msgs/Point', 'geometry_msgs/Quaternion', 'geometry_msgs/Twist',
                        'std_msgs/Header', 'builtin_interfaces/Time']
    assert ('\n' + '=' * 80 + '\nMSG: geometry_msgs/Accel\n') in text
    assert text.startswith((MSG_DIR / 'PlatformCommand.msg').read_text())


@pytest.mark.parametrize('type_name', TYPES)
def test_layout_of_rosbags_text_equals_installed(type_name: str) -> None:
    store = _store()
    text, _ = store.generate_msgdef(type_name, ros_version=2)
    assert text != msgdef.full_definition(type_name)  # other tool, other text
    assert msgdef.layout(text, type_name) == msgdef.installed_layout(type_name)


def test_layout_sees_changed_fields_not_comments_constants_defaults() -> None:
    name = 'agvpm_msgs/msg/PlatformCommand'
    text = msgdef.full_definition(name)
    base = msgdef.layout(text, name)
    same = text.replace('float64 w 1', 'float64 w 0.5  # other default') \
        .replace('bool has_jerk', 'uint8 NEW_CONSTANT = 3\nbool has_jerk  # moved comment')
    assert msgdef.layout(same, name) == base
    extra = text.replace('float64 z\n', 'float64 z\nfloat64 extra\n', 1)
    narrower = text.replace('float64 x\n', 'float32 x\n', 1)
    renamed = text.replace('bool has_jerk', 'bool have_jerk')
    for changed in (extra, narrower, renamed):
        assert msgdef.layout(changed, name) != base
    with pytest.raises(ValueError, match='lacks the nested type'):
        msgdef.layout(text.split('\n' + '=' * 80)[0], name)


def test_qos_yaml_is_rosbag2s_and_rosbags_parses_it() -> None:
    profile = qos.profile(history='keep_last', depth=7, durability='transient_local',
                          deadline_ns=1_500_000_000)
    text = qos.dump_profiles([profile])
    items = yaml.safe_load(text)
    assert list(items[0]) == ['history', 'depth', 'reliability', 'durability', 'deadline',
                              'lifespan', 'liveliness', 'liveliness_lease_duration',
                              'avoid_ros_namespace_conventions']
    (parsed,) = parse_qos(text)
    assert parsed.history.name == 'KEEP_LAST' and parsed.depth == 7
    assert parsed.reliability.name == 'RELIABLE'
    assert parsed.durability.name == 'TRANSIENT_LOCAL'
    assert (parsed.deadline.sec, parsed.deadline.nsec) == (1, 500_000_000)
    assert (parsed.lifespan.sec, parsed.lifespan.nsec) == (9223372036, 854775807)
    assert qos.parse_profiles(text) == [profile]
    # metadata version 8 wrote the rmw enum integers
    v8 = text.replace('keep_last', '1').replace('reliable', '1').replace(
        'transient_local', '1').replace('automatic', '1')
    assert qos.parse_profiles(v8) == [profile]
    assert qos.dump_profiles([]) == '' and qos.parse_profiles('') == []


def _write_sample_bag(path: pathlib.Path, rng: np.random.Generator, n: int = 300,
                      **kw: object) -> list[tuple[str, int, bytes]]:
    """Write n messages on three topics at random times; returns (topic, log_ns, data)."""
    store = _store()
    t = store.types
    vec = t['geometry_msgs/msg/Vector3']
    writer = BagWriter(path, **kw)  # type: ignore[arg-type]
    ids = {'/platform/command': writer.add_topic(_topic('/platform/command', TYPES[0])),
           '/agv1/torque': writer.add_topic(_topic('/agv1/torque', TYPES[2])),
           '/platform/pose': writer.add_topic(_topic('/platform/pose', TYPES[5]))}
    log = 1_700_000_000_000_000_000 + np.cumsum(rng.integers(1_000, 20_000_000, n))
    written = []
    for i in range(n):
        stamp = t['builtin_interfaces/msg/Time'](sec=int(log[i] // 10**9),
                                                 nanosec=int(log[i] % 10**9))
        header = t['std_msgs/msg/Header'](stamp=stamp, frame_id=f'f{i}')
        kind = ['/platform/command', '/agv1/torque', '/platform/pose'][i % 3]
        if kind == '/agv1/torque':
            msg = t['agvpm_msgs/msg/AgvTorque'](header=header, agv=1,
                                                drive_torque=float(rng.normal()),
                                                steer_torque=float(i))
            data = store.serialize_cdr(msg, TYPES[2])
        else:
            pose = t['geometry_msgs/msg/Pose'](
                position=t['geometry_msgs/msg/Point'](x=float(i), y=float(rng.normal()), z=0.1),
                orientation=t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0))
            if kind == '/platform/pose':
                msg = t['geometry_msgs/msg/PoseStamped'](header=header, pose=pose)
                data = store.serialize_cdr(msg, TYPES[5])
            else:
                zero = vec(x=0.0, y=0.0, z=0.0)
                msg = t['agvpm_msgs/msg/PlatformCommand'](
                    header=header, pose=pose,
                    twist=t['geometry_msgs/msg/Twist'](linear=zero, angular=zero),
                    accel=t['geometry_msgs/msg/Accel'](linear=zero, angular=zero),
                    has_jerk=True, jerk=vec(x=float(i), y=0.0, z=0.0), angular_jerk=zero)
                data = store.serialize_cdr(msg, TYPES[0])
        writer.write(ids[kind], int(log[i]), int(log[i]) - 1000, bytes(data), i)
        written.append((kind, int(log[i]), bytes(data)))
    writer.close()
    return written


def test_written_bag_reads_back_with_rosbags_and_mcap(tmp_path: pathlib.Path) -> None:
    rng = np.random.default_rng(1)
    bag = tmp_path / 'bag'
    written = _write_sample_bag(bag, rng)
    assert sorted(p.name for p in bag.iterdir()) == ['bag_0.mcap', 'metadata.yaml']
    store = _store()
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        got = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
        counts = {c.topic: c.msgcount for c in reader.connections}
        for c, _t, raw in reader.messages():
            msg = reader.deserialize(raw, c.msgtype)
            assert store.serialize_cdr(msg, c.msgtype) == raw
    assert got == written
    assert counts == {'/platform/command': 100, '/agv1/torque': 100, '/platform/pose': 100}
    with open(bag / 'bag_0.mcap', 'rb') as f:
        reader = make_reader(f)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 300
        assert sorted(summary.statistics.channel_message_counts.values()) == [100, 100, 100]
        assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        assert {c.message_encoding for c in summary.channels.values()} == {'cdr'}
        (record,) = [m for m in reader.iter_metadata() if m.name == 'rosbag2']
        assert yaml.safe_load(record.metadata['serialized_metadata'])['version'] == 9
        pub = [m.publish_time for _s, _c, m in reader.iter_messages()]
    assert pub == [t - 1000 for _k, t, _d in written]
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['starting_time']['nanoseconds_since_epoch'] == written[0][1]
    assert info['duration']['nanoseconds'] == written[-1][1] - written[0][1]
    assert info['message_count'] == 300


def test_split_by_size_gives_complete_files_that_read_as_one_bag(tmp_path: pathlib.Path) -> None:
    rng = np.random.default_rng(2)
    bag = tmp_path / 'split'
    written = _write_sample_bag(bag, rng, n=3000, split_size=20_000, chunk_bytes=4_000)
    files = sorted(bag.glob('*.mcap'), key=lambda p: int(p.stem.rsplit('_', 1)[1]))
    assert len(files) >= 4
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['relative_file_paths'] == [p.name for p in files]
    for i, (path, entry) in enumerate(zip(files, info['files'], strict=True)):
        with open(path, 'rb') as f:
            summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == entry['message_count']
        assert len(summary.channels) == 3 and len(summary.schemas) == 3
        if i < len(files) - 1:
            # the split rule: the file is closed after the first chunk that ends past the size
            last = max(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
            assert last.chunk_start_offset < 20_000 <= last.chunk_start_offset + \
                last.chunk_length + 4_000
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        got = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
    assert got == written
    assert [m[1] for m in Bag(bag).messages()] == [w[1] for w in written]


def test_split_by_duration(tmp_path: pathlib.Path) -> None:
    rng = np.random.default_rng(3)
    bag = tmp_path / 'dur'
    written = _write_sample_bag(bag, rng, n=600, split_duration=1.0)
    span = (written[-1][1] - written[0][1]) * 1e-9
    files = Bag(bag).files
    assert len(files) == int(span // 1.0) + 1 or len(files) == int(span // 1.0) + 2
    for f in files:
        assert (f.end_ns - f.start_ns) * 1e-9 < 1.0


@pytest.mark.flaky(reruns=2, reruns_delay=1)  # wall-clock bound on a shared machine
def test_chunks_are_closed_in_time(tmp_path: pathlib.Path) -> None:
    bag = tmp_path / 'timed'
    writer = BagWriter(bag, chunk_interval=0.1)
    topic = writer.add_topic(_topic('/platform/command', TYPES[0]))
    data = bytes(_store().serialize_cdr(
        _store().types['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
        'geometry_msgs/msg/Vector3'))
    start = time.monotonic()
    while time.monotonic() - start < 1.0:
        writer.write(topic, time.time_ns(), time.time_ns(), data)
        writer.tick()
        time.sleep(0.005)
    path = writer.current_path
    # before close: what is on disk is a readable prefix (no summary yet)
    on_disk = Bag(path, allow_truncated=True)
    assert not on_disk.complete and on_disk.files[0].chunk_count >= 7
    writer.close()
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    spans = [(c.message_end_time - c.message_start_time) * 1e-9 for c in summary.chunk_indexes]
    assert len(spans) >= 8 and max(spans) < 0.1 + 0.03


def test_truncated_files_recover_to_their_complete_chunks(tmp_path: pathlib.Path) -> None:
    rng = np.random.default_rng(4)
    orig = tmp_path / 'orig'
    written = _write_sample_bag(orig, rng, n=900, chunk_bytes=5_000)
    data = (orig / 'orig_0.mcap').read_bytes()
    with open(orig / 'orig_0.mcap', 'rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunk_ends = sorted((c.chunk_start_offset + c.chunk_length, c.message_end_time)
                        for c in summary.chunk_indexes)
    assert len(chunk_ends) >= 8
    for k, cut in enumerate(rng.integers(200, len(data) - 100, 6)):
        bag = tmp_path / f'cut{k}'
        bag.mkdir()
        (bag / 'cut_0.mcap').write_bytes(data[:int(cut)])
        with pytest.raises(BagError, match='truncated.*agvpm bag recover'):
            Bag(bag)
        # messages of every chunk that ends before the cut survive, no others
        last_time = max((t for end, t in chunk_ends if end <= cut), default=-1)
        expected = [w for w in written if w[1] <= last_time]
        results = recover(bag)
        assert results[0].recovered and results[0].messages == len(expected)
        assert (bag / 'cut_0.mcap.truncated').read_bytes() == data[:int(cut)]
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            got = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
        assert got == expected
        assert recover(bag)[0].recovered is False  # complete now: left alone


def test_corrupt_chunk_is_an_error_not_a_crash(tmp_path: pathlib.Path) -> None:
    rng = np.random.default_rng(5)
    bag = tmp_path / 'bad'
    _write_sample_bag(bag, rng, n=300, chunk_bytes=5_000)
    path = bag / 'bad_0.mcap'
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunk = summary.chunk_indexes[1]
    raw = bytearray(path.read_bytes())
    for i in range(chunk.chunk_start_offset + 60, chunk.chunk_start_offset + 90):
        raw[i] ^= 0x5A
    path.write_bytes(bytes(raw))
    opened = Bag(bag)
    with pytest.raises(BagError, match='corrupt') as exc:
        list(opened.messages())
    assert '\n' not in str(exc.value)


def test_bad_inputs_are_one_line_bag_errors(tmp_path: pathlib.Path) -> None:
    (tmp_path / 'empty.mcap').write_bytes(b'')
    (tmp_path / 'text.mcap').write_text('hello\n')
    (tmp_path / 'old.db3').write_bytes(b'SQLite format 3\x00' + bytes(100))
    (tmp_path / 'emptydir').mkdir()
    (tmp_path / 'badmeta').mkdir()
    (tmp_path / 'badmeta' / 'metadata.yaml').write_text('rosbag2_bagfile_information: [1')
    (tmp_path / 'missingfile').mkdir()
    (tmp_path / 'missingfile' / 'metadata.yaml').write_text(yaml.safe_dump(
        {'rosbag2_bagfile_information': {'version': 9, 'storage_identifier': 'mcap',
                                         'relative_file_paths': ['x_0.mcap']}}))
    with open(tmp_path / 'json.mcap', 'wb') as f:
        w = Writer(f)
        w.start(profile='', library='test')
        w.finish()
    cases = {'missing': 'no such file', 'empty.mcap': 'empty file',
             'text.mcap': 'not an MCAP file', 'old.db3': 'sqlite3',
             'emptydir': 'not a bag', 'badmeta': 'not readable rosbag2 metadata',
             'missingfile': 'missing: x_0.mcap', 'json.mcap': 'not a ROS 2 bag'}
    for name, expected in cases.items():
        with pytest.raises(BagError, match=expected) as exc:
            Bag(tmp_path / name)
        assert '\n' not in str(exc.value), name


def test_bagio_imports_without_rclpy() -> None:
    code = ('import sys, agvpm_bringup.tools.bagio.reader, agvpm_bringup.tools.bagio.writer, '
            'agvpm_bringup.tools.bagio.recover; print("rclpy" in sys.modules)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == 'False'


def test_writer_refuses_a_non_empty_directory(tmp_path: pathlib.Path) -> None:
    (tmp_path / 'x').mkdir()
    (tmp_path / 'x' / 'keep').write_text('')
    with pytest.raises(BagError, match='not an empty directory'):
        BagWriter(tmp_path / 'x')
    shutil.rmtree(tmp_path / 'x')


def test_killed_split_bag_is_detected_and_recovered(tmp_path: pathlib.Path) -> None:
    rng = np.random.default_rng(6)
    bag = tmp_path / 'killed'
    writer = BagWriter(bag, split_size=20_000, chunk_bytes=4_000, fsync=False)
    topic = writer.add_topic(_topic('/platform/pose', TYPES[5]))
    store = _store()
    t = store.types
    written = []
    for i in range(2500):
        msg = t['geometry_msgs/msg/PoseStamped'](
            header=t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](
                sec=i, nanosec=0), frame_id='world'),
            pose=t['geometry_msgs/msg/Pose'](
                position=t['geometry_msgs/msg/Point'](x=float(rng.normal()), y=0.0, z=0.0),
                orientation=t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)))
        data = bytes(store.serialize_cdr(msg, TYPES[5]))
        writer.write(topic, 1_000 + i, 1_000 + i, data)
        written.append(data)
    # "killed": the open file has no summary, metadata.yaml is the one of the last split
    n_files = len(writer.files)
    assert n_files >= 3
    on_disk = sum(f.count for f in writer.files[:-1])
    with pytest.raises(BagError, match=f'does not list killed_{n_files - 1}.mcap.*recover'):
        Bag(bag)
    results = recover(bag)
    assert [r.recovered for r in results] == [False] * (n_files - 1) + [True]
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        got = [bytes(raw) for _c, _t, raw in reader.messages()]
    # the closed files whole, and from the open one the chunks that had been flushed
    assert len(got) >= on_disk and got == written[:len(got)]
    assert len(got) > on_disk or results[-1].messages == 0
