"""The recorder's take / backlog / write path without a ROS graph: fake subscriptions hand out
CDR bytes made by rclpy's serializer, a real :class:`BagWriter` writes them, and the ``mcap``
library's reader reads the file back. Checks the order (receive time over all topics), the
publish time (header stamp of either byte order, else the DDS source timestamp, else the
receive time), that writing stops after its time slice, and that taking stops at the backlog
limit (the rest stays in the subscriptions)."""

from __future__ import annotations

import pathlib
import struct
import types
from collections.abc import Callable
from typing import Any

import numpy as np
from mcap.reader import make_reader
from rclpy.serialization import serialize_message

from agvpm_bringup.tools import record
from agvpm_bringup.tools.bagio import msgdef
from agvpm_bringup.tools.bagio.metadata import TopicMeta
from agvpm_bringup.tools.bagio.writer import BagWriter
from agvpm_bringup.tools.rosutil import message_class

T0 = 1_700_000_000_000_000_000  # ns since epoch


def _fake_take(queue: list[tuple[bytes, dict[str, int]]]) -> Callable[..., Any]:
    def take(_cls: object, _raw: bool) -> tuple[bytes, dict[str, int]] | None:
        return queue.pop(0) if queue else None
    return take


def _info(received: int, source: int, seq: int) -> dict[str, int]:
    return {'received_timestamp': received, 'source_timestamp': source,
            'publication_sequence_number': seq, 'reception_sequence_number': seq}


class _WaitSet:
    """Stands in for ``_rclpy.WaitSet``: waits for nothing (the fake queues are filled
    beforehand)."""

    def clear_entities(self) -> None:
        pass

    def add_subscription(self, _handle: object) -> None:
        pass

    def wait(self, _timeout_ns: int) -> None:
        pass


def _recorder(tmp_path: pathlib.Path, topics: dict[str, str],
              queues: dict[str, list[tuple[bytes, dict[str, int]]]]
              ) -> tuple[record.Recorder, BagWriter]:
    writer = BagWriter(tmp_path / 'bag', fsync=False)
    rec = record.Recorder(None, writer, list(topics))  # type: ignore[arg-type]
    rec._wait_set = _WaitSet()
    for name, type_name in topics.items():
        topic_id = writer.add_topic(TopicMeta(name, type_name, msgdef.full_definition(type_name),
                                              [], msgdef.type_hash(type_name)))
        fields = message_class(type_name).get_fields_and_field_types()
        has_header = next(iter(fields.values())) == 'std_msgs/Header'
        rec._takers.append((_fake_take(queues[name]), None, topic_id, has_header))
        rec.recorded.append(types.SimpleNamespace(  # type: ignore[arg-type]
            subscription=types.SimpleNamespace(handle=None)))
    return rec, writer


def _read(path: pathlib.Path) -> list[tuple[str, int, int, int, bytes]]:
    with open(path, 'rb') as f:
        return [(c.topic, m.log_time, m.publish_time, m.sequence, bytes(m.data))
                for _s, c, m in make_reader(f).iter_messages(log_time_order=False)]


def test_order_and_publish_times(tmp_path: pathlib.Path) -> None:
    rng = np.random.default_rng(11)
    cmd_cls = message_class('agvpm_msgs/msg/PlatformCommand')
    vec_cls = message_class('geometry_msgs/msg/Vector3')
    n = 300
    received = T0 + np.sort(rng.choice(10**9, size=2 * n, replace=False))
    which = rng.permutation(np.repeat([0, 1], n))  # topic of each receive time
    queues: dict[str, list[tuple[bytes, dict[str, int]]]] = {'/cmd': [], '/vec': []}
    expected = []
    for k, (t, w) in enumerate(zip(received.tolist(), which.tolist(), strict=True)):
        source = t - 1000 if k % 5 else 0  # some without a source timestamp
        if w == 0:
            msg = cmd_cls()
            stamp = t - 5_000_000 if k % 3 else 0  # some unstamped
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
            msg.pose.position.x = float(k)
            data = serialize_message(msg)
            if k % 7 == 0:  # the same message as a big-endian publisher would send it
                data = b'\x00\x00' + data[2:4] + struct.pack(
                    '>iI', *divmod(stamp, 10**9)) + data[12:]
            publish = stamp or source or t
            topic = '/cmd'
        else:
            data = serialize_message(vec_cls(x=float(k)))
            publish = source or t
            topic = '/vec'
        queues[topic].append((data, _info(t, source, k + 1)))
        expected.append((topic, t, publish, k + 1, data))
    rec, writer = _recorder(tmp_path, {'/cmd': 'agvpm_msgs/msg/PlatformCommand',
                                       '/vec': 'geometry_msgs/msg/Vector3'}, queues)
    assert rec.drain(0, budget=10.0) == 2 * n
    assert not rec.backlog and not queues['/cmd'] and not queues['/vec']
    writer.close()
    got = _read(tmp_path / 'bag' / 'bag_0.mcap')
    assert got == expected  # file order = receive order over both topics


def test_write_slice_and_backlog_limit(tmp_path: pathlib.Path) -> None:
    vec_cls = message_class('geometry_msgs/msg/Vector3')
    n = 3 * record.TICK_EVERY + 10
    queue = [(serialize_message(vec_cls(x=float(k))), _info(T0 + k, T0 + k, k + 1))
             for k in range(n)]
    rec, writer = _recorder(tmp_path, {'/vec': 'geometry_msgs/msg/Vector3'}, {'/vec': queue})
    # No time to write: everything is taken, and writing stops at the first time check.
    assert rec.drain(0, budget=0.0) == record.TICK_EVERY
    assert len(rec.backlog) == n - record.TICK_EVERY and not queue
    # A full backlog takes nothing more: new messages wait in the subscription.
    rec.max_backlog = len(rec.backlog)
    queue.append((serialize_message(vec_cls(x=-1.0)), _info(T0 + n, T0 + n, n + 1)))
    assert rec.drain(0, budget=0.0) == record.TICK_EVERY
    assert len(queue) == 1
    rec.max_backlog = record.MAX_BACKLOG
    assert rec.finish(timeout=10.0) == n + 1 - 2 * record.TICK_EVERY
    writer.close()
    got = _read(tmp_path / 'bag' / 'bag_0.mcap')
    assert [g[3] for g in got] == list(range(1, n + 2))
