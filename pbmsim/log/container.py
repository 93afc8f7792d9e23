"""Reads the MCAP container of a log, record by record, trusting none of its lengths or indexes.

The data section is always read linearly from the header to the DataEnd record, so records can
neither overlap nor be read twice, and each chunk is expanded once, within a bound
(:mod:`pbmsim.log.chunks`). For a complete file (footer and closing magic present) the summary
must then index exactly the chunks, attachments and metadata the data section holds, each once,
and the CRCs of the data section, the summary, every chunk and every attachment must match. A
file without footer (a killed run) is read up to its first damaged or missing byte; only whole,
intact chunks count.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import IO

from pbmsim.log import chunks, records
from pbmsim.log.records import (
    MAGIC,
    RECORD_HEAD,
    Attachment,
    Body,
    Channel,
    ContainerError,
    LimitExceeded,
    Message,
    Schema,
    Summary,
    Torn,
)

_FOOTER = struct.Struct("<BQQQI")  # opcode, length, summary start, summary offset start, crc
_DATA_END_SIZE = RECORD_HEAD.size + 4


@dataclass
class Records:
    """The records a log is assembled from, in file order; ``stopped_by`` says why a read of a
    file without footer stopped before its end (empty if it did not)."""

    profile: str | None = None
    library: str | None = None
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    stopped_by: str = ""
    # Where each record the summary may index lies: (offset, length).
    chunk_spans: list[tuple[int, int]] = field(default_factory=list)
    attachment_spans: list[tuple[int, int]] = field(default_factory=list)
    metadata_spans: list[tuple[int, int]] = field(default_factory=list)


def has_footer(f: IO[bytes], size: int) -> bool:
    """Whether the file ends in a closing magic after room for a footer (a finished log)."""
    return size >= 2 * len(MAGIC) + _FOOTER.size and _read_at(f, size - len(MAGIC), len(MAGIC)) == MAGIC


def read(f: IO[bytes], size: int, *, complete: bool, validate: bool, bound: Callable[[Records], int]) -> Records:
    """The records of the file (its magic already checked). ``bound(records so far)``: the most
    bytes the next chunk may expand to. ContainerError for damage (in a complete file, or before
    anything of a file without footer), LimitExceeded for a chunk over its bound."""
    if complete:
        summary_at, footer_at = _footer(f, size, validate)
        data_end = summary_at or footer_at
    else:
        data_end = size
    out = Records()
    pos, crc = _data_section(f, out, data_end, complete=complete, validate=validate, bound=bound)
    if complete:
        if pos != data_end:
            raise ContainerError(f"the data section ends at byte {pos}, but the footer says {data_end}")
        if summary_at:
            _check_summary(out, _summary(f, summary_at, footer_at), data_end)
    return out


def _data_section(f, out: Records, end: int, *, complete: bool, validate: bool, bound) -> tuple[int, int]:
    """Read records from after the magic up to and including DataEnd (or ``end``); return where
    reading stopped and the CRC of the bytes before the DataEnd record."""
    pos, crc = len(MAGIC), zlib.crc32(MAGIC)
    while pos < end:
        try:
            opcode, head, body, after = _record(f, pos, end, torn_ok=not complete)
            if opcode == records.DATA_END:
                stored = Body(body, pos, "the DataEnd record").u32()
                if validate and stored and stored != crc:
                    raise ContainerError(f"CRC mismatch in the data section (bytes 0 to {pos})")
                return after, crc
            _take(opcode, Body(body, pos, _NAMES.get(opcode, "a record")), out, pos, after, validate, bound)
        except LimitExceeded:
            raise
        except ContainerError as exc:
            if complete or pos == len(MAGIC):
                raise
            out.stopped_by = "the file ends inside a record" if isinstance(exc, Torn) else str(exc)
            return pos, crc
        crc = zlib.crc32(body, zlib.crc32(head, crc)) if validate else crc
        pos = after
    if complete:
        raise ContainerError(f"the data section has no DataEnd record before byte {end}")
    return pos, crc


_NAMES = {
    records.HEADER: "the header",
    records.CHUNK: "the chunk",
    records.ATTACHMENT: "the attachment",
    records.METADATA: "the metadata record",
    records.CHANNEL: "the channel record",
    records.SCHEMA: "the schema record",
    records.MESSAGE: "the message",
}


def _take(opcode: int, body: Body, out: Records, pos: int, after: int, validate: bool, bound) -> None:
    """Add one data-section record to ``out``; a chunk is added whole or not at all."""
    if (opcode == records.HEADER) != (pos == len(MAGIC)):
        raise body.fail("an MCAP file has one header, its first record")
    if opcode == records.HEADER:
        out.profile, out.library = body.text(), body.text()
    elif opcode == records.FOOTER:
        raise body.fail("a footer inside the data section")
    elif opcode in (records.SCHEMA, records.CHANNEL, records.MESSAGE):
        _define_or_message(opcode, body, out.schemas, out.channels, out.messages, pos)
    elif opcode == records.CHUNK:
        _chunk(body, out, pos, validate, bound(out))
        out.chunk_spans.append((pos, after - pos))
    elif opcode == records.ATTACHMENT:
        a = records.attachment(body, zlib.crc32)
        if validate and a.crc_ok is False:
            raise ContainerError(f"CRC mismatch in attachment {a.name[:40]!r} ending at byte {after}")
        out.attachments.append(a)
        out.attachment_spans.append((pos, after - pos))
    elif opcode == records.METADATA:
        out.metadata.append(records.metadata(body))
        out.metadata_spans.append((pos, after - pos))
    # Message indexes and records of later MCAP versions carry nothing pbmsim reads.


def _define_or_message(opcode, body, schemas, channels, messages, at) -> None:
    if opcode == records.MESSAGE:
        message = records.message(body, at)
        if message.channel_id not in channels:
            raise body.fail(f"a message on channel {message.channel_id}, which no earlier channel record defines")
        messages.append(message)
        return
    new = records.schema(body) if opcode == records.SCHEMA else records.channel(body)
    known = schemas if opcode == records.SCHEMA else channels
    if known.get(new.id, new) != new:
        raise body.fail(f"a second, different definition of {type(new).__name__.lower()} {new.id}")
    known[new.id] = new


def _chunk(body: Body, out: Records, at: int, validate: bool, bound: int) -> None:
    head = records.chunk_head(body)
    data = chunks.expand(head, at, bound, validate=validate)
    schemas, channels, messages = dict(out.schemas), dict(out.channels), []
    for opcode, inner in chunks.records(data, at):
        _define_or_message(opcode, inner, schemas, channels, messages, at)
    if messages:
        times = [m.log_time for m in messages]
        if (min(times), max(times)) != (head.start_time, head.end_time):
            raise ContainerError(
                f"the chunk at byte {at} declares messages from {head.start_time} to {head.end_time} ns "
                f"but holds them from {min(times)} to {max(times)} ns"
            )
    out.schemas, out.channels = schemas, channels
    out.messages.extend(messages)


def _record(f, pos: int, end: int, *, torn_ok: bool) -> tuple[int, bytes, bytes, int]:
    """(opcode, head, body, where the next record starts) of the record at ``pos``, which must
    end by ``end``."""
    head = _read_at(f, pos, RECORD_HEAD.size)
    if len(head) < RECORD_HEAD.size or pos + RECORD_HEAD.size > end:
        raise (Torn if torn_ok else ContainerError)(f"the file ends inside the record at byte {pos}")
    opcode, length = RECORD_HEAD.unpack(head)
    after = pos + RECORD_HEAD.size + length
    if after > end:
        if torn_ok:
            raise Torn(f"the record at byte {pos} declares {length:,} bytes, past the end of the file")
        raise ContainerError(f"the record at byte {pos} declares {length:,} bytes, past the end of its section ({end})")
    body = _read_at(f, pos + RECORD_HEAD.size, length)
    if len(body) != length:
        raise (Torn if torn_ok else ContainerError)(f"the file ends inside the record at byte {pos}")
    return opcode, head, body, after


def _footer(f, size: int, validate: bool) -> tuple[int, int]:
    """(summary start or 0, footer start), after checking the footer and the summary CRC."""
    footer_at = size - len(MAGIC) - _FOOTER.size
    opcode, length, summary_at, _, crc = _FOOTER.unpack(_read_at(f, footer_at, _FOOTER.size))
    if opcode != records.FOOTER or length != _FOOTER.size - RECORD_HEAD.size:
        raise ContainerError(f"no MCAP footer at byte {footer_at}")
    if summary_at and not len(MAGIC) + _DATA_END_SIZE <= summary_at <= footer_at:
        raise ContainerError(f"the footer points to byte {summary_at}, outside the file")
    begin = summary_at or footer_at
    # The CRC covers the summary and the footer up to (not including) the CRC field itself.
    if validate and crc and _crc_of_range(f, begin, size - len(MAGIC) - 4) != crc:
        raise ContainerError(f"CRC mismatch in the summary section at byte {begin}")
    return summary_at, footer_at


def _summary(f, start: int, end: int) -> Summary:
    out = Summary()
    pos = start
    while pos < end:
        opcode, _, body, pos_after = _record(f, pos, end, torn_ok=False)
        records.summary_record(opcode, Body(body, pos, "a summary record"), out)
        pos = pos_after
    return out


def _check_summary(data: Records, summary: Summary, data_end: int) -> None:
    """The summary must index what the data section holds, each record once, and agree with it."""
    for what, listed, held in (
        ("chunk", summary.chunks, data.chunk_spans),
        ("attachment", summary.attachments, data.attachment_spans),
        ("metadata record", summary.metadata, data.metadata_spans),
    ):
        _same_spans(what, listed, held, data_end)
    for new in summary.schemas + summary.channels:
        known = data.schemas if isinstance(new, Schema) else data.channels
        if known.get(new.id, new) != new:
            raise ContainerError(f"the summary defines {type(new).__name__.lower()} {new.id} otherwise than the data section")
        known.setdefault(new.id, new)
    counts = [(summary.message_count, len(data.messages), "messages"), (summary.chunk_count, len(data.chunk_spans), "chunks")]
    for declared, held, what in counts:
        if declared is not None and declared != held:
            raise ContainerError(f"the summary counts {declared:,} {what}, the data section holds {held:,}")


def _same_spans(what: str, listed: list[tuple[int, int]], held: list[tuple[int, int]], data_end: int) -> None:
    seen: set[tuple[int, int]] = set()
    held_set = set(held)
    for offset, length in listed:
        if (offset, length) in seen:
            raise ContainerError(f"the summary lists the {what} at byte {offset} twice")
        seen.add((offset, length))
        if offset < len(MAGIC) or offset + length > data_end:
            raise ContainerError(
                f"the summary lists a {what} at byte {offset} ({length:,} bytes), outside the data section "
                f"(bytes {len(MAGIC)} to {data_end})"
            )
        if (offset, length) not in held_set:
            raise ContainerError(f"the summary lists a {what} at byte {offset} ({length:,} bytes) that the data section does not hold")
    missing = [offset for offset, length in held if (offset, length) not in seen]
    if missing:
        raise ContainerError(f"the summary does not list the {what} at byte {missing[0]}")


def _read_at(f: IO[bytes], offset: int, n: int) -> bytes:
    f.seek(offset)
    return f.read(n)


def _crc_of_range(f: IO[bytes], start: int, end: int) -> int:
    crc, pos = 0, start
    while pos < end:
        block = _read_at(f, pos, min(1 << 20, end - pos))
        if not block:
            break
        crc = zlib.crc32(block, crc)
        pos += len(block)
    return crc
