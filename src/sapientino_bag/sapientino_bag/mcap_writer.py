"""The MCAP writer: a rosbag2-compatible bag folder (``metadata.yaml`` + ``<name>_<i>.mcap``).

No ROS here (message bytes arrive already CDR-serialized). Each file is what rosbag2's MCAP
storage plugin writes: profile ``ros2``; one schema per type with encoding ``ros2msg`` and the
complete definition text; one channel per topic with message encoding ``cdr`` and metadata
``offered_qos_profiles`` (YAML) and ``topic_type_hash`` (RIHS01); chunks (zstd) with message
indexes, statistics, chunk/metadata indexes and summary offsets; a ``rosbag2`` metadata record
holding the bag's metadata as ``serialized_metadata``. ``log_time`` is the receive time and
``publish_time`` the source time, both in nanoseconds since the Unix epoch.

Every chunk reaches the OS as soon as it is complete, and an open chunk is closed after
``chunk_interval`` seconds, so a recorder killed with SIGKILL loses at most that much
(:mod:`sapientino_bag.recover` rebuilds the rest).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, IndexType, Writer

from sapientino_bag.errors import BagError
from sapientino_bag.message_definition import full_definition, type_description_hash
from sapientino_bag.metadata import (BagMetadata, FileInformation, TopicInformation,
                                     write_metadata)
from sapientino_bag.qos_profile import QosProfile, dump_profiles

PROFILE = 'ros2'
LIBRARY = f'sapientino_bag/0.1.0 ({LIBRARY_IDENTIFIER})'
MESSAGE_ENCODING = 'cdr'
# libmcap's default chunk size, which `ros2 bag record -s mcap` uses.
DEFAULT_CHUNK_SIZE = 768 * 1024
COMPRESSIONS = {'zstd': CompressionType.ZSTD, 'none': CompressionType.NONE}


@dataclass
class TopicSpec:
    """What a channel records about a topic: name, type and the publishers' offered QoS."""

    name: str
    type: str
    offered_qos_profiles: list[QosProfile] = field(default_factory=list)
    type_description_hash: str = ''

    @property
    def latched(self) -> bool:
        """Every publisher offered transient-local durability (the map, the task)."""
        offers = self.offered_qos_profiles
        return bool(offers) and all(p.latched for p in offers)


class _UnbufferedFile:
    """A write-only file whose every write reaches the OS at once (chunks survive SIGKILL)."""

    def __init__(self, path: Path):
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self.size = 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            written = os.write(self._fd, view)
            view = view[written:]
        self.size += len(data)
        return len(data)

    def tell(self) -> int:
        return self.size

    def flush(self) -> None:
        pass

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


class _McapFile:
    """One ``.mcap`` file of a bag, with its own schemas, channels and counts."""

    def __init__(self, path: Path, compression: str, chunk_size: int):
        self.path = path
        self.stream = _UnbufferedFile(path)
        self.writer = Writer(self.stream, chunk_size=chunk_size,
                             compression=COMPRESSIONS[compression], index_types=IndexType.ALL,
                             repeat_channels=True, repeat_schemas=True, use_chunking=True,
                             use_statistics=True, use_summary_offsets=True, enable_crcs=True)
        self.writer.start(profile=PROFILE, library=LIBRARY)
        self.schema_ids: dict[str, int] = {}
        self.channel_ids: dict[str, int] = {}
        self.info = FileInformation(path=path.name)
        self.first_log_time: int | None = None
        self.last_log_time = 0

    def add_topic(self, topic: TopicSpec) -> None:
        if topic.name in self.channel_ids:
            return
        schema_id = self.schema_ids.get(topic.type)
        if schema_id is None:
            definition = full_definition(topic.type)
            schema_id = self.writer.register_schema(topic.type, definition.encoding,
                                                    definition.text.encode())
            self.schema_ids[topic.type] = schema_id
        metadata = {'offered_qos_profiles': dump_profiles(topic.offered_qos_profiles),
                    'topic_type_hash': topic.type_description_hash}
        self.channel_ids[topic.name] = self.writer.register_channel(
            topic.name, MESSAGE_ENCODING, schema_id, metadata)

    def write(self, topic: str, data: bytes, log_time: int, publish_time: int,
              sequence: int) -> None:
        self.writer.add_message(self.channel_ids[topic], log_time, data, publish_time, sequence)
        if self.first_log_time is None:
            self.first_log_time = log_time
        self.first_log_time = min(self.first_log_time, log_time)
        self.last_log_time = max(self.last_log_time, log_time)
        self.info.message_count += 1

    def close(self, bag_metadata: BagMetadata,
              records: dict[str, dict[str, str]] | None = None) -> FileInformation:
        self.writer.add_metadata('rosbag2', {'serialized_metadata': bag_metadata.dump()})
        for name, record in (records or {}).items():
            self.writer.add_metadata(name, record)
        self.writer.finish()
        self.stream.close()
        return self.info

    def finish_info(self) -> FileInformation:
        if self.first_log_time is not None:
            self.info.starting_time_ns = self.first_log_time
            self.info.duration_ns = self.last_log_time - self.first_log_time
        return self.info


