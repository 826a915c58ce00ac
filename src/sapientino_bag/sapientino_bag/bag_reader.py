"""Read a bag: a rosbag2 folder (metadata.yaml + .mcap files) or a single ``.mcap`` file.

No ROS client library needed to read bytes; :meth:`BagReader.decoded` imports rclpy's
``deserialize_message`` lazily. Messages come in log-time (receive-time) order across files.
Damage never raises from the constructor: what cannot be read is listed in
:attr:`BagReader.problems` (one line each, naming the file), and what can be read is read.

Split bags: the latched (transient-local) state lives in the series' first file unless the
recorder repeated it at the start of every file (``repeat_transient_local``). A later file
opened alone still starts with the series' latched state: :meth:`BagReader.messages` first
yields, for each latched topic the file does not hold at its start, the last message of the
earlier files next to it. Read as a whole, a series yields each repeated copy only once.
Time ranges (``start_ns``/``end_ns``) are indexed reads: only the chunks that overlap are read.
"""

from __future__ import annotations

import glob
import heapq
import importlib
import re
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, NamedTuple

from mcap.exceptions import McapError
from mcap.reader import SeekingReader

from sapientino_bag import episode_index
from sapientino_bag.episodes import Episode
from sapientino_bag.errors import BagError
from sapientino_bag.mcap_scan import _DAMAGE, McapScan
from sapientino_bag.metadata import (METADATA_FILE, BagMetadata, FileInformation,
                                     TopicInformation, read_metadata)
from sapientino_bag.qos_profile import load_profiles


class BagMessage(NamedTuple):
    topic: str
    type: str
    data: bytes
    log_time: int        # receive time, ns since the epoch
    publish_time: int    # source time, ns since the epoch
    file: Path


@dataclass
class FileSummary:
    """What one .mcap file holds, from its summary section or (if damaged) a scan."""

    path: Path
    size: int = 0
    library: str = ''
    profile: str = ''
    topics: dict[str, TopicInformation] = field(default_factory=dict)
    message_count: int = 0
    start_ns: int = 0
    end_ns: int = 0
    has_summary: bool = False
    problem: str | None = None
    readable: bool = True
    embedded_metadata: str = ''   # rosbag2's serialized_metadata record, if any
    episode_record: dict[str, str] | None = None    # the stored episode index, if any


def is_latched(info: TopicInformation) -> bool:
    """A topic whose every recorded publisher offered transient-local durability."""
    offers = info.offered_qos_profiles
    return bool(offers) and all(p.latched for p in offers)


def _topic(channel, schemas) -> TopicInformation:
    schema = schemas.get(channel.schema_id)
    try:
        qos = load_profiles(channel.metadata.get('offered_qos_profiles', ''))
    except Exception:  # noqa: BLE001 - a malformed QoS string must not hide the topic
        qos = []
    return TopicInformation(name=channel.topic, type=schema.name if schema else '',
                            serialization_format=channel.message_encoding,
                            offered_qos_profiles=qos,
                            type_description_hash=channel.metadata.get('topic_type_hash', ''))


