"""Whole-topic reading and block writing of rosbag2-style MCAP bags, without a loop per message.

Reading (:func:`read_topic`): the bag is opened and checked by
:class:`agvpm_bringup.tools.bagio.reader.Bag` (missing, empty, truncated, corrupt, foreign files
raise :class:`~agvpm_bringup.tools.bagio.BagError` with one line). For every chunk that holds
the topic, its Message Index record (written by rosbag2, ``rosbags``, the ``mcap`` library
and ``bagio``) gives the offsets of the topic's messages in the decompressed chunk; the
message payloads are then gathered with numpy and decoded as one structured array per group
of equal length (:mod:`.cdr`). Chunk CRCs are checked. Files without message indexes fall
back to ``Bag.messages`` (one Python iteration per message, same result).

Writing (:class:`BlockBagWriter`): messages come in *blocks*: ``n`` samples, each sample one
message on each of a list of topics, all at the sample's log time. A block is one numpy
structured array of MCAP Message records (header and CDR payload per topic), filled field
by field by the caller and cut into zstd chunks (compressed in worker threads), each followed
by its Message Index records; the file ends with the summary (schemas, channels,
statistics, chunk indexes, metadata index, summary offsets) and footer, and the directory
gets the ``metadata.yaml`` of :mod:`agvpm_bringup.tools.bagio.metadata`. The format is the one
of :mod:`agvpm_bringup.tools.bagio` (profile ``ros2``, encoding ``cdr``, ``ros2msg`` schemas,
a ``rosbag2`` metadata record); rosbag2, ``rosbags`` and the ``mcap`` readers read it.

Needs numpy, the ``mcap`` library (summary records), ``zstandard`` and, for reading lz4
chunks, ``lz4`` -- the dependencies of ``bagio``; no rclpy.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import os
import pathlib
import struct
import zlib
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agvpm_bringup.offline.cdr import ENCAPSULATION_LE, MessageLayout, group_rows
from agvpm_bringup.tools.bagio import BagError
from agvpm_bringup.tools.bagio import metadata as md
from agvpm_bringup.tools.bagio.qos import dump_profiles
from agvpm_bringup.tools.bagio.reader import Bag, FileInfo

__all__ = ['TopicData', 'read_topic', 'BlockBagWriter', 'RECORD_HEADER']

MAGIC = b'\x89MCAP0\r\n'
LIBRARY = 'agvpm-offline/0.1'
_OP_MESSAGE, _OP_CHUNK, _OP_MESSAGE_INDEX = 0x05, 0x06, 0x07
#: MCAP Message record header: opcode, record length, channel, sequence, log and publish time
RECORD_HEADER = np.dtype({'names': ['opcode', 'length', 'channel', 'sequence', 'log_time',
                                    'publish_time'],
                          'formats': ['u1', '<u8', '<u2', '<u4', '<u8', '<u8'],
                          'offsets': [0, 1, 9, 11, 15, 23], 'itemsize': 31})


# ------------------------------------------------------------------------------------ reading

@dataclasses.dataclass(frozen=True)
class TopicData:
    """All messages of one topic, decoded, in log-time order.

    Attributes
    ----------
    topic : str
    type_name : str
        ``pkg/msg/Name``.
    log_time : ndarray of int64, shape (n,)
        Receive times [ns since epoch].
    publish_time : ndarray of int64, shape (n,)
        Publish times [ns since epoch].
    fields : dict
        ``path -> ndarray (n,)`` (see :meth:`MessageLayout.decode`).
    """

    topic: str
    type_name: str
    log_time: NDArray[np.int64]
    publish_time: NDArray[np.int64]
    fields: dict[str, NDArray[Any]]

    def __len__(self) -> int:
        return int(self.log_time.shape[0])


def _decompress(path: pathlib.Path, compression: str, data: bytes, size: int) -> bytes:
    if compression in ('', 'none'):
        return data
    if compression == 'zstd':
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == 'lz4':
        import lz4.frame

        return bytes(lz4.frame.decompress(data))
    raise BagError(f'{path}: chunk compression {compression!r} is not supported')


def _channel_rows(f: Any, info: FileInfo, channel_ids: set[int], summary: Any,
                  counts: dict[int, int]
                  ) -> tuple[list[NDArray[np.int64]], list[NDArray[np.int64]],
                             list[tuple[NDArray[np.intp], NDArray[np.uint8]]], int] | None:
    """Rows of the channels' messages via the message indexes; None when the indexes do not
    account for every message of the channels (no indexes, or messages outside chunks)."""
    times: list[NDArray[np.int64]] = []
    pub_times: list[NDArray[np.int64]] = []
    groups: list[tuple[NDArray[np.intp], NDArray[np.uint8]]] = []
    total = 0
    found = dict.fromkeys(channel_ids, 0)
    for ci in summary.chunk_indexes:
        if not ci.message_index_offsets:
            return None  # chunk without message indexes: cannot tell what it holds
        wanted = [c for c in channel_ids if c in ci.message_index_offsets]
        if not wanted:
            continue
        f.seek(ci.chunk_start_offset)
        raw = f.read(ci.chunk_length)
        if len(raw) != ci.chunk_length or raw[0] != _OP_CHUNK:
            raise BagError(f'{info.path}: corrupt chunk at offset {ci.chunk_start_offset}')
        (_, _, _, _, size, crc, clen) = struct.unpack_from('<BQQQQII', raw, 0)
        compression = raw[41:41 + clen].decode('utf-8', 'replace')
        (dlen,) = struct.unpack_from('<Q', raw, 41 + clen)
        data = raw[49 + clen:49 + clen + dlen]
        try:
            buf = _decompress(info.path, compression, data, size)
        except BagError:
            raise
        except Exception as exc:  # noqa: BLE001  (zstd / lz4 errors)
            raise BagError(f'{info.path}: corrupt chunk ({exc})') from None
        if len(buf) != size or (crc and zlib.crc32(buf) != crc):
            raise BagError(f'{info.path}: corrupt chunk at offset {ci.chunk_start_offset} '
                           '(size or CRC mismatch)')
        chunk = np.frombuffer(buf, dtype=np.uint8)
        offsets_list = []
        for cid in wanted:
            f.seek(ci.message_index_offsets[cid])
            head = f.read(15)
            if len(head) != 15 or head[0] != _OP_MESSAGE_INDEX:
                raise BagError(f'{info.path}: corrupt message index of chunk at offset '
                               f'{ci.chunk_start_offset}')
            _, _, channel, nbytes = struct.unpack('<BQHI', head)
            body = f.read(nbytes)
            if channel != cid or len(body) != nbytes or nbytes % 16:
                raise BagError(f'{info.path}: corrupt message index of chunk at offset '
                               f'{ci.chunk_start_offset}')
            entries = np.frombuffer(body, dtype='<u8').reshape(-1, 2)
            offsets_list.append(entries[:, 1].astype(np.int64))
            found[cid] += entries.shape[0]
        offsets = np.sort(np.concatenate(offsets_list))
        if offsets.size == 0:
            continue
        if offsets[-1] + 31 > size or offsets[0] < 0:
            raise BagError(f'{info.path}: message index points outside its chunk')
        head = chunk[offsets[:, None] + np.arange(31)].copy().view(RECORD_HEADER)[:, 0]
        if np.any(head['opcode'] != _OP_MESSAGE) or np.any(head['length'] < 22):
            raise BagError(f'{info.path}: message index does not point at messages')
        lengths = head['length'].astype(np.int64) - 22
        if np.any(offsets + 31 + lengths > size):
            raise BagError(f'{info.path}: message runs past the end of its chunk')
        times.append(head['log_time'].astype(np.int64))
        pub_times.append(head['publish_time'].astype(np.int64))
        for length in np.unique(lengths):
            sel = np.flatnonzero(lengths == length)
            starts = offsets[sel] + 31
            step = np.diff(starts)
            if sel.size > 1 and np.all(step == step[0]) and step[0] >= length:
                rows = np.lib.stride_tricks.as_strided(
                    chunk[starts[0]:], shape=(sel.size, int(length)),
                    strides=(int(step[0]), 1), writeable=False)
            else:
                rows = chunk[starts[:, None] + np.arange(int(length))]
            groups.append((total + sel, np.array(rows)))
        total += offsets.size
    if any(counts.get(cid, n) != n for cid, n in found.items()):
        return None  # messages outside chunks, or indexes that miss some: read linearly
    return times, pub_times, groups, total


def read_topic(bag: Bag, topic: str, layout: MessageLayout) -> TopicData:
    """Every message of ``topic``, decoded, in log-time order (see the module docstring).

    Parameters
    ----------
    bag : agvpm_bringup.tools.bagio.reader.Bag
        The open bag.
    topic : str
        Topic name.
    layout : MessageLayout
        CDR layout of the topic's type.

    Raises
    ------
    BagError
        When the topic is missing, a chunk or index is corrupt, or a message does not decode
        as ``layout``.
    """
    if topic not in bag.topics:
        have = ', '.join(sorted(bag.topics)) or 'none'
        raise BagError(f'{bag.path}: no topic {topic} (topics: {have})')
    from mcap.reader import SeekingReader

    times: list[NDArray[np.int64]] = []
    pub_times: list[NDArray[np.int64]] = []
    groups: list[tuple[NDArray[np.intp], NDArray[np.uint8]]] = []
    total = 0
    for info in bag.files:
        ids = {cid for cid, ch in info.channels.items() if ch.topic == topic}
        if not ids:
            continue
        part = None
        if info.complete:
            try:
                with open(info.path, 'rb') as f:
                    summary = SeekingReader(f).get_summary()
                    if summary is not None:
                        part = _channel_rows(f, info, ids, summary, info.channel_counts)
            except OSError as exc:
                raise BagError(f'{info.path}: {exc.strerror}') from None
        if part is None:
            part = _slow_rows(bag, info, topic)
        t, p, g, n = part
        times += t
        pub_times += p
        groups += [(total + index, rows) for index, rows in g]
        total += n
    log_time = np.concatenate(times) if times else np.zeros(0, np.int64)
    publish_time = np.concatenate(pub_times) if pub_times else np.zeros(0, np.int64)
    try:
        fields = layout.decode(groups, total)
    except ValueError as exc:
        raise BagError(f'{bag.path}: {topic}: {exc}') from None
    order = np.argsort(log_time, kind='stable')
    if np.any(order != np.arange(total)):
        log_time, publish_time = log_time[order], publish_time[order]
        fields = {k: v[order] for k, v in fields.items()}
    return TopicData(topic, layout.type_name, log_time, publish_time, fields)


def _slow_rows(bag: Bag, info: FileInfo, topic: str
               ) -> tuple[list[NDArray[np.int64]], list[NDArray[np.int64]],
                          list[tuple[NDArray[np.intp], NDArray[np.uint8]]], int]:
    """One file's messages of ``topic`` through ``Bag.messages`` (no message indexes)."""
    single = Bag.__new__(Bag)
    single.__dict__.update(bag.__dict__)
    single.files = [info]
    log, pub, data = [], [], []
    for _topic, log_time, publish_time, payload in single.messages([topic]):
        log.append(log_time)
        pub.append(publish_time)
        data.append(payload)
    return ([np.array(log, dtype=np.int64)], [np.array(pub, dtype=np.int64)],
            group_rows(data), len(data))