class BagWriter:
    """Write a bag folder; split into ``<name>_0.mcap``, ``<name>_1.mcap``... by size or time.

    ``max_bag_size`` (bytes) and ``max_bag_duration`` (s): 0 = no split (as rosbag2). A file is
    split before a message when its size exceeds ``max_bag_size`` (so files end up at most one
    compressed chunk larger) or when the message is more than ``max_bag_duration`` after the
    file's first message.

    ``repeat_transient_local``: each new split file starts with the last message of every
    latched (transient-local) topic, like ROS 1's ``rosbag record --repeat-latched`` and
    rosbag2's ``--repeat-transient-local``: the copies keep their data, publish time and
    sequence number, and get the log time of the split (the first message of the new file),
    so a later file alone has the map and the task. :class:`BagReader` yields each copy once
    when it reads the whole series. The copies count in the file's and topic's message counts.
    ``file_metadata`` is called when each file is closed: MCAP metadata records
    (name -> string map) written into that file (the episode index, for example).
    """

    def __init__(self, folder: Path | str, *, compression: str = 'zstd',
                 max_bag_size: int = 0, max_bag_duration: float = 0.0,
                 chunk_size: int = DEFAULT_CHUNK_SIZE, chunk_interval: float = 1.0,
                 custom_data: dict[str, str] | None = None,
                 repeat_transient_local: bool = False,
                 file_metadata: Callable[[], dict[str, dict[str, str]]] | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.folder = Path(folder)
        if compression not in COMPRESSIONS:
            raise BagError(self.folder, f'compression {compression!r} is not one of '
                                        f'{sorted(COMPRESSIONS)}')
        if max_bag_size < 0 or max_bag_duration < 0 or chunk_size <= 0:
            raise BagError(self.folder, 'max_bag_size, max_bag_duration must be >= 0 and '
                                        'chunk_size > 0')
        if self.folder.exists() and (not self.folder.is_dir() or any(self.folder.iterdir())):
            raise BagError(self.folder, 'output exists and is not an empty folder')
        self.folder.mkdir(parents=True, exist_ok=True)
        self.compression = compression
        self.max_bag_size = int(max_bag_size)
        self.max_bag_duration_ns = int(max_bag_duration * 1e9)
        # A split is checked between chunks, so keep chunks well below the split size.
        self.chunk_size = min(chunk_size, max(1024, self.max_bag_size // 8)) \
            if self.max_bag_size else chunk_size
        self.chunk_interval = chunk_interval
        self.clock = clock
        self.topics: dict[str, TopicSpec] = {}
        self.counts: dict[str, int] = {}
        self.files: list[FileInformation] = []
        self.custom_data = dict(custom_data or {})
        self.repeat_transient_local = repeat_transient_local
        self.file_metadata = file_metadata
        # topic -> (data, publish time, sequence) of its last message, for latched topics
        self._last_latched: dict[str, tuple[bytes, int, int]] = {}
        self.start_ns: int | None = None
        self.end_ns = 0
        self._file: _McapFile | None = None
        self._chunk_opened_at: float | None = None
        self.closed = False
        self._open_file()

    @property
    def name(self) -> str:
        return self.folder.name

    @property
    def current_file(self) -> Path | None:
        return self._file.path if self._file else None

    def _open_file(self) -> None:
        path = self.folder / f'{self.name}_{len(self.files)}.mcap'
        self._file = _McapFile(path, self.compression, self.chunk_size)
        for topic in self.topics.values():
            self._file.add_topic(topic)
        self._chunk_opened_at = None

    def add_topic(self, topic: TopicSpec) -> None:
        """Create the channel (and schema) for a topic; a known topic is left as it is."""
        if topic.name in self.topics:
            return
        if not topic.type_description_hash:
            topic.type_description_hash = type_description_hash(topic.type)
        self.topics[topic.name] = topic
        self.counts[topic.name] = 0
        self._file.add_topic(topic)

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None, sequence: int = 0) -> None:
        """Append one serialized message; ``publish_time_ns`` defaults to ``log_time_ns``."""
        if topic not in self.topics:
            raise BagError(self.folder, f'write to unknown topic {topic!r} (add_topic first)')
        self._maybe_split(log_time_ns)
        size_before = self._file.stream.size
        publish_time_ns = int(log_time_ns if publish_time_ns is None else publish_time_ns)
        self._file.write(topic, bytes(data), int(log_time_ns), publish_time_ns,
                         int(sequence) & 0xFFFFFFFF)
        self.counts[topic] += 1
        if self.repeat_transient_local and self.topics[topic].latched:
            self._last_latched[topic] = (bytes(data), publish_time_ns,
                                         int(sequence) & 0xFFFFFFFF)
        self.start_ns = log_time_ns if self.start_ns is None else min(self.start_ns, log_time_ns)
        self.end_ns = max(self.end_ns, log_time_ns)
        if self._file.stream.size != size_before:
            self._chunk_opened_at = None      # the writer closed a full chunk
        elif self._chunk_opened_at is None:
            self._chunk_opened_at = self.clock()
        self.poll()

    def poll(self) -> None:
        """Close the open chunk if it is older than ``chunk_interval`` (call it periodically)."""
        if self._chunk_opened_at is not None and \
                self.clock() - self._chunk_opened_at >= self.chunk_interval:
            self._file.writer.flush()
            self._chunk_opened_at = None

    def _maybe_split(self, log_time_ns: int) -> None:
        f = self._file
        if f.info.message_count == 0:
            return
        too_big = self.max_bag_size and f.stream.size > self.max_bag_size
        too_long = self.max_bag_duration_ns and \
            log_time_ns - f.first_log_time > self.max_bag_duration_ns
        if too_big or too_long:
            self._close_file()
            self._open_file()
            for topic, (data, publish_time, sequence) in self._last_latched.items():
                self._file.write(topic, data, log_time_ns, publish_time, sequence)
                self.counts[topic] += 1

    def _close_file(self) -> None:
        info = self._file.finish_info()
        self.files.append(info)
        self._file.close(self.metadata(), self.file_metadata() if self.file_metadata else None)

    def metadata(self) -> BagMetadata:
        """The bag's metadata so far (every closed file and the open one)."""
        files = list(self.files)
        if self._file is not None and self._file.info not in files:
            files.append(self._file.finish_info())
        start = self.start_ns or 0
        return BagMetadata(
            starting_time_ns=start, duration_ns=max(0, self.end_ns - start) if self.start_ns
            is not None else 0,
            message_count=sum(self.counts.values()),
            topics=[TopicInformation(t.name, t.type, MESSAGE_ENCODING,
                                     list(t.offered_qos_profiles), t.type_description_hash,
                                     self.counts[t.name]) for t in self.topics.values()],
            files=files, custom_data=self.custom_data)

    def close(self) -> BagMetadata:
        """Finish the open file (summary, footer) and write ``metadata.yaml``."""
        if self.closed:
            return self.metadata()
        self._close_file()
        self._file = None
        self.closed = True
        metadata = self.metadata()
        write_metadata(self.folder, metadata)
        return metadata

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc) -> None:
        self.close()
