"""Rebuild a readable bag from files a killed recorder left without summary or metadata.yaml.

No ROS here. Each damaged ``.mcap`` file is rewritten with everything up to its last complete
chunk, less chunks whose CRC or compression is corrupt (schemas, channels with their QoS
metadata, messages), then closed properly (summary,
indexes, statistics, footer); the original is kept next to it as ``<file>.damaged``. Finally
``metadata.yaml`` is written from the files. Intact files are left untouched. The rebuilt
files also get the episode index (:mod:`sapientino_bag.episode_index`) that the killed
recorder could not write, from a scan of what is readable (this decodes with rclpy).
"""

from __future__ import annotations

import itertools
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from mcap.records import Channel, Message, Metadata, Schema
from mcap.reader import SeekingReader
from mcap.writer import CompressionType, IndexType, Writer

from sapientino_bag.bag_reader import (BagReader, mcap_files, metadata_from_summaries,
                                       summarize_file)
from sapientino_bag.episode_index import RECORD_NAME, scan_episodes, to_record
from sapientino_bag.errors import BagError
from sapientino_bag.mcap_scan import _DAMAGE, McapScan
from sapientino_bag.mcap_writer import DEFAULT_CHUNK_SIZE
from sapientino_bag.metadata import BagMetadata, write_metadata


@dataclass
class RecoveredFile:
    path: Path
    messages: int
    chunks: int
    problem: str


def _summary_records(path: Path) -> Iterator[Schema | Channel]:
    """Schemas then channels from the file's summary section, if it has a readable one."""
    try:
        with open(path, 'rb') as stream:
            summary = SeekingReader(stream).get_summary()
    except _DAMAGE:
        return
    if summary is not None:
        yield from summary.schemas.values()
        yield from summary.channels.values()


def _register(writer: Writer, record: Schema | Channel, schema_ids: dict[int, int],
              channel_ids: dict[int, int]) -> None:
    if isinstance(record, Schema) and record.id not in schema_ids:
        schema_ids[record.id] = writer.register_schema(record.name, record.encoding,
                                                       record.data)
    elif isinstance(record, Channel) and record.id not in channel_ids:
        channel_ids[record.id] = writer.register_channel(
            record.topic, record.message_encoding, schema_ids.get(record.schema_id, 0),
            dict(record.metadata))


def rewrite_file(path: Path, records: dict[str, dict[str, str]] | None = None) -> RecoveredFile:
    """Rewrite one damaged .mcap in place (original kept as ``.damaged``), adding the metadata
    ``records`` (name -> string map) in place of any of the same name."""
    records = records or {}
    scan = McapScan(path)
    tmp = path.with_name(path.name + '.recovering')
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    # Schemas and channels live in the chunk of their first message; if that chunk is the
    # corrupt one, the summary (when there is one) still has them.
    known = list(_summary_records(path))
    with open(tmp, 'wb') as stream:
        writer = Writer(stream, chunk_size=DEFAULT_CHUNK_SIZE, compression=CompressionType.ZSTD,
                        index_types=IndexType.ALL)
        started = False
        for record in itertools.chain(known, scan.records()):
            if not started and scan.header is not None:
                writer.start(profile=scan.header.profile, library=scan.header.library)
                started = True
            if isinstance(record, (Schema, Channel)):
                _register(writer, record, schema_ids, channel_ids)
            elif isinstance(record, Message) and record.channel_id in channel_ids:
                writer.add_message(channel_ids[record.channel_id], record.log_time, record.data,
                                   record.publish_time, record.sequence)
            elif isinstance(record, Metadata) and record.name not in records:
                writer.add_metadata(record.name, dict(record.metadata))
        if scan.header is None:
            tmp.unlink(missing_ok=True)
            raise BagError(path, scan.problem or 'not an MCAP file')
        if not started:
            writer.start(profile=scan.header.profile, library=scan.header.library)
            for record in known:
                _register(writer, record, schema_ids, channel_ids)
        for name, record in records.items():
            writer.add_metadata(name, record)
        writer.finish()
    os.replace(path, path.with_name(path.name + '.damaged'))
    os.replace(tmp, path)
    return RecoveredFile(path, scan.messages, scan.chunks, scan.problem or 'no summary')


def recover_bag(path: Path | str) -> tuple[BagMetadata, list[RecoveredFile]]:
    """Recover a bag folder (or the folder of one .mcap); returns the new metadata."""
    path = Path(path)
    if path.is_file():
        folder, files = path.parent, [path]
    elif path.is_dir():
        folder, files = path, mcap_files(path)
    else:
        raise BagError(path, 'no such bag folder or .mcap file')
    if not files:
        raise BagError(folder, 'no .mcap files to recover')
    damaged = [f for f in files if not McapScan(f).run().intact]
    records = {}
    if damaged:
        try:
            records[RECORD_NAME] = to_record(scan_episodes(BagReader(path), False))
        except BagError:
            pass    # what cannot be decoded has no index; the messages are still rebuilt
    recovered = [rewrite_file(f, records) for f in damaged]
    metadata = metadata_from_summaries([summarize_file(f) for f in mcap_files(folder)])
    write_metadata(folder, metadata)
    return metadata, recovered
