"""Batch CDR codec and MCAP block I/O of the offline analysis, against independent ends:
rclpy's serializer, ``rosbags``' reader and writer, the ``mcap`` reader with CRC checks, and
``bagio``'s per-message reader."""

from __future__ import annotations

import pathlib
import string

import numpy as np
import pytest

from test_bag_support import typestore, write_rosbags_bag

TYPES = ('agvpm_msgs/msg/PlatformCommand', 'geometry_msgs/msg/PoseStamped',
         'agvpm_msgs/msg/AgvSetpoint', 'agvpm_msgs/msg/AgvTorque', 'agvpm_msgs/msg/LegLoad',
         'agvpm_msgs/msg/MotionBaseStatus')


def _layout(type_name: str):  # type: ignore[no-untyped-def]
    from agvpm_bringup.offline.outputs import layout
    return layout(type_name)


def _random_values(rng: np.random.Generator, lay, n: int) -> dict[str, np.ndarray]:  # type: ignore[no-untyped-def]
    values = {}
    for path, kind in lay.fields:
        if kind == 'string':
            continue
        if kind == 'float64':
            values[path] = rng.normal(size=n) * 10.0 ** rng.integers(-6, 6, size=n)
        elif kind == 'bool':
            values[path] = rng.integers(0, 2, size=n).astype(bool)
        elif kind == 'int32':
            values[path] = rng.integers(-2**31, 2**31 - 1, size=n)
        else:
            bits = {'uint8': 8, 'uint32': 32, 'uint64': 63}[kind]
            values[path] = rng.integers(0, 2**bits - 1, size=n, dtype=np.uint64)
    return values


def _get(msg: object, path: str) -> object:
    for part in path.split('.'):
        msg = getattr(msg, part)
    return msg


def _set(msg: object, path: str, value: object) -> None:
    *head, last = path.split('.')
    for part in head:
        msg = getattr(msg, part)
    setattr(msg, last, value)


@pytest.mark.parametrize('type_name', TYPES)
def test_encode_deserializes_with_rclpy(type_name: str) -> None:
    from rclpy.serialization import deserialize_message

    from agvpm_bringup.tools.rosutil import message_class
    rng = np.random.default_rng(11)
    lay = _layout(type_name)
    cls = message_class(type_name)
    n = 40
    values = _random_values(rng, lay, n)
    strings = {p: ''.join(rng.choice(list(string.ascii_letters + 'é '), size=int(k)))
               for p, k in zip(lay.strings, rng.integers(0, 13, size=len(lay.strings)),
                               strict=True)}
    rows = lay.encode(n, values, strings)
    for k in range(n):
        msg = deserialize_message(rows[k].tobytes(), cls)
        for path, value in values.items():
            got = _get(msg, path)
            assert got == value[k], (path, got, value[k])
        for path, text in strings.items():
            assert _get(msg, path) == text


@pytest.mark.parametrize('type_name', TYPES)
def test_decode_reads_rclpy_bytes(type_name: str) -> None:
    from rclpy.serialization import serialize_message

    from agvpm_bringup.offline.cdr import group_rows
    from agvpm_bringup.tools.rosutil import message_class
    rng = np.random.default_rng(12)
    lay = _layout(type_name)
    cls = message_class(type_name)
    n = 30
    values = _random_values(rng, lay, n)
    texts = ['', 'w', 'world', 'a longer frame name']
    data, chosen = [], []
    for k in range(n):
        msg = cls()
        for path, value in values.items():
            v = value[k]
            _set(msg, path, bool(v) if isinstance(v, np.bool_) else
                 float(v) if isinstance(v, np.floating) else int(v))
        picks = {p: texts[int(rng.integers(0, len(texts)))] for p in lay.strings}
        for path, text in picks.items():
            _set(msg, path, text)
        chosen.append(picks)
        data.append(serialize_message(msg))
    decoded = lay.decode(group_rows(data), n)
    for path, value in values.items():
        np.testing.assert_array_equal(decoded[path], value, err_msg=path)
    for path in lay.strings:
        assert [v.decode() for v in decoded[path]] == [c[path] for c in chosen]


def test_decode_refuses_corrupt_messages() -> None:
    from agvpm_bringup.offline.cdr import group_rows
    lay = _layout('agvpm_msgs/msg/PlatformCommand')
    good = lay.encode(1, {}, {'header.frame_id': 'world'})[0].tobytes()
    for bad, what in ((good[:30], 'shorter'), (b'\x00\x07' + good[2:], 'encapsulation'),
                      (good[:12] + b'\xff\xff\x00\x00' + good[16:], 'string length')):
        with pytest.raises(ValueError, match=what):
            lay.decode(group_rows([bad]), 1)


