"""Open a bag (rosbag2 directory with MCAP storage, or a bare ``.mcap`` file) for reading.

Reads bags of this package's writer, of rosbag2 (``mcap`` storage plugin) and of ``rosbags``
(``rosbags.rosbag2.Writer`` with ``StoragePlugin.MCAP``), through the ``mcap`` library. Every
problem with the input (missing, empty, truncated, corrupt, not an MCAP file, not the ``ros2``
profile, unsupported storage or compression) raises :class:`BagError` with a one-line message;
a truncated file points to ``agvpm bag recover``.
"""

from __future__ import annotations

import dataclasses
import heapq
import io
import os
import pathlib
import re
from collections.abc import Iterable, Iterator
from typing import Any

import yaml
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema, Statistics
from mcap.stream_reader import StreamReader, breakup_chunk

from agvpm_bringup.tools.bagio import metadata as md
from agvpm_bringup.tools.bagio.errors import BagError
from agvpm_bringup.tools.bagio.msgdef import split_type_name
from agvpm_bringup.tools.bagio.qos import parse_profiles

MAGIC = b'\x89MCAP0\r\n'
FOOTER_AND_MAGIC = 1 + 8 + 20 + 8
_FOREIGN_MAGIC = {b'SQLite format 3\x00': 'an sqlite3 (.db3) bag; only MCAP storage is supported',
                  b'#ROSBAG V2.0': 'a ROS 1 bag'}


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def normal_type_name(name: str) -> str:
    """``pkg/Name`` or ``pkg/msg/Name`` -> ``pkg/msg/Name`` (names that do not parse: as given)."""
    try:
        pkg, namespace, short = split_type_name(name)
    except ValueError:
        return name
    return f'{pkg}/{namespace}/{short}'


@dataclasses.dataclass
class TopicInfo:
    """A topic of a bag: its metadata and message count over all files."""

    meta: md.TopicMeta
    count: int = 0
    conflict: str = ''  # non-empty when channels of this topic disagree on the type


@dataclasses.dataclass
class FileInfo:
    """One MCAP file of a bag, from its summary (or from a scan when it has none)."""

    path: pathlib.Path
    size: int
    profile: str
    library: str
    complete: bool
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    channel_counts: dict[int, int]
    message_count: int
    start_ns: int
    end_ns: int
    chunk_count: int
    compression: set[str]
    rosbag2: dict[str, Any] | None
    problem: str = ''  # why the file is not complete


def _check_magic(path: pathlib.Path, head: bytes) -> None:
    if not head:
        raise BagError(f'{path}: empty file')
    if head[:8] != MAGIC:
        for magic, what in _FOREIGN_MAGIC.items():
            if head.startswith(magic):
                raise BagError(f'{path}: {what}')
        raise BagError(f'{path}: not an MCAP file (wrong magic)')


@dataclasses.dataclass
class ScanResult:
    """What a linear scan of a (possibly truncated) MCAP file found, up to its first defect."""

    header: Header | None
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    messages: list[Message]
    metadata: list[Metadata]
    chunks: int
    compression: set[str]
    footer: bool
    stopped: str  # '' when the scan reached the footer, else why it stopped
    good_bytes: int  # offset of the end of the last complete record


