"""Write a rosbag2-style bag directory with MCAP storage, safe against a killed recorder.

Records are written by the ``mcap`` library's :class:`mcap.writer.Writer` rather than by hand:
it is the reference implementation of the record layouts, CRCs, message and chunk indexes,
summary and summary offsets that rosbag2 (through the C++ library of the same project),
Foxglove and ``rosbags`` read, so a hand-written encoder would only be a second place for the
byte layout to go wrong. Its public :meth:`~mcap.writer.Writer.flush` closes the chunk in
progress, which is all that bounding chunks in time needs.

Durability: a chunk is closed when it holds ``chunk_bytes`` of data or when its first message
is ``chunk_interval`` s old (checked on every write and on :meth:`BagWriter.tick`, which the
recorder calls at least every 0.1 s), then the file is flushed to the operating system and a
helper thread fsyncs it. A SIGKILL therefore loses at most the open chunk (data already
flushed sits in the page cache); a power loss at most the open chunk plus the one whose fsync
was under way. The file then lacks its summary and footer; :mod:`.recover` rebuilds them.
"""

from __future__ import annotations

import os
import pathlib
import threading
import time
from typing import IO, Any

from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, IndexType, Writer

from agvpm_bringup.tools.bagio import metadata as md
from agvpm_bringup.tools.bagio.errors import BagError
from agvpm_bringup.tools.bagio.qos import dump_profiles

LIBRARY = f'agvpm-bagio/0.1; {LIBRARY_IDENTIFIER}'
# Bytes a Message record adds to its payload: opcode, length, channel, sequence, two times.
_MESSAGE_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8


