"""``metadata.yaml`` of a rosbag2 bag directory (format version 9, as rosbag2 Jazzy writes).

Keys and their meaning follow ``rosbag2_storage/yaml.hpp`` (``convert<BagMetadata>``):
``version``, ``storage_identifier``, ``duration.nanoseconds`` (last minus first receive time),
``starting_time.nanoseconds_since_epoch`` (first receive time), ``message_count``,
``topics_with_message_count`` (``topic_metadata``: ``name``, ``type``,
``serialization_format``, ``offered_qos_profiles`` (a sequence in v9),
``type_description_hash``; ``message_count``), ``compression_format`` and ``compression_mode``
(both empty: MCAP compresses its chunks itself, which is not rosbag2 file/message
compression), ``relative_file_paths``, ``files`` (``path``, ``starting_time``, ``duration``,
``message_count``), ``custom_data``, ``ros_distro``.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
from typing import Any

import yaml

from agvpm_bringup.tools.bagio.errors import BagError

VERSION = 9
STORAGE_IDENTIFIER = 'mcap'
METADATA_FILE = 'metadata.yaml'
# rosbag2's starting time of a bag without messages (time_point::max()).
NO_START = 9223372036854775807


@dataclasses.dataclass
class TopicMeta:
    """One recorded topic.

    Attributes
    ----------
    name : str
        Topic name, e.g. ``/platform/command``.
    type : str
        ``pkg/msg/Name``.
    definition : str
        Full ``ros2msg`` schema text (see :mod:`.msgdef`).
    qos : list of dict
        Offered QoS profiles of the publishers seen when recording began (see :mod:`.qos`).
    type_hash : str
        RIHS01 type description hash ('' when unknown).
    encoding : str
        Message encoding, ``cdr``.
    schema_encoding : str
        ``ros2msg`` (or ``ros2idl`` in bags of other writers).
    """

    name: str
    type: str
    definition: str = ''
    qos: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    type_hash: str = ''
    encoding: str = 'cdr'
    schema_encoding: str = 'ros2msg'


@dataclasses.dataclass
class FileMeta:
    """One storage file of a bag: name, first/last log time [ns since epoch], message count."""

    path: str
    start_ns: int = NO_START
    end_ns: int = 0
    count: int = 0

    def add(self, log_time_ns: int) -> None:
        """Account for one message logged at ``log_time_ns``."""
        self.count += 1
        self.start_ns = min(self.start_ns, log_time_ns)
        self.end_ns = max(self.end_ns, log_time_ns)


def _span(start_ns: int, end_ns: int, count: int) -> tuple[int, int]:
    if count == 0:
        return NO_START, 0
    return start_ns, max(0, end_ns - start_ns)


def bag_metadata(topics: list[TopicMeta], counts: dict[str, int], files: list[FileMeta],
                 ros_distro: str = 'jazzy') -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping (also the MCAP ``serialized_metadata``).

    Parameters
    ----------
    topics : list of TopicMeta
        Every topic of the bag, in channel order.
    counts : dict
        Messages per topic name, over all files.
    files : list of FileMeta
        The storage files, in order.
    ros_distro : str
        Written as ``ros_distro``.
    """
    total = sum(f.count for f in files)
    start = min((f.start_ns for f in files if f.count), default=NO_START)
    end = max((f.end_ns for f in files if f.count), default=0)
    start, dur = _span(start, end, total)
    file_entries = []
    for f in files:
        f_start, f_dur = _span(f.start_ns, f.end_ns, f.count)
        file_entries.append({'path': f.path,
                             'starting_time': {'nanoseconds_since_epoch': f_start},
                             'duration': {'nanoseconds': f_dur},
                             'message_count': f.count})
    return {
        'version': VERSION,
        'storage_identifier': STORAGE_IDENTIFIER,
        'duration': {'nanoseconds': dur},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': total,
        'topics_with_message_count': [
            {'topic_metadata': {'name': t.name, 'type': t.type,
                                'serialization_format': t.encoding,
                                'offered_qos_profiles': t.qos,
                                'type_description_hash': t.type_hash},
             'message_count': int(counts.get(t.name, 0))}
            for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f.path for f in files],
        'files': file_entries,
        'custom_data': None,
        'ros_distro': ros_distro,
    }


def dump(info: dict[str, Any]) -> str:
    """YAML text of a ``rosbag2_bagfile_information`` mapping (block style, key order kept)."""
    return yaml.safe_dump(info, sort_keys=False, default_flow_style=False)


def write_metadata_file(directory: pathlib.Path, info: dict[str, Any]) -> None:
    """Write ``<directory>/metadata.yaml`` atomically (temporary file, fsync, rename)."""
    path = directory / METADATA_FILE
    tmp = directory / (METADATA_FILE + '.tmp')
    text = dump({'rosbag2_bagfile_information': info})
    with open(tmp, 'w', encoding='utf-8') as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read_metadata_file(directory: pathlib.Path) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of a bag directory.

    Raises
    ------
    BagError
        When the file is missing, not YAML, or lacks the keys a reader needs.
    """
    path = directory / METADATA_FILE
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
    except FileNotFoundError:
        raise BagError(f'{path}: no such file') from None
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise BagError(f'{path}: not readable rosbag2 metadata ({detail})') from None
    info = data.get('rosbag2_bagfile_information') if isinstance(data, dict) else None
    if not isinstance(info, dict):
        raise BagError(f'{path}: no rosbag2_bagfile_information mapping')
    for key in ('version', 'storage_identifier', 'relative_file_paths'):
        if key not in info:
            raise BagError(f'{path}: metadata lacks {key!r}')
    if not isinstance(info['relative_file_paths'], list):
        raise BagError(f'{path}: relative_file_paths is not a list')
    return info