def test_block_writer_bag_reads_back_everywhere(tmp_path: pathlib.Path) -> None:
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    from agvpm_bringup.offline.bagfast import BlockBagWriter, read_topic
    from agvpm_bringup.offline.outputs import topic_meta
    from agvpm_bringup.tools.bagio.reader import Bag
    rng = np.random.default_rng(13)
    torque, status = _layout(TYPES[3]), _layout(TYPES[5])
    n = 5000
    log = 1_700_000_000_000_000_000 + np.cumsum(rng.integers(1, 3_000_000, size=n))
    drive = rng.normal(size=n)
    received = np.arange(1, n + 1)
    cut = 3000  # a second block with another status reason (another layout)
    path = tmp_path / 'blocks'
    with BlockBagWriter(path, [topic_meta('/agv1/torque', TYPES[3]),
                               topic_meta('/platform/status', TYPES[5])],
                        chunk_bytes=64 << 10) as writer:
        for a, b, reason in ((0, cut, ''), (cut, n, 'a reason')):
            dt0, raw0 = torque.string_dtype({'header.frame_id': 'world'})
            dt1, raw1 = status.string_dtype({'reason': reason, 'code': 'c'})
            block = writer.block(log[a:b], [(0, dt0), (1, dt1)])
            torque.fill(block['m0'], {'agv': 1, 'drive_torque': drive[a:b]}, raw0)
            status.fill(block['m1'], {'state': 2, 'commands_received': received[a:b]}, raw1)
            writer.write(block)
    # rosbags: its own parser and deserializer
    store = typestore()
    got_drive, got_status = [], []
    with AnyReader([path], default_typestore=store) as reader:
        for conn, t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == '/agv1/torque':
                got_drive.append((t, msg.drive_torque, msg.header.frame_id))
            else:
                got_status.append((t, msg.commands_received, msg.reason, msg.code))
    assert [g[0] for g in got_drive] == log.tolist()
    assert [g[1] for g in got_drive] == drive.tolist()
    assert {g[2] for g in got_drive} == {'world'}
    assert [g[1] for g in got_status] == received.tolist()
    assert [g[2] for g in got_status] == [''] * cut + ['a reason'] * (n - cut)
    # mcap with CRC validation, summary statistics
    with open(path / 'blocks_0.mcap', 'rb') as f:
        reader = make_reader(f, validate_crcs=True)
        assert sum(1 for _ in reader.iter_messages()) == 2 * n
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == 2 * n
        assert len(summary.chunk_indexes) > 10
    # bagio's per-message reader and the batch reader agree
    bag = Bag(path)
    assert bag.message_count == 2 * n and bag.topics['/platform/status'].count == n
    fast = read_topic(bag, '/agv1/torque', torque)
    np.testing.assert_array_equal(fast.log_time, log)
    np.testing.assert_array_equal(fast.fields['drive_torque'], drive)


def test_read_topic_of_a_rosbags_bag(tmp_path: pathlib.Path) -> None:
    from test_bag_support import platform_command

    from agvpm_bringup.offline.bagfast import read_topic
    from agvpm_bringup.tools.bagio.reader import Bag
    store = typestore()
    rng = np.random.default_rng(14)
    xs = rng.normal(size=300)
    t0 = 1_700_000_000_000_000_000
    messages = [('/platform/command', 'agvpm_msgs/msg/PlatformCommand', t0 + k * 10_000_000,
                 platform_command(store, float(x), t0 + k * 10_000_000))
                for k, x in enumerate(xs)]
    path = tmp_path / 'rb'
    write_rosbags_bag(path, messages, store)
    data = read_topic(Bag(path), '/platform/command', _layout(TYPES[0]))
    np.testing.assert_array_equal(data.fields['pose.position.x'], xs)
    np.testing.assert_array_equal(data.log_time, t0 + np.arange(300) * 10_000_000)


def test_read_topic_without_message_indexes(tmp_path: pathlib.Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """A file without message indexes is read message by message, with the same result."""
    from mcap.writer import CompressionType, IndexType, Writer

    from agvpm_bringup.offline import bagfast
    from agvpm_bringup.offline.bagfast import read_topic
    from agvpm_bringup.tools.bagio import msgdef
    from agvpm_bringup.tools.bagio.reader import Bag
    rng = np.random.default_rng(15)
    lay = _layout(TYPES[3])
    n = 200
    values = rng.normal(size=n)
    rows = lay.encode(n, {'steer_torque': values}, {'header.frame_id': 'world'})
    path = tmp_path / 'plain.mcap'
    with open(path, 'wb') as f:
        w = Writer(f, compression=CompressionType.NONE, index_types=IndexType.CHUNK,
                   chunk_size=2000)
        w.start(profile='ros2', library='test')
        sid = w.register_schema(TYPES[3], 'ros2msg', msgdef.full_definition(TYPES[3]).encode())
        cid = w.register_channel('/agv1/torque', 'cdr', sid)
        for k in range(n):
            w.add_message(cid, 1000 + k, rows[k].tobytes(), 1000 + k)
        w.finish()
    slow = []
    original = bagfast._slow_rows
    monkeypatch.setattr(bagfast, '_slow_rows', lambda *a: slow.append(1) or original(*a))
    data = read_topic(Bag(path), '/agv1/torque', lay)
    assert slow == [1]  # the linear path was taken
    np.testing.assert_array_equal(data.fields['steer_torque'], values)