def scan(path: pathlib.Path) -> ScanResult:
    """Read every complete, valid record of an MCAP file in file order, stopping at the first
    incomplete or corrupt one (a chunk is taken whole or not at all; CRCs are checked).

    Raises
    ------
    BagError
        When the file cannot be opened or does not start like an MCAP file.
    """
    res = ScanResult(None, {}, {}, [], [], 0, set(), False, '', 0)
    try:
        f = open(path, 'rb')
    except OSError as exc:
        raise BagError(f'{path}: {exc.strerror}') from None
    with f:
        _check_magic(path, f.read(16))
        f.seek(0)
        reader = StreamReader(f, emit_chunks=True, validate_crcs=False,
                              record_size_limit=os.path.getsize(path))
        records = reader.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except (McapError, ValueError, EOFError, OSError, MemoryError) as exc:
                res.stopped = _first_line(exc) if not isinstance(exc, McapError) or str(exc) \
                    else 'end of data inside a record'
                break
            except Exception as exc:  # noqa: BLE001  (a corrupt record can fail anywhere)
                res.stopped = f'{type(exc).__name__}: {_first_line(exc)}'
                break
            if isinstance(record, Chunk):
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except Exception as exc:  # noqa: BLE001
                    res.stopped = f'corrupt chunk ({_first_line(exc)})'
                    break
                res.chunks += 1
                res.compression.add(record.compression or 'none')
                items: Iterable[Any] = inner
            else:
                items = [record]
            for item in items:
                if isinstance(item, Header):
                    res.header = item
                elif isinstance(item, Schema):
                    res.schemas.setdefault(item.id, item)
                elif isinstance(item, Channel):
                    res.channels.setdefault(item.id, item)
                elif isinstance(item, Message):
                    res.messages.append(item)
                elif isinstance(item, Metadata):
                    res.metadata.append(item)
                elif isinstance(item, Footer):
                    res.footer = True
            res.good_bytes = f.tell()
            if res.footer:
                break
    if not res.footer and not res.stopped:
        res.stopped = 'no footer'
    return res


def _rosbag2_record(records: Iterable[Metadata]) -> dict[str, Any] | None:
    found = None
    for rec in records:
        if rec.name == 'rosbag2' and 'serialized_metadata' in rec.metadata:
            try:
                value = yaml.safe_load(rec.metadata['serialized_metadata'])
            except yaml.YAMLError:
                continue
            if isinstance(value, dict):
                found = value
    return found


def read_file_info(path: pathlib.Path, allow_truncated: bool = False) -> FileInfo:
    """Summary of one MCAP file; a file without a valid footer and summary is truncated.

    Parameters
    ----------
    path : pathlib.Path
        The ``.mcap`` file.
    allow_truncated : bool
        Describe a truncated file from a linear scan (``complete`` False) instead of raising.

    Raises
    ------
    BagError
        Missing, empty, foreign, corrupt or (unless allowed) truncated file.
    """
    try:
        size = path.stat().st_size
        f = open(path, 'rb')
    except FileNotFoundError:
        raise BagError(f'{path}: no such file') from None
    except OSError as exc:
        raise BagError(f'{path}: {exc.strerror}') from None
    with f:
        _check_magic(path, f.read(16))
        problem = ''
        f.seek(0)
        try:
            reader = SeekingReader(f, validate_crcs=True)
            header = reader.get_header()
        except Exception as exc:  # noqa: BLE001
            raise BagError(f'{path}: corrupt MCAP header ({_first_line(exc)})') from None
        summary = None
        if size < 8 + FOOTER_AND_MAGIC:
            problem = 'no footer'
        else:
            f.seek(-8, io.SEEK_END)
            if f.read(8) != MAGIC:
                problem = 'no footer'
            else:
                try:
                    summary = reader.get_summary()
                    if summary is None:
                        problem = 'no summary section'
                except Exception as exc:  # noqa: BLE001
                    problem = f'corrupt footer or summary ({_first_line(exc)})'
        if header.profile != 'ros2':
            profile = header.profile or '(none)'
            raise BagError(f'{path}: MCAP profile {profile!r}, not a ROS 2 bag (profile ros2)')
        if summary is not None and summary.statistics is not None:
            stats: Statistics = summary.statistics
            try:
                meta_records = list(reader.iter_metadata())
            except Exception:  # noqa: BLE001
                meta_records = []
            compression = {c.compression or 'none' for c in summary.chunk_indexes}
            return FileInfo(path, size, header.profile, header.library, True, summary.schemas,
                            summary.channels, dict(stats.channel_message_counts),
                            stats.message_count, stats.message_start_time,
                            stats.message_end_time, stats.chunk_count, compression,
                            _rosbag2_record(meta_records))
        if not problem:
            problem = 'no statistics record'
    # No usable summary: scan (also the way to tell a truncated file from a corrupt one).
    res = scan(path)
    if not allow_truncated:
        if not res.footer:
            raise BagError(f'{path}: truncated ({res.stopped}; the recorder did not finish '
                           f'it); run: agvpm bag recover {path.parent}')
        if res.stopped:
            raise BagError(f'{path}: corrupt ({res.stopped})')
    counts: dict[int, int] = {}
    for m in res.messages:
        counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
    times = [m.log_time for m in res.messages]
    return FileInfo(path, size, header.profile, header.library, res.footer and not res.stopped,
                    res.schemas, res.channels, counts, len(res.messages),
                    min(times, default=0), max(times, default=0), res.chunks, res.compression,
                    _rosbag2_record(res.metadata), problem=res.stopped or problem)