def summarize_file(path: Path) -> FileSummary:
    """Summary of one .mcap file; falls back to a linear scan when the summary is missing."""
    summary = FileSummary(path=path)
    try:
        summary.size = path.stat().st_size
    except OSError as exc:
        summary.problem, summary.readable = f'cannot open: {exc.strerror}', False
        return summary
    try:
        with open(path, 'rb') as stream:
            reader = SeekingReader(stream, validate_crcs=True)
            header = reader.get_header()
            mcap_summary = reader.get_summary()
            if mcap_summary is None or mcap_summary.statistics is None:
                raise McapError('no summary section')
            summary.library, summary.profile = header.library, header.profile
            stats = mcap_summary.statistics
            for cid, channel in mcap_summary.channels.items():
                info = _topic(channel, mcap_summary.schemas)
                info.message_count = stats.channel_message_counts.get(cid, 0)
                summary.topics[channel.topic] = info
            summary.message_count = stats.message_count
            summary.start_ns, summary.end_ns = stats.message_start_time, stats.message_end_time
            summary.has_summary = True
            for record in reader.iter_metadata():
                if record.name == 'rosbag2':
                    summary.embedded_metadata = record.metadata.get('serialized_metadata', '')
                elif record.name == episode_index.RECORD_NAME:
                    summary.episode_record = dict(record.metadata)
            return summary
    except _DAMAGE:
        pass
    # No usable summary: count what a linear scan can read.
    scan = McapScan(path)
    counts: dict[int, int] = {}
    start, end = None, 0
    for record in scan.records():
        if hasattr(record, 'log_time'):
            counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
            start = record.log_time if start is None else min(start, record.log_time)
            end = max(end, record.log_time)
    if scan.header is not None:
        summary.library, summary.profile = scan.header.library, scan.header.profile
    for cid, channel in scan.channels.items():
        info = _topic(channel, scan.schemas)
        info.message_count = counts.get(cid, 0)
        summary.topics[channel.topic] = info
    summary.message_count = scan.messages
    summary.start_ns, summary.end_ns = start or 0, end
    summary.problem = scan.problem or 'no summary section'
    summary.readable = scan.header is not None
    if summary.readable:
        summary.problem += f'; {scan.messages} messages in {scan.chunks} complete chunks are ' \
                           f'readable (`bag recover` rebuilds the file)'
    return summary


def metadata_from_summaries(summaries: list[FileSummary]) -> BagMetadata:
    """Bag metadata rebuilt from file summaries (what a missing metadata.yaml would say)."""
    topics: dict[str, TopicInformation] = {}
    files = []
    readable = [s for s in summaries if s.readable]
    for s in readable:
        for name, info in s.topics.items():
            if name in topics:
                topics[name].message_count += info.message_count
            else:
                topics[name] = TopicInformation(**vars(info))
        files.append(FileInformation(s.path.name, s.start_ns, s.end_ns - s.start_ns,
                                     s.message_count))
    with_msgs = [s for s in readable if s.message_count]
    start = min((s.start_ns for s in with_msgs), default=0)
    end = max((s.end_ns for s in with_msgs), default=0)
    return BagMetadata(starting_time_ns=start, duration_ns=max(0, end - start),
                       message_count=sum(s.message_count for s in readable),
                       topics=list(topics.values()), files=files)


def mcap_files(folder: Path) -> list[Path]:
    """The folder's .mcap files in split order (``<name>_0.mcap``, ``_1``, ...)."""
    return sorted(folder.glob('*.mcap'), key=_file_index)


def _file_index(path: Path) -> tuple[int, str]:
    match = re.search(r'_(\d+)\.mcap$', path.name)
    return (int(match.group(1)) if match else 1 << 30, path.name)


