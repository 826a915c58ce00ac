"""Read one ``.mcap`` file front to back, tolerating a damaged tail.

No ROS here. Used where the summary cannot be trusted or is missing (a recorder killed with
SIGKILL leaves no summary and possibly half a chunk): every record up to the last complete and
intact chunk is returned, and :attr:`McapScan.problem` says why the scan stopped early.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

# Errors a damaged byte stream can raise from the mcap reader or a decompressor.
_DAMAGE = (McapError, struct.error, zstandard.ZstdError, ValueError, EOFError, KeyError,
           IndexError, OverflowError, MemoryError, UnicodeDecodeError)


@dataclass
class McapScan:
    """Iterate :meth:`records` once; afterwards the counters and :attr:`problem` are final."""

    path: Path
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    chunks: int = 0
    damaged_chunks: int = 0         # chunks skipped because their CRC or compression is bad
    messages: int = 0
    complete: bool = False          # reached the footer and the closing magic
    problem: str | None = None      # why the scan stopped before the end, if it did
    good_bytes: int = 0             # end offset of the last intact record
    first_damage: str = ''

    @property
    def intact(self) -> bool:
        return self.complete and not self.damaged_chunks

    def records(self) -> Iterator[Schema | Channel | Message | Metadata]:
        """Schemas, channels, metadata and messages in file order (messages of whole chunks)."""
        try:
            stream = open(self.path, 'rb')
        except OSError as exc:
            self.problem = f'cannot open: {exc.strerror}'
            return
        with stream:
            reader = StreamReader(stream, emit_chunks=True, validate_crcs=True,
                                  record_size_limit=1 << 32)
            try:
                for record in reader.records:
                    if isinstance(record, Chunk):
                        inner = self._open_chunk(record, stream.tell())
                        for item in inner:
                            yield from self._note(item)
                        self.chunks += 1
                    elif isinstance(record, Header):
                        self.header = record
                    elif isinstance(record, (DataEnd, Footer)):
                        pass
                    else:
                        yield from self._note(record)
                    self.good_bytes = stream.tell()
                self.complete = True
            except _DAMAGE as exc:
                self.problem = self._describe(exc, stream.tell())
            if self.damaged_chunks:
                damage = f'{self.first_damage}; {self.damaged_chunks} corrupt chunk(s) in all'
                self.problem = f'{damage}; {self.problem}' if self.problem else damage

    def _open_chunk(self, chunk: Chunk, offset: int) -> list:
        """The chunk's records; a corrupt chunk is skipped (its record framing is intact)."""
        try:
            return breakup_chunk(chunk, validate_crc=True)
        except _DAMAGE as exc:
            self.damaged_chunks += 1
            self.chunks -= 1
            if self.damaged_chunks == 1:
                self.first_damage = f'chunk ending at byte {offset} is corrupt and was ' \
                                    f'skipped ({type(exc).__name__})'
            return []

    def _note(self, record):
        if isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Metadata):
            self.metadata.append(record)
        elif isinstance(record, Message):
            self.messages += 1
        else:
            return
        yield record

    def _describe(self, exc: Exception, offset: int) -> str:
        size = self.path.stat().st_size
        if self.header is None and offset <= 8:
            return 'not an MCAP file (no MCAP magic at the start)' if size else 'empty file'
        if 'EndOfFile' in type(exc).__name__ or isinstance(exc, EOFError) or offset >= size:
            return f'truncated after byte {self.good_bytes} of {size} (no summary; ' \
                   f'recorder killed?)'
        return f'damaged record after byte {self.good_bytes} ({type(exc).__name__}: {exc})'

    def run(self) -> 'McapScan':
        """Scan to the end, discarding records (for the counters and the problem)."""
        for _ in self.records():
            pass
        return self