def file_order(path: pathlib.Path) -> tuple[int, str]:
    """Sort key of a bag's storage files: the number of ``<name>_<i>.mcap``, then the name."""
    match = re.search(r'_(\d+)\.mcap$', path.name)
    return (int(match.group(1)) if match else -1, path.name)


def bag_files(path: pathlib.Path) -> tuple[list[pathlib.Path], dict[str, Any] | None]:
    """The storage files of a bag path and its ``metadata.yaml`` mapping (None if absent).

    Raises
    ------
    BagError
        Missing path, unsupported storage or compression, files named but missing.
    """
    if not path.exists():
        raise BagError(f'{path}: no such file or directory')
    if path.is_file():
        return [path], None
    meta_path = path / md.METADATA_FILE
    if meta_path.exists():
        info = md.read_metadata_file(path)
        storage = info.get('storage_identifier')
        if storage != md.STORAGE_IDENTIFIER:
            raise BagError(f'{path}: storage {storage!r} is not supported (only mcap)')
        mode = str(info.get('compression_mode') or '').lower()
        if mode not in ('', 'none'):
            raise BagError(f'{path}: rosbag2 {mode} compression is not supported '
                           '(MCAP chunk compression is)')
        files = [path / pathlib.PurePath(str(p)).name for p in info['relative_file_paths']]
        missing = [f.name for f in files if not f.exists()]
        if missing:
            raise BagError(f'{path}: files named in metadata.yaml are missing: '
                           + ', '.join(missing))
        if not files:
            raise BagError(f'{path}: metadata.yaml names no storage file')
        # A split bag whose recorder was killed: metadata.yaml of the last split, and a newer
        # file it does not list.
        unlisted = sorted({p.name for p in path.glob('*.mcap')} - {f.name for f in files})
        if unlisted:
            raise BagError(f'{path}: metadata.yaml does not list {", ".join(unlisted)} (the '
                           f'recorder did not finish); run: agvpm bag recover {path}')
        return files, info
    files = sorted(path.glob('*.mcap'), key=file_order)
    if not files:
        if list(path.glob('*.db3')):
            raise BagError(f'{path}: an sqlite3 (.db3) bag; only MCAP storage is supported')
        raise BagError(f'{path}: not a bag (no metadata.yaml and no .mcap file)')
    return files, None


