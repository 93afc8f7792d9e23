"""The MCAP records a pbmsim log is made of, decoded strictly from untrusted bytes.

Each record is ``opcode (1 byte) | length (uint64) | body``; every field of a body must lie
inside it, every string must be UTF-8 and every length is checked against the bytes that are
really there before anything is allocated, so damaged or crafted bytes raise
:class:`ContainerError` (saying at which byte) and never allocate more than they hold.
Only the records and fields pbmsim reads are decoded; the others are skipped by length.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

MAGIC = b"\x89MCAP0\r\n"
RECORD_HEAD = struct.Struct("<BQ")  # opcode, body length

HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
MESSAGE_INDEX, CHUNK_INDEX, ATTACHMENT, ATTACHMENT_INDEX = 0x07, 0x08, 0x09, 0x0A
STATISTICS, METADATA, METADATA_INDEX, SUMMARY_OFFSET, DATA_END = 0x0B, 0x0C, 0x0D, 0x0E, 0x0F

#: Entries one metadata record may hold; pbmsim writes about 30.
MAX_METADATA_ENTRIES = 10_000

_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time [ns], publish time [ns]


class ContainerError(Exception):
    """Bytes that are not a well-formed MCAP record; the message says what and at which byte."""


class Torn(ContainerError):
    """The file ends inside a record: the torn end of a killed run."""


class LimitExceeded(ContainerError):
    """A record declares more than a limit allows; ``limit`` names it."""

    def __init__(self, message: str, limit: str):
        super().__init__(message)
        self.limit = limit


class Body:
    """A cursor over one record body that lives at file offset ``at``."""

    def __init__(self, data: bytes | memoryview, at: int, what: str):
        self.data, self.pos, self.at, self.what = memoryview(data), 0, at, what

    def fail(self, message: str) -> ContainerError:
        return ContainerError(f"{self.what} at byte {self.at}: {message}")

    def take(self, n: int) -> memoryview:
        if n < 0 or n > len(self.data) - self.pos:
            raise self.fail(f"a field of {n} bytes runs past the end of the record ({len(self.data)} bytes)")
        view = self.data[self.pos : self.pos + n]
        self.pos += n
        return view

    def u16(self) -> int:
        return _U16.unpack(self.take(2))[0]

    def u32(self) -> int:
        return _U32.unpack(self.take(4))[0]

    def u64(self) -> int:
        return _U64.unpack(self.take(8))[0]

    def text(self) -> str:
        raw = self.take(self.u32())
        try:
            return str(raw, "utf-8")
        except UnicodeDecodeError:
            raise self.fail("a string is not UTF-8") from None

    def blob32(self) -> memoryview:
        return self.take(self.u32())

    def blob64(self) -> memoryview:
        return self.take(self.u64())

    def rest(self) -> memoryview:
        return self.take(len(self.data) - self.pos)

    def string_map(self) -> dict[str, str]:
        inner = Body(self.blob32(), self.at, self.what)
        out: dict[str, str] = {}
        while inner.pos < len(inner.data):
            if len(out) >= MAX_METADATA_ENTRIES:
                raise self.fail(f"more than {MAX_METADATA_ENTRIES:,} entries in one map")
            key = inner.text()
            if key in out:
                raise self.fail(f"the key {key[:40]!r} appears twice")
            out[key] = inner.text()
        return out


@dataclass(frozen=True)
class Schema:
    id: int
    name: str
    encoding: str


@dataclass(frozen=True)
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str


@dataclass(frozen=True)
class Message:
    """One message: its channel, sequence number, log time [ns] and payload (a view)."""

    channel_id: int
    sequence: int
    log_time: int
    data: memoryview
    at: int  # file offset of its record, or of the chunk holding it


@dataclass(frozen=True)
class ChunkHead:
    """A chunk record without its payload: what it declares."""

    start_time: int
    end_time: int
    uncompressed_size: int
    uncompressed_crc: int
    compression: str
    payload: memoryview


@dataclass(frozen=True)
class Attachment:
    name: str
    media_type: str
    data: bytes
    crc_ok: bool | None  # None: written without a CRC


@dataclass
class Summary:
    """What the summary section indexes: (offset, length) of each chunk, attachment and
    metadata record it lists, in order, and the statistics' message and chunk counts."""

    schemas: list[Schema] = field(default_factory=list)
    channels: list[Channel] = field(default_factory=list)
    chunks: list[tuple[int, int]] = field(default_factory=list)
    attachments: list[tuple[int, int]] = field(default_factory=list)
    metadata: list[tuple[int, int]] = field(default_factory=list)
    message_count: int | None = None
    chunk_count: int | None = None


def schema(body: Body) -> Schema:
    out = Schema(body.u16(), body.text(), body.text())
    body.blob32()  # the schema text itself is not needed to read the log
    return out


def channel(body: Body) -> Channel:
    out = Channel(body.u16(), body.u16(), body.text(), body.text())
    body.string_map()
    return out


def message(body: Body, at: int) -> Message:
    channel_id, sequence, log_time, _ = MESSAGE_HEAD.unpack(body.take(MESSAGE_HEAD.size))
    return Message(channel_id, sequence, log_time, body.rest(), at)


def chunk_head(body: Body) -> ChunkHead:
    start, end, size = body.u64(), body.u64(), body.u64()
    crc = body.u32()
    return ChunkHead(start, end, size, crc, body.text(), body.blob64())


def attachment(body: Body, crc32) -> Attachment:
    """An attachment; ``crc32(bytes)`` checks the CRC stored after it (the mcap package skips it)."""
    body.u64(), body.u64()
    name, media_type = body.text(), body.text()
    data = bytes(body.blob64())
    covered = body.data[: body.pos]
    stored = body.u32()
    return Attachment(name, media_type, data, None if stored == 0 else crc32(covered) == stored)


def metadata(body: Body) -> tuple[str, dict[str, str]]:
    return body.text(), body.string_map()


def summary_record(opcode: int, body: Body, into: Summary) -> None:
    """Add one summary-section record to ``into`` (unknown and unneeded ones are skipped)."""
    if opcode == SCHEMA:
        into.schemas.append(schema(body))
    elif opcode == CHANNEL:
        into.channels.append(channel(body))
    elif opcode == CHUNK_INDEX:
        body.u64(), body.u64()
        into.chunks.append((body.u64(), body.u64()))
    elif opcode == ATTACHMENT_INDEX:
        into.attachments.append((body.u64(), body.u64()))
    elif opcode == METADATA_INDEX:
        into.metadata.append((body.u64(), body.u64()))
    elif opcode == STATISTICS:
        into.message_count = body.u64()
        body.u16(), body.u32(), body.u32(), body.u32()
        into.chunk_count = body.u32()