class _Syncer:
    """fsync a file descriptor in a helper thread, coalescing requests."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._fd: int | None = None
        self._stop = False
        self.errors = 0
        self._thread = threading.Thread(target=self._run, name='bag-fsync', daemon=True)
        self._thread.start()

    def request(self, fd: int) -> None:
        with self._lock:
            self._fd = fd
        self._wake.set()

    def forget(self) -> None:
        """Drop a pending request (its file is about to be closed and synced synchronously)."""
        with self._lock:
            self._fd = None

    def _run(self) -> None:
        while True:
            self._wake.wait()
            self._wake.clear()
            with self._lock:
                if self._stop:
                    return
                fd, self._fd = self._fd, None
            # Outside the lock, so that a request never waits for the disk. Should the file be
            # closed meanwhile, fsync fails with EBADF (counted) or syncs whichever file got
            # the descriptor number: both harmless, the closing side synced its file itself.
            if fd is not None:
                try:
                    os.fsync(fd)
                except OSError:
                    self.errors += 1

    def stop(self) -> None:
        with self._lock:
            self._stop = True
            self._fd = None
        self._wake.set()
        self._thread.join(timeout=5.0)


class BagWriter:
    """A rosbag2 bag directory being written (see the module and package docstrings).

    Parameters
    ----------
    directory : path
        Bag directory; created, and it must not exist or be empty. Files are named
        ``<directory name>_<i>.mcap``.
    split_size : int
        Start a new file once the current one holds this many bytes (0: never) [B].
    split_duration : float
        Start a new file before a message logged this long after the file's first (0: never)
        [s].
    chunk_bytes : int
        Close a chunk once its messages hold this many bytes [B].
    chunk_interval : float
        Close a chunk once its first message is this old [s].
    fsync : bool
        fsync the file after every chunk (in a helper thread) and at close.
    ros_distro : str
        Written to the metadata.
    """

    def __init__(self, directory: str | os.PathLike[str], *, split_size: int = 0,
                 split_duration: float = 0.0, chunk_bytes: int = 1 << 20,
                 chunk_interval: float = 0.5, fsync: bool = True,
                 ros_distro: str = 'jazzy') -> None:
        self.directory = pathlib.Path(directory)
        if self.directory.exists() and (not self.directory.is_dir()
                                        or any(self.directory.iterdir())):
            raise BagError(f'{self.directory} exists and is not an empty directory')
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagError(f'cannot create {self.directory}: {exc.strerror}') from None
        self.name = self.directory.name
        self.split_size = int(split_size)
        self.split_duration_ns = int(split_duration * 1e9)
        self.chunk_bytes = int(chunk_bytes)
        self.chunk_interval = float(chunk_interval)
        self.ros_distro = ros_distro
        self.topics: list[md.TopicMeta] = []
        self.counts: dict[str, int] = {}
        self.files: list[md.FileMeta] = []
        self._syncer = _Syncer() if fsync else None
        self._stream: IO[bytes] | None = None
        self._mcap: Writer | None = None
        self._closed = False
        self._open_file()

    # -- files -----------------------------------------------------------------------------

    @property
    def current_path(self) -> pathlib.Path:
        """Path of the file being written."""
        return self.directory / self.files[-1].path

    def _open_file(self) -> None:
        meta = md.FileMeta(f'{self.name}_{len(self.files)}.mcap')
        try:
            self._stream = open(self.directory / meta.path, 'wb')
        except OSError as exc:
            raise BagError(f'cannot create {self.directory / meta.path}: {exc.strerror}') \
                from None
        self._mcap = Writer(self._stream, chunk_size=1 << 62, compression=CompressionType.ZSTD,
                            index_types=IndexType.ALL, repeat_channels=True,
                            repeat_schemas=True, use_chunking=True, use_statistics=True,
                            use_summary_offsets=True, enable_crcs=True)
        self._mcap.start(profile='ros2', library=LIBRARY)
        self.files.append(meta)
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: list[int] = []
        for topic in self.topics:
            self._register(topic)
        self._chunk_bytes = 0
        self._chunk_started: float | None = None

    def _register(self, topic: md.TopicMeta) -> None:
        assert self._mcap is not None
        schema_id = self._schema_ids.get(topic.type)
        if schema_id is None:
            schema_id = self._mcap.register_schema(topic.type, topic.schema_encoding,
                                                   topic.definition.encode('utf-8'))
            self._schema_ids[topic.type] = schema_id
        channel_meta = {'offered_qos_profiles': dump_profiles(topic.qos),
                        'topic_type_hash': topic.type_hash}
        self._channel_ids.append(self._mcap.register_channel(
            topic.name, topic.encoding, schema_id, channel_meta))

    def _close_file(self) -> None:
        assert self._mcap is not None and self._stream is not None
        self._mcap.flush()
        self._mcap.add_metadata('rosbag2', {'serialized_metadata': md.dump(self.metadata())})
        self._mcap.finish()
        self._stream.flush()
        if self._syncer is not None:
            self._syncer.forget()
            os.fsync(self._stream.fileno())
        self._stream.close()
        self._stream = None
        self._mcap = None

    def _split(self) -> None:
        self._close_file()
        md.write_metadata_file(self.directory, self.metadata())
        self._open_file()

    # -- topics and messages ---------------------------------------------------------------

    def add_topic(self, topic: md.TopicMeta) -> int:
        """Register a topic (schema and channel); returns the id to pass to :meth:`write`."""
        if any(t.name == topic.name for t in self.topics):
            raise BagError(f'topic {topic.name} registered twice')
        self.topics.append(topic)
        self.counts[topic.name] = 0
        self._register(topic)
        return len(self.topics) - 1

    def write(self, topic_id: int, log_time_ns: int, publish_time_ns: int, data: bytes,
              sequence: int = 0) -> None:
        """Append one serialized message.

        Parameters
        ----------
        topic_id : int
            From :meth:`add_topic`.
        log_time_ns : int
            Receive time [ns since epoch].
        publish_time_ns : int
            Publish time [ns since epoch].
        data : bytes
            CDR-serialized message.
        sequence : int
            Publisher sequence number (stored modulo 2**32).
        """
        meta = self.files[-1]
        if (self.split_duration_ns and meta.count
                and log_time_ns - meta.start_ns >= self.split_duration_ns):
            self._split()
            meta = self.files[-1]
        assert self._mcap is not None
        self._mcap.add_message(self._channel_ids[topic_id], log_time_ns, data, publish_time_ns,
                               sequence & 0xFFFFFFFF)
        meta.add(log_time_ns)
        self.counts[self.topics[topic_id].name] += 1
        self._chunk_bytes += len(data) + _MESSAGE_OVERHEAD
        if self._chunk_started is None:
            self._chunk_started = time.monotonic()
        if self._chunk_bytes >= self.chunk_bytes:
            self.flush_chunk()

    def tick(self) -> None:
        """Close the open chunk if its first message is ``chunk_interval`` old."""
        if (self._chunk_started is not None
                and time.monotonic() - self._chunk_started >= self.chunk_interval):
            self.flush_chunk()

    def flush_chunk(self) -> None:
        """Close the open chunk, hand the file to the OS, fsync it (helper thread); split."""
        assert self._mcap is not None and self._stream is not None
        self._mcap.flush()
        self._chunk_bytes = 0
        self._chunk_started = None
        if self._syncer is not None:
            self._syncer.request(self._stream.fileno())
        if self.split_size and self._stream.tell() >= self.split_size:
            self._split()

    # -- summary ---------------------------------------------------------------------------

    @property
    def message_count(self) -> int:
        """Messages written so far, all files."""
        return sum(f.count for f in self.files)

    def metadata(self) -> dict[str, Any]:
        """The bag's ``rosbag2_bagfile_information`` as of now."""
        return md.bag_metadata(self.topics, self.counts, self.files, self.ros_distro)

    def close(self) -> None:
        """Finish the file (summary, footer) and write ``metadata.yaml``; idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._close_file()
            md.write_metadata_file(self.directory, self.metadata())
        finally:
            if self._syncer is not None:
                self._syncer.stop()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