class BagReader:
    """Open ``path`` (bag folder or .mcap file); BagError only if nothing at all is readable."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        self.problems: list[str] = []
        self.yaml_metadata: BagMetadata | None = None
        if self.path.is_file():
            self.folder = self.path.parent
            files = [self.path]
            if self.path.name == METADATA_FILE:
                self.path = self.folder
                files = self._files_from_folder()
        elif self.path.is_dir():
            self.folder = self.path
            files = self._files_from_folder()
        else:
            raise BagError(self.path, 'no such bag folder or .mcap file')
        self.summaries = [summarize_file(f) for f in files]
        # A later file of a split series opened alone: its predecessors hold the latched state.
        self.earlier = [summarize_file(f) for f in self._earlier_files(files)]
        self.earlier = [s for s in self.earlier if s.readable]
        for s in self.summaries:
            if s.problem:
                self.problems.append(f'{s.path}: {s.problem}')
        if not any(s.readable for s in self.summaries):
            raise BagError(self.path, self.problems[0].split(': ', 1)[1] if len(files) == 1
                           else 'none of its .mcap files is readable')
        self.metadata = self._metadata()

    def _files_from_folder(self) -> list[Path]:
        meta_path = self.folder / METADATA_FILE
        if meta_path.exists():
            try:
                self.yaml_metadata = read_metadata(self.folder)
            except BagError as exc:
                self.problems.append(f'{exc}; reading the .mcap files directly')
        else:
            self.problems.append(f'{meta_path}: missing; reading the .mcap files directly')
        if self.yaml_metadata is not None:
            files = []
            for info in self.yaml_metadata.files:
                path = self.folder / info.path
                if path.exists():
                    files.append(path)
                else:
                    self.problems.append(f'{path}: listed in {METADATA_FILE} but missing')
            if files:
                return files
        files = mcap_files(self.folder)
        if not files:
            raise BagError(self.folder, 'no .mcap files in this folder')
        return files

    def _series_files(self, files: list[Path]) -> list[Path]:
        """A single file ``<name>_<k>.mcap`` opened alone: every file of its split series."""
        if len(files) != 1 or self.path.is_dir():
            return []
        match = re.fullmatch(r'(.*)_(\d+)\.mcap', files[0].name)
        if not match:
            return []
        return sorted(self.folder.glob(f'{glob.escape(match.group(1))}_*.mcap'),
                      key=_file_index)

    def _earlier_files(self, files: list[Path]) -> list[Path]:
        series = self._series_files(files)
        return series[:series.index(files[0])] if files[0] in series else []

    def _metadata(self) -> BagMetadata:
        """metadata.yaml if present, else rebuilt from the files' summaries."""
        if self.yaml_metadata is not None:
            return self.yaml_metadata
        return metadata_from_summaries(self.summaries)

    @property
    def topics(self) -> dict[str, TopicInformation]:
        return {t.name: t for t in self.metadata.topics}

    @property
    def size(self) -> int:
        return sum(s.size for s in self.summaries)

    def episode_index(self) -> list[Episode] | None:
        """The episode table the recorder stored (None if no file has one).

        The last file with a record has the most complete table (each file holds the table as
        it was when it was closed); one file of a split series read alone lists the episodes
        of the series' table that overlap it (replaying one plays the part in that file).
        """
        series = self._series_files([s.path for s in self.summaries])
        summaries = [summarize_file(f) for f in series] if series else self.summaries
        records = [s for s in summaries if s.episode_record is not None]
        if not records:
            return None
        episodes = episode_index.from_record(records[-1].episode_record, records[-1].path)
        if series:
            own = self.summaries[0]
            episodes = [e for e in episodes
                        if e.first_ns <= own.end_ns and e.last_ns >= own.start_ns]
        return episodes

    @property
    def latched_topics(self) -> set[str]:
        """Topics recorded from transient-local publishers only (map, task description...)."""
        return {name for name, info in self.topics.items() if is_latched(info)}

    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 end_ns: int | None = None) -> Iterator[BagMessage]:
        """Every readable message logged in [start_ns, end_ns], in log-time order.

        File order breaks ties. Without ``start_ns``, a later file of a split series opened
        alone first yields the series' latched state (see the module docstring).
        """
        wanted = None if topics is None else set(topics)
        latched = self.latched_topics
        if start_ns is None:
            yield from self._carried_state(wanted)
        streams = [self._file_messages(s, wanted, start_ns, end_ns)
                   for s in self.summaries if s.readable]
        last_latched: dict[str, BagMessage] = {}
        for message in heapq.merge(*streams, key=lambda m: m.log_time):
            if message.topic in latched:
                previous = last_latched.get(message.topic)
                if previous is not None and previous.file != message.file and \
                        (previous.publish_time, previous.data) == \
                        (message.publish_time, message.data):
                    continue    # the recorder's copy at the start of a split file
                last_latched[message.topic] = message
            yield message

    def latched_state(self, topics: Iterable[str], at_ns: int) -> list[BagMessage]:
        """Per latched topic: its last message logged at or before ``at_ns`` (earlier files of
        the series included), else its first one after; in log-time order. Indexed reads."""
        state = []
        for topic in sorted(set(topics) & self.latched_topics):
            found = None
            for summary in reversed(self.earlier + self.summaries):
                if summary.readable and summary.start_ns <= at_ns:
                    found = _first(self._file_messages(summary, {topic}, None, at_ns,
                                                       reverse=True))
                    if found is not None:
                        break
            if found is None:
                found = _first(self.messages([topic], start_ns=at_ns))
            if found is not None:
                state.append(found)
        return sorted(state, key=lambda m: m.log_time)

    def _carried_state(self, wanted: set[str] | None) -> list[BagMessage]:
        """The earlier files' latched state a later file opened alone lacks at its start."""
        if not self.earlier:
            return []
        own = self.summaries[0]
        carried = []
        for topic in sorted(self.latched_topics):
            if wanted is not None and topic not in wanted:
                continue
            first = _first(self._file_messages(own, {topic}, None, None))
            if first is not None and first.log_time <= own.start_ns:
                continue        # repeated at the start of this file by the recorder
            for summary in reversed(self.earlier):
                last = _first(self._file_messages(summary, {topic}, None, None, reverse=True))
                if last is not None:
                    carried.append(last)
                    break
        return sorted(carried, key=lambda m: m.log_time)

    def _file_messages(self, summary: FileSummary, wanted, start_ns: int | None,
                       end_ns: int | None, reverse: bool = False) -> Iterator[BagMessage]:
        path = summary.path
        if start_ns is not None and end_ns is not None and end_ns < start_ns:
            return      # an empty range
        if summary.has_summary:
            try:
                with open(path, 'rb') as stream:
                    reader = SeekingReader(stream, validate_crcs=True)
                    for schema, channel, message in reader.iter_messages(
                            topics=None if wanted is None else list(wanted),
                            starting_at=start_ns,
                            ending_before=None if end_ns is None else end_ns + 1,
                            log_time_order=True, reverse=reverse):
                        yield BagMessage(channel.topic, schema.name if schema else '',
                                         message.data, message.log_time, message.publish_time,
                                         path)
                return
            except _DAMAGE as exc:
                raise BagError(path, f'damaged chunk ({type(exc).__name__}: {exc}); '
                                     '`bag recover` keeps what is intact') from None
        # Damaged file: only the complete chunks, sorted here (no index to merge them by).
        scan = McapScan(path)
        found = []
        for record in scan.records():
            if hasattr(record, 'log_time'):
                channel = scan.channels.get(record.channel_id)
                if channel is None or (wanted is not None and channel.topic not in wanted):
                    continue
                if (start_ns is not None and record.log_time < start_ns) or \
                        (end_ns is not None and record.log_time > end_ns):
                    continue
                schema = scan.schemas.get(channel.schema_id)
                found.append(BagMessage(channel.topic, schema.name if schema else '',
                                        record.data, record.log_time, record.publish_time, path))
        found.sort(key=lambda m: m.log_time, reverse=reverse)
        yield from found

    def decoded(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                end_ns: int | None = None) -> Iterator[tuple[BagMessage, object]]:
        """(message, ROS message object) pairs; BagError for a type without Python module."""
        from rclpy.serialization import deserialize_message

        for message in self.messages(topics, start_ns, end_ns):
            msg_type = message_class(message.type, message.file, message.topic)
            try:
                yield message, deserialize_message(message.data, msg_type)
            except Exception as exc:  # noqa: BLE001 - the C decoder raises plain exceptions
                raise BagError(message.file, f'message on {message.topic} at log time '
                                             f'{message.log_time} is not valid CDR for '
                                             f'{message.type} ({exc})') from None


def _first(messages: Iterator[BagMessage]) -> BagMessage | None:
    """The first message of a stream opened for this one look-up, closed (its file too) at once."""
    with closing(messages):
        return next(messages, None)


_CLASSES: dict[str, type] = {}


def message_class(type_name: str, path: Path | None = None, topic: str = '') -> type:
    """The rclpy message class of 'pkg/msg/Type'; BagError naming the bag if not importable."""
    cls = _CLASSES.get(type_name)
    if cls is None:
        try:
            package, namespace, name = type_name.split('/')
            cls = getattr(importlib.import_module(f'{package}.{namespace}'), name)
        except (AttributeError, ImportError, ValueError):
            where = f' on {topic}' if topic else ''
            raise BagError(path, f'unknown message type {type_name!r}{where} (its package is '
                                 'not installed here)') from None
        _CLASSES[type_name] = cls
    return cls