# ------------------------------------------------------------------------------------ writing

@dataclasses.dataclass(frozen=True)
class _Entry:
    channel: int
    header: str
    message: str
    size: int


class BlockBagWriter:
    """A rosbag2 bag directory written in blocks of equal-layout messages (module docstring).

    Parameters
    ----------
    directory : path
        Bag directory; created, it must not exist or be empty. The file is
        ``<directory name>_0.mcap``.
    topics : sequence of agvpm_bringup.tools.bagio.metadata.TopicMeta
        Every topic of the bag (name, type, full definition, QoS, type hash); the topic id
        used by :meth:`block` is the position in this list.
    chunk_bytes : int
        Uncompressed size of a chunk [B].
    level : int
        zstd compression level.
    threads : int
        Worker threads compressing chunks (0: compress in the calling thread).
    """

    def __init__(self, directory: str | os.PathLike[str], topics: Sequence[md.TopicMeta], *,
                 chunk_bytes: int = 4 << 20, level: int = 1, threads: int = 2) -> None:
        import zstandard

        self.directory = pathlib.Path(directory)
        if self.directory.exists() and (not self.directory.is_dir()
                                        or any(self.directory.iterdir())):
            raise BagError(f'{self.directory} exists and is not an empty directory')
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagError(f'cannot create {self.directory}: {exc.strerror}') from None
        self.topics = list(topics)
        self.file = md.FileMeta(f'{self.directory.name}_0.mcap')
        self.path = self.directory / self.file.path
        self.chunk_bytes = int(chunk_bytes)
        self._level = int(level)
        self._zstd = zstandard
        self._pool = (concurrent.futures.ThreadPoolExecutor(max_workers=threads)
                      if threads > 0 else None)
        self._pending: list[tuple[bytes, NDArray[np.int64], list[tuple[int, NDArray[np.int64]]]]]
        self._pending = []
        self._pending_bytes = 0
        self._futures: deque[concurrent.futures.Future[tuple[Any, ...]]] = deque()
        self._chunk_indexes: list[Any] = []
        self.sequence = [0] * len(self.topics)
        self.counts = [0] * len(self.topics)
        self._start = 0
        self._end = 0
        self._closed = False
        try:
            self._stream = open(self.path, 'wb')  # noqa: SIM115 -- closed in close()
        except OSError as exc:
            raise BagError(f'cannot create {self.path}: {exc.strerror}') from None
        self._write_start()

    # -- records -----------------------------------------------------------------------------

    def _write_start(self) -> None:
        from mcap.data_stream import RecordBuilder
        from mcap.records import Channel, Header, Schema

        self._schemas: list[Any] = []
        self._channels: list[Any] = []
        schema_ids: dict[str, int] = {}
        for i, topic in enumerate(self.topics):
            if topic.type not in schema_ids:
                schema_ids[topic.type] = len(schema_ids) + 1
                self._schemas.append(Schema(id=schema_ids[topic.type], name=topic.type,
                                            encoding=topic.schema_encoding,
                                            data=topic.definition.encode('utf-8')))
            self._channels.append(Channel(
                id=i + 1, topic=topic.name, message_encoding=topic.encoding,
                schema_id=schema_ids[topic.type],
                metadata={'offered_qos_profiles': dump_profiles(topic.qos),
                          'topic_type_hash': topic.type_hash}))
        builder = RecordBuilder()
        Header(profile='ros2', library=LIBRARY).write(builder)
        for record in [*self._schemas, *self._channels]:
            record.write(builder)
        self._stream.write(MAGIC + builder.end())

    # -- blocks ------------------------------------------------------------------------------

    def block_dtype(self, entries: Sequence[tuple[int, np.dtype[Any]]]) -> np.dtype[Any]:
        """Structured dtype of one sample of a block: per entry a record header ``h<j>``
        (:data:`RECORD_HEADER`) followed by the message ``m<j>`` (a dtype of
        :meth:`MessageLayout.dtype`). ``entries`` is ``[(topic id, message dtype), ...]``."""
        names, formats, offsets = [], [], []
        pos = 0
        for j, (_topic, dt) in enumerate(entries):
            names += [f'h{j}', f'm{j}']
            formats += [RECORD_HEADER, dt]
            offsets += [pos, pos + RECORD_HEADER.itemsize]
            pos += RECORD_HEADER.itemsize + dt.itemsize
        return np.dtype({'names': names, 'formats': formats, 'offsets': offsets,
                         'itemsize': pos})

    def block(self, log_time: NDArray[np.int64], entries: Sequence[tuple[int, np.dtype[Any]]],
              publish_time: NDArray[np.int64] | None = None) -> NDArray[Any]:
        """A zeroed block for ``len(log_time)`` samples with record headers and CDR headers
        filled in (sequence numbers count per topic from 1).

        Parameters
        ----------
        log_time : ndarray of int64, shape (n,)
            Log time of each sample [ns since epoch], non-decreasing.
        entries : sequence of (topic id, message dtype)
            The messages of one sample, in record order.
        publish_time : ndarray of int64, shape (n,), optional
            Publish time of each sample [ns since epoch]; default the log time.

        Returns
        -------
        ndarray, shape (n,)
            Structured; fill the message fields ``block['m<j>'][path]``, then :meth:`write`.
        """
        log_time = np.asarray(log_time, dtype=np.int64)
        n = log_time.shape[0]
        dt = self.block_dtype(entries)
        arr = np.zeros(n, dtype=dt)
        encap = np.frombuffer(ENCAPSULATION_LE, dtype=np.uint8)
        for j, (topic, msg_dt) in enumerate(entries):
            head = arr[f'h{j}']
            head['opcode'] = _OP_MESSAGE
            head['length'] = 22 + msg_dt.itemsize
            head['channel'] = topic + 1
            head['sequence'] = (self.sequence[topic] + 1 + np.arange(n)) & 0xFFFFFFFF
            head['log_time'] = log_time
            head['publish_time'] = log_time if publish_time is None else publish_time
            arr[f'm{j}']['_encapsulation'] = encap
            self.sequence[topic] += n
        return arr

    def write(self, block: NDArray[Any]) -> None:
        """Append a block made by :meth:`block` and filled in."""
        if self._closed:
            raise BagError(f'{self.path}: writer closed')
        n = block.shape[0]
        if n == 0:
            return
        count = len(block.dtype.names or ()) // 2
        topics = [int(block[f'h{j}']['channel'][0]) - 1 for j in range(count)]
        itemsize = block.dtype.itemsize
        fields = block.dtype.fields
        assert fields is not None
        head_offsets = [int(fields[f'h{j}'][1]) for j in range(len(topics))]
        log_time = block['h0']['log_time'].astype(np.int64)
        for topic in topics:
            self.counts[topic] += n
        if self.file.count == 0:
            self._start = int(log_time[0])
        self.file.count += n * len(topics)
        self._start = min(self._start, int(log_time.min()))
        self._end = max(self._end, int(log_time.max()))
        i = 0
        while i < n:
            room = max(1, (self.chunk_bytes - self._pending_bytes) // itemsize)
            piece = block[i:i + room]
            m = piece.shape[0]
            base = np.arange(m, dtype=np.int64) * itemsize
            index = [(topics[j] + 1, base + head_offsets[j]) for j in range(len(topics))]
            self._pending.append((piece.tobytes(), log_time[i:i + m], index))
            self._pending_bytes += m * itemsize
            i += m
            if self._pending_bytes >= self.chunk_bytes - itemsize:
                self._flush_chunk()

    def _flush_chunk(self) -> None:
        if not self._pending:
            return
        pending, self._pending, self._pending_bytes = self._pending, [], 0
        records = b''.join(p[0] for p in pending)
        per_channel: dict[int, list[tuple[NDArray[np.int64], NDArray[np.int64]]]] = {}
        base = 0
        for data, times, index in pending:
            for channel, offsets in index:
                per_channel.setdefault(channel, []).append((times, offsets + base))
            base += len(data)
        index_arrays = {}
        for channel in sorted(per_channel):
            parts = per_channel[channel]
            pairs = np.empty((sum(p[0].size for p in parts), 2), dtype='<u8')
            pairs[:, 0] = np.concatenate([p[0] for p in parts])
            pairs[:, 1] = np.concatenate([p[1] for p in parts])
            index_arrays[channel] = pairs
        start = min(int(p[1].min()) for p in pending)
        end = max(int(p[1].max()) for p in pending)
        if self._pool is None:
            self._write_chunk(self._compress(records), start, end, index_arrays)
            return
        self._futures.append(self._pool.submit(self._compress, records))
        self._futures[-1].meta = (start, end, index_arrays)  # type: ignore[attr-defined]
        while len(self._futures) > 4:
            self._drain_one()

    def _compress(self, records: bytes) -> tuple[bytes, int, int]:
        data = self._zstd.ZstdCompressor(level=self._level).compress(records)
        return data, len(records), zlib.crc32(records)

    def _drain_one(self) -> None:
        future = self._futures.popleft()
        start, end, index_arrays = future.meta  # type: ignore[attr-defined]
        self._write_chunk(future.result(), start, end, index_arrays)

    def _write_chunk(self, compressed: tuple[bytes, int, int], start: int, end: int,
                     index_arrays: dict[int, NDArray[Any]]) -> None:
        from mcap.records import ChunkIndex

        data, size, crc = compressed
        stream = self._stream
        offset = stream.tell()
        comp = b'zstd'
        length = 8 + 8 + 8 + 4 + 4 + len(comp) + 8 + len(data)
        stream.write(struct.pack('<BQQQQI', _OP_CHUNK, length, start, end, size, crc))
        stream.write(struct.pack('<I', len(comp)) + comp + struct.pack('<Q', len(data)))
        stream.write(data)
        chunk_length = stream.tell() - offset
        index_offsets = {}
        index_start = stream.tell()
        for channel, pairs in index_arrays.items():
            index_offsets[channel] = stream.tell()
            nbytes = pairs.nbytes
            stream.write(struct.pack('<BQHI', _OP_MESSAGE_INDEX, 2 + 4 + nbytes, channel,
                                     nbytes))
            stream.write(pairs.tobytes())
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=offset,
            chunk_length=chunk_length, message_index_offsets=index_offsets,
            message_index_length=stream.tell() - index_start, compression='zstd',
            compressed_size=len(data), uncompressed_size=size))

    # -- summary -----------------------------------------------------------------------------

    def metadata(self) -> dict[str, Any]:
        """The bag's ``rosbag2_bagfile_information`` as of now."""
        meta = md.FileMeta(self.file.path, self._start if self.file.count else md.NO_START,
                           self._end, self.file.count)
        counts = {t.name: c for t, c in zip(self.topics, self.counts, strict=True)}
        return md.bag_metadata(self.topics, counts, [meta])

    def close(self) -> None:
        """Write the last chunk, the summary and footer, and ``metadata.yaml``; idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._flush_chunk()
            while self._futures:
                self._drain_one()
            self._write_end()
            self._stream.close()
            md.write_metadata_file(self.directory, self.metadata())
        finally:
            if self._pool is not None:
                self._pool.shutdown(wait=True)
            if not self._stream.closed:
                self._stream.close()

    def _write_end(self) -> None:
        from mcap.data_stream import RecordBuilder
        from mcap.opcode import Opcode
        from mcap.records import (
            DataEnd,
            Footer,
            Metadata,
            MetadataIndex,
            Statistics,
            SummaryOffset,
        )

        stream = self._stream
        builder = RecordBuilder()
        meta_offset = stream.tell()
        Metadata(name='rosbag2',
                 metadata={'serialized_metadata': md.dump(self.metadata())}).write(builder)
        meta_length = builder.count
        DataEnd(data_section_crc=0).write(builder)
        stream.write(builder.end())

        summary_start = stream.tell()
        summary = RecordBuilder()
        offsets = []

        def group(opcode: Any, records: Sequence[Any]) -> None:
            start = summary.count
            for record in records:
                record.write(summary)
            if records:
                offsets.append(SummaryOffset(group_opcode=opcode,
                                             group_start=summary_start + start,
                                             group_length=summary.count - start))

        total = self.file.count
        stats = Statistics(
            message_count=total, schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=0, metadata_count=1,
            chunk_count=len(self._chunk_indexes),
            message_start_time=self._start if total else 0,
            message_end_time=self._end if total else 0,
            channel_message_counts={i + 1: c for i, c in enumerate(self.counts)})
        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [stats])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.METADATA_INDEX, [MetadataIndex(offset=meta_offset, length=meta_length,
                                                    name='rosbag2')])
        summary_offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        crc = zlib.crc32(data)
        crc = zlib.crc32(struct.pack('<BQQQ', Opcode.FOOTER, 8 + 8 + 4, summary_start,
                                     summary_offset_start), crc)
        stream.write(data)
        footer = RecordBuilder()
        Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
               summary_crc=crc).write(footer)
        stream.write(footer.end() + MAGIC)

    def __enter__(self) -> BlockBagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
