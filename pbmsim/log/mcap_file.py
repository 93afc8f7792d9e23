"""An MCAP file writer that gives the same bytes as the ``mcap`` library's ``Writer`` (chunked,
every index, schemas and channels repeated in the summary, statistics, summary offsets, CRCs of
chunks, summary and data section: ``enable_data_crcs=True``, so the reader detects a flipped byte
anywhere) for the same calls, with a cheaper message path.

The library writes each message field by field through Python calls, which costs a small scene
written every step more than its simulation. Here a message is one ``struct`` call into the open
chunk and its index entry two integers; every other record is the library's own record class,
written once per file or per chunk. ``tests/log/test_mcap_file.py`` checks the bytes against the
library's ``Writer``.
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from typing import BinaryIO

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Metadata, MetadataIndex,
    Schema, Statistics, SummaryOffset)

MAGIC = b"\x89MCAP0\r\n"
#: Opcode, record length, channel id, sequence, log time [ns], publish time [ns].
_MESSAGE = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = _MESSAGE.size - 9  # the record length counts the body only
_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, record length, channel id, entries' bytes
_FOOTER_HEAD = struct.Struct("<BQQQ")  # what the summary CRC covers of the footer


#: Chunk compressions by name: ``lz4`` (the default of a log), ``zstd``, ``none``.
COMPRESSIONS = ("lz4", "zstd", "none")


def compressor(name: str):
    """The chunk compression ``name`` (one of ``COMPRESSIONS``): (its name in a chunk, a function)."""
    if name == "lz4":
        import lz4.frame

        return "lz4", lz4.frame.compress
    if name == "zstd":
        import zstandard

        return "zstd", zstandard.compress
    if name == "none":
        return "", bytes
    raise ValueError(f"unknown compression {name!r}; choose one of {', '.join(COMPRESSIONS)}")


def _widened(start: int, end: int, t: int, *, first: bool) -> tuple[int, int]:
    """The span of message times [start, end] [ns] grown to hold ``t`` (``first``: the span of
    no message yet, which becomes [t, t])."""
    if first:
        return t, t
    return min(start, t), max(end, t)


def _record(record) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


class McapFile:
    """Writes an MCAP file into ``stream`` (a binary file open for writing): :meth:`start`, then
    schemas, channels, attachments, metadata and messages in any order, then :meth:`finish`.
    A chunk ends when it holds more than ``chunk_size`` bytes, or at :meth:`flush`."""

    def __init__(self, stream: BinaryIO, *, chunk_size: int = 1 << 20, compression: str = "lz4"):
        self._stream = stream
        self._chunk_size = chunk_size
        self._compression, self._compress = compressor(compression)
        self._data_crc = 0
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._stats = Statistics(message_count=0, schema_count=0, channel_count=0, attachment_count=0,
                                 metadata_count=0, chunk_count=0, message_start_time=0, message_end_time=0,
                                 channel_message_counts=defaultdict(int))
        self._new_chunk()

    def _new_chunk(self) -> None:
        self._chunk = bytearray()
        #: Per channel, in the order of their first message in the chunk: log time, offset, …
        self._index: dict[int, list[int]] = {}
        self._chunk_messages = 0
        self._chunk_start = self._chunk_end = 0

    # -- the data section ------------------------------------------------------------------------

    def _write(self, data: bytes) -> None:
        self._data_crc = zlib.crc32(data, self._data_crc)
        self._stream.write(data)

    def start(self, profile: str, library: str) -> None:
        self._write(MAGIC)
        self._write(_record(Header(profile, library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas.append(schema)
        self._stats.schema_count += 1
        self._chunk += _record(schema)
        self._end_full_chunk()
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata={})
        self._channels.append(channel)
        self._stats.channel_count += 1
        self._chunk += _record(channel)
        self._end_full_chunk()
        return channel.id

    def add_attachment(self, create_time: int, log_time: int, name: str, media_type: str, data: bytes) -> None:
        """An attachment (outside chunks), indexed in the summary; times in ns."""
        offset = self._stream.tell()
        self._stats.attachment_count += 1
        record = _record(Attachment(create_time=create_time, log_time=log_time, name=name, media_type=media_type,
                                    data=data))
        self._write(record)
        self._attachment_indexes.append(AttachmentIndex(
            offset=offset, length=len(record), create_time=create_time, log_time=log_time, data_size=len(data),
            name=name, media_type=media_type))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record (outside chunks), indexed in the summary."""
        offset = self._stream.tell()
        self._stats.metadata_count += 1
        record = _record(Metadata(name=name, metadata=data))
        self._write(record)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(record), name=name))

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int) -> None:
        """One message into the open chunk; times in ns."""
        stats = self._stats
        stats.message_start_time, stats.message_end_time = _widened(
            stats.message_start_time, stats.message_end_time, log_time, first=stats.message_count == 0)
        stats.channel_message_counts[channel_id] += 1
        stats.message_count += 1
        self._chunk_start, self._chunk_end = _widened(self._chunk_start, self._chunk_end, log_time,
                                                      first=self._chunk_messages == 0)
        chunk = self._chunk
        entries = self._index.get(channel_id)
        if entries is None:
            entries = self._index[channel_id] = []
        entries += (log_time, len(chunk))
        self._chunk_messages += 1
        chunk += _MESSAGE.pack(Opcode.MESSAGE, _MESSAGE_FIELDS + len(data), channel_id, sequence, log_time,
                               publish_time)
        chunk += data
        if len(chunk) > self._chunk_size:
            self._end_chunk()

    def _end_full_chunk(self) -> None:
        if len(self._chunk) > self._chunk_size:
            self._end_chunk()

    def _end_chunk(self) -> None:
        """Write the open chunk and its message indexes, if it holds a message."""
        if self._chunk_messages == 0:
            return
        self._stats.chunk_count += 1
        data = bytes(self._chunk)
        compressed = self._compress(data)
        chunk = Chunk(compression=self._compression, data=compressed, message_start_time=self._chunk_start,
                      message_end_time=self._chunk_end, uncompressed_crc=zlib.crc32(data),
                      uncompressed_size=len(data))
        start = self._stream.tell()
        record = _record(chunk)
        self._write(record)
        offsets, indexes = {}, bytearray()
        for channel_id, entries in self._index.items():
            offsets[channel_id] = start + len(record) + len(indexes)
            indexes += _INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + 8 * len(entries), channel_id, 8 * len(entries))
            indexes += struct.pack(f"<{len(entries)}Q", *entries)
        self._write(bytes(indexes))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._chunk_start, message_end_time=self._chunk_end, chunk_start_offset=start,
            chunk_length=len(record), message_index_offsets=offsets, message_index_length=len(indexes),
            compression=self._compression, compressed_size=len(compressed), uncompressed_size=len(data)))
        self._new_chunk()

    def flush(self) -> None:
        """End the open chunk (if it holds a message) and flush the stream (no fsync)."""
        self._end_chunk()
        self._stream.flush()

    # -- the summary -----------------------------------------------------------------------------

    def finish(self) -> None:
        """End the open chunk, write the data end, the summary, the footer and the closing magic."""
        self._end_chunk()
        self._write(_record(DataEnd(self._data_crc)))
        summary_start = self._stream.tell()
        summary, offsets = bytearray(), []
        groups = ((Opcode.SCHEMA, self._schemas), (Opcode.CHANNEL, self._channels),
                  (Opcode.STATISTICS, [self._stats]), (Opcode.CHUNK_INDEX, self._chunk_indexes),
                  (Opcode.ATTACHMENT_INDEX, self._attachment_indexes),
                  (Opcode.METADATA_INDEX, self._metadata_indexes))
        for opcode, records in groups:
            group_start = len(summary)
            for record in records:
                summary += _record(record)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + group_start,
                                         group_length=len(summary) - group_start))
        offset_start = summary_start + len(summary)
        for offset in offsets:
            summary += _record(offset)
        crc = zlib.crc32(_FOOTER_HEAD.pack(Opcode.FOOTER, 20, summary_start, offset_start), zlib.crc32(summary))
        self._stream.write(bytes(summary))
        self._stream.write(_record(Footer(summary_start=summary_start, summary_offset_start=offset_start,
                                          summary_crc=crc)))
        self._stream.write(MAGIC)
