"""Rewrite a truncated MCAP file (recorder killed, power lost) into a complete one.

The file is scanned record by record (:func:`.reader.scan`): everything up to the first
incomplete or corrupt record is kept, a chunk whole or not at all (its CRC is checked). The
kept schemas, channels, messages and metadata are written to a new file with the ``mcap``
Writer (summary, indexes, Statistics, footer); the original is kept beside it as
``<name>.mcap.truncated``. Then ``metadata.yaml`` of the bag directory is rebuilt from the
summaries of all its files.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib

from mcap.writer import CompressionType, IndexType, Writer

from agvpm_bringup.tools.bagio import metadata as md
from agvpm_bringup.tools.bagio.errors import BagError
from agvpm_bringup.tools.bagio.reader import (
    FileInfo, file_order, normal_type_name, read_file_info, scan)
from agvpm_bringup.tools.bagio.qos import parse_profiles

BACKUP_SUFFIX = '.truncated'


@dataclasses.dataclass
class FileRecovery:
    """Outcome for one file: kept messages, messages without a channel, why the scan stopped."""

    path: pathlib.Path
    recovered: bool  # False: the file was complete, left alone
    messages: int
    orphans: int = 0
    stopped: str = ''
    backup: pathlib.Path | None = None


def _topics_and_files(infos: list[FileInfo]) -> tuple[list[md.TopicMeta], dict[str, int],
                                                      list[md.FileMeta]]:
    topics: dict[str, md.TopicMeta] = {}
    counts: dict[str, int] = {}
    files = []
    for info in infos:
        for cid, ch in info.channels.items():
            schema = info.schemas.get(ch.schema_id)
            if ch.topic not in topics:
                try:
                    qos = parse_profiles(ch.metadata.get('offered_qos_profiles', ''))
                except ValueError:
                    qos = []
                topics[ch.topic] = md.TopicMeta(
                    ch.topic, normal_type_name(schema.name) if schema else '',
                    schema.data.decode('utf-8', 'replace') if schema else '', qos,
                    ch.metadata.get('topic_type_hash', ''), ch.message_encoding,
                    schema.encoding if schema else '')
            counts[ch.topic] = counts.get(ch.topic, 0) + info.channel_counts.get(cid, 0)
        start, end = (info.start_ns, info.end_ns) if info.message_count else (md.NO_START, 0)
        files.append(md.FileMeta(info.path.name, start, end, info.message_count))
    return list(topics.values()), counts, files


def recover_file(path: pathlib.Path) -> FileRecovery:
    """Make ``path`` a complete MCAP file if it is not one (see module docstring).

    Raises
    ------
    BagError
        When the file is not an MCAP file at all or cannot be rewritten.
    """
    try:
        info = read_file_info(path)
        return FileRecovery(path, False, info.message_count)
    except BagError as exc:
        if 'truncated' not in str(exc) and 'corrupt' not in str(exc):
            raise
    res = scan(path)
    if res.header is None:
        raise BagError(f'{path}: no MCAP header; nothing to recover')
    tmp = path.with_name(path.name + '.recovering')
    backup = path.with_name(path.name + BACKUP_SUFFIX)
    orphans = 0
    try:
        with open(tmp, 'wb') as f:
            writer = Writer(f, compression=CompressionType.ZSTD, index_types=IndexType.ALL,
                            enable_crcs=True)
            writer.start(profile=res.header.profile,
                         library=f'{res.header.library} (recovered by agvpm bag recover)')
            schema_ids: dict[int, int] = {}
            for old_id, schema in res.schemas.items():
                schema_ids[old_id] = writer.register_schema(schema.name, schema.encoding,
                                                            schema.data)
            channel_ids: dict[int, int] = {}
            for old_id, ch in res.channels.items():
                channel_ids[old_id] = writer.register_channel(
                    ch.topic, ch.message_encoding, schema_ids.get(ch.schema_id, 0),
                    dict(ch.metadata))
            kept = 0
            for m in res.messages:
                cid = channel_ids.get(m.channel_id)
                if cid is None:
                    orphans += 1
                    continue
                writer.add_message(cid, m.log_time, bytes(m.data), m.publish_time, m.sequence)
                kept += 1
            for rec in res.metadata:
                if rec.name != 'rosbag2':
                    writer.add_metadata(rec.name, dict(rec.metadata))
            # The rosbag2 record carries the metadata version that rosbag2 needs to parse the
            # QoS strings of the channels; describe what this file now holds.
            counts: dict[int, int] = {}
            for m in res.messages:
                if m.channel_id in channel_ids:
                    counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
            times = [m.log_time for m in res.messages if m.channel_id in channel_ids]
            stub = FileInfo(path, 0, res.header.profile, res.header.library, True,
                            res.schemas, res.channels, counts, kept, min(times, default=0),
                            max(times, default=0), 0, set(), None)
            topics, tcounts, files = _topics_and_files([stub])
            writer.add_metadata('rosbag2', {'serialized_metadata': md.dump(
                md.bag_metadata(topics, tcounts, files))})
            writer.finish()
            f.flush()
            os.fsync(f.fileno())
        os.replace(path, backup)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise BagError(f'{path}: cannot rewrite ({exc.strerror})') from None
    return FileRecovery(path, True, kept, orphans, res.stopped, backup)


def rebuild_metadata(directory: pathlib.Path) -> dict[str, object]:
    """Write ``metadata.yaml`` of a bag directory from the summaries of its ``.mcap`` files."""
    files = sorted(directory.glob('*.mcap'), key=file_order)
    if not files:
        raise BagError(f'{directory}: no .mcap file')
    infos = [read_file_info(p) for p in files]
    topics, counts, fmeta = _topics_and_files(infos)
    distro = next((str(i.rosbag2.get('ros_distro')) for i in infos
                   if i.rosbag2 and i.rosbag2.get('ros_distro')), 'jazzy')
    info = md.bag_metadata(topics, counts, fmeta, distro)
    md.write_metadata_file(directory, info)
    return info


def recover(path: str | os.PathLike[str]) -> list[FileRecovery]:
    """Recover every truncated file of a bag directory (or one ``.mcap`` file), then rebuild
    ``metadata.yaml`` of the directory.

    Raises
    ------
    BagError
        Missing path, no MCAP file, a file that cannot be recovered.
    """
    path = pathlib.Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such file or directory')
    if path.is_file():
        results = [recover_file(path)]
        directory = path.parent
        if (directory / md.METADATA_FILE).exists():
            rebuild_metadata(directory)
        return results
    files = sorted(path.glob('*.mcap'), key=file_order)
    if not files:
        raise BagError(f'{path}: no .mcap file to recover')
    results = [recover_file(p) for p in files]
    rebuild_metadata(path)
    return results