class Bag:
    """A bag opened for reading.

    Parameters
    ----------
    path : path
        Bag directory or ``.mcap`` file.
    allow_truncated : bool
        Describe truncated files from a scan instead of raising (for ``bag info``).

    Attributes
    ----------
    files : list of FileInfo
    topics : dict
        ``{topic name: TopicInfo}`` in first-seen order.
    metadata : dict or None
        The ``metadata.yaml`` mapping when the bag has one.
    """

    def __init__(self, path: str | os.PathLike[str], allow_truncated: bool = False) -> None:
        self.path = pathlib.Path(path)
        paths, self.metadata = bag_files(self.path)
        self.files = [read_file_info(p, allow_truncated) for p in paths]
        self.topics: dict[str, TopicInfo] = {}
        for info in self.files:
            for cid, ch in info.channels.items():
                schema = info.schemas.get(ch.schema_id)
                type_name = normal_type_name(schema.name) if schema else ''
                try:
                    qos = parse_profiles(ch.metadata.get('offered_qos_profiles', ''))
                except (ValueError, yaml.YAMLError):
                    qos = []
                meta = md.TopicMeta(
                    ch.topic, type_name,
                    schema.data.decode('utf-8', 'replace') if schema else '',
                    qos, ch.metadata.get('topic_type_hash', ''), ch.message_encoding,
                    schema.encoding if schema else '')
                topic = self.topics.setdefault(ch.topic, TopicInfo(meta))
                if topic.meta.type != type_name and not topic.conflict:
                    topic.conflict = f'recorded as {topic.meta.type} and as {type_name}'
                topic.count += info.channel_counts.get(cid, 0)

    @property
    def message_count(self) -> int:
        return sum(f.message_count for f in self.files)

    @property
    def start_ns(self) -> int:
        """First log time [ns since epoch] (0 for an empty bag)."""
        return min((f.start_ns for f in self.files if f.message_count), default=0)

    @property
    def end_ns(self) -> int:
        """Last log time [ns since epoch] (0 for an empty bag)."""
        return max((f.end_ns for f in self.files if f.message_count), default=0)

    @property
    def complete(self) -> bool:
        return all(f.complete for f in self.files)

    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None
                 ) -> Iterator[tuple[str, int, int, bytes]]:
        """``(topic, log_time_ns, publish_time_ns, data)`` in log-time order over all files.

        Raises
        ------
        BagError
            When a chunk turns out corrupt while reading.
        """
        wanted = None if topics is None else set(topics)
        iters = [self._file_messages(f, wanted, start_ns) for f in self.files]
        if len(iters) == 1:
            yield from iters[0]
        else:
            yield from heapq.merge(*iters, key=lambda m: m[1])

    def _file_messages(self, info: FileInfo, topics: set[str] | None, start_ns: int | None
                       ) -> Iterator[tuple[str, int, int, bytes]]:
        if not info.complete:
            res = scan(info.path)
            for m in sorted(res.messages, key=lambda m: m.log_time):
                ch = res.channels.get(m.channel_id)
                if ch is None or (topics is not None and ch.topic not in topics):
                    continue
                if start_ns is None or m.log_time >= start_ns:
                    yield ch.topic, m.log_time, m.publish_time, bytes(m.data)
            return
        # Chunks without a CRC (rosbag2's and rosbags' default) can hide damage from the
        # record parser; reading all of a file's messages, the count must match its summary.
        expected = None
        if start_ns is None or start_ns <= info.start_ns:
            expected = sum(n for cid, n in info.channel_counts.items()
                           if cid in info.channels
                           and (topics is None or info.channels[cid].topic in topics))
        got = 0
        try:
            with open(info.path, 'rb') as f:
                reader = SeekingReader(f, validate_crcs=True)
                for _schema, channel, message in reader.iter_messages(
                        topics=None if topics is None else sorted(topics),
                        start_time=start_ns, log_time_order=True):
                    got += 1
                    yield channel.topic, message.log_time, message.publish_time, \
                        bytes(message.data)
        except OSError as exc:
            raise BagError(f'{info.path}: {exc.strerror}') from None
        except Exception as exc:  # noqa: BLE001  (mcap, zstd, lz4, struct errors)
            raise BagError(f'{info.path}: corrupt ({_first_line(exc)})') from None
        if expected is not None and got != expected:
            raise BagError(f'{info.path}: corrupt (read {got} of the {expected} messages its '
                           'summary lists)')
