"""Reads a pbmsim MCAP log back: run metadata, scene, state frames, diagnostics and events.

A finished log (footer and closing magic present) is read through its index, with every CRC the
format has checked: chunks, the summary, the data section and the scene attachment. A log whose
run was killed has no footer: it is read linearly up to the last complete chunk and marked
``truncated``. Whatever the bytes, the result is a :class:`Log` or a :class:`LogError`.
"""

from __future__ import annotations

import json
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader

from pbmsim.errors import LogError, Position
from pbmsim.log.cdr import STATE_SCHEMA_NAME, CdrError, decode_state
from pbmsim.log.writer import (
    DIAGNOSTICS_TOPIC,
    EVENTS_TOPIC,
    PROFILE,
    RUN_END_METADATA,
    RUN_METADATA,
    SCENE_MEDIA_TYPE,
    STATE_TOPIC,
)

MAGIC = b"\x89MCAP0\r\n"
_FOOTER = struct.Struct("<BQQQI")  # opcode, length, summary_start, summary_offset_start, crc
_DATA_END = struct.Struct("<BQI")  # opcode, length, data_section_crc
_BLOCK = 1 << 20
_RERUN = "run the scene again, or restore the log from a copy"


@dataclass(frozen=True)
class StateFrame:
    """One state frame: time ``t`` [s], solver ``step``, particle ``layout`` id, and flat
    row-major (n, d) float64 positions ``x`` [m] and velocities ``v`` [m/s] (read-only views)."""

    t: float
    step: int
    layout: int
    x: np.ndarray
    v: np.ndarray


@dataclass
class Log:
    """Everything a pbmsim log holds, in simulated-time order."""

    path: Path
    run: dict[str, str]  # the pbmsim.run metadata
    run_end: dict[str, str] | None  # the pbmsim.run_end metadata; None if the run never wrote it
    scene_name: str
    scene_bytes: bytes
    frames: list[StateFrame] = field(default_factory=list)
    diagnostics: list[dict] = field(default_factory=list)  # each with its "t" [s]
    events: list[dict] = field(default_factory=list)  # each with "t" [s] and "kind"
    truncated: bool = False  # no valid footer (a killed run): read linearly up to the damage

    @property
    def status(self) -> str:
        """``ok``, ``failed``, ``interrupted`` (from ``pbmsim.run_end``), or ``truncated``."""
        if self.truncated or self.run_end is None:
            return "truncated"
        return self.run_end.get("status", "unknown")

    @property
    def truncated_after(self) -> float | None:
        """Simulated time [s] of the last frame of a truncated log (None if complete or empty)."""
        return self.frames[-1].t if self.truncated and self.frames else None


@dataclass
class _Records:
    """The raw MCAP records that a log is assembled from, whichever way they were read."""

    header: Header | None = None
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    stopped_by: str = ""  # why a linear read stopped early


class _Corrupt(Exception):
    """A damaged complete file; the message says where."""


def read_log(path: str | Path, *, validate_crcs: bool = True) -> Log:
    """Read a log written by :class:`pbmsim.log.writer.LogWriter`; raise LogError if it isn't one."""
    path = Path(path)

    def error(message: str) -> LogError:
        return LogError.at(Position(str(path)), message)

    try:
        f = open(path, "rb")
    except FileNotFoundError:
        raise error("no such file; give the path of a log written by `pbmsim run`") from None
    except IsADirectoryError:
        raise error("is a directory, not a log; give the path of a .mcap file") from None
    except OSError as exc:
        raise error(f"cannot open the log ({exc.strerror}); check its permissions") from None
    with f:
        head = f.read(len(MAGIC))
        if not head:
            raise error("the file is empty: no log was written to it; run the scene again")
        if head != MAGIC:
            raise error(f"not an MCAP file (it starts with {head!r}); give a log written by `pbmsim run`")
        size = f.seek(0, 2)
        f.seek(size - len(MAGIC))
        complete = size >= 2 * len(MAGIC) + _FOOTER.size and f.read(len(MAGIC)) == MAGIC
        try:
            if complete:
                records = _read_indexed(f, size, validate_crcs)
            else:
                records = _read_linear(f, validate_crcs)
            return _assemble(path, records, truncated=not complete, size=size)
        except _Corrupt as exc:
            raise error(f"{exc}: the file is corrupt; {_RERUN}") from None
        except LogError:
            raise
        except MemoryError:
            raise error(f"not enough memory to read the log (or a damaged length in it); {_RERUN}") from None
        except Exception as exc:  # any parse failure of damaged bytes
            raise error(f"the file is corrupt ({type(exc).__name__}: {exc}); {_RERUN}") from None


def _read_indexed(f: IO[bytes], size: int, validate: bool) -> _Records:
    """Read a complete file through its summary; the container CRCs are checked if ``validate``."""
    summary_at = _check_summary_crc(f, size) if validate else 0
    f.seek(0)
    reader = make_reader(f, validate_crcs=validate)
    out = _Records(header=reader.get_header())
    summary = reader.get_summary()
    out.metadata = list(reader.iter_metadata())
    out.attachments = list(reader.iter_attachments())
    if summary is not None:
        out.schemas, out.channels = dict(summary.schemas), dict(summary.channels)
        if validate:
            for record, index in zip(out.attachments, summary.attachment_indexes):
                _check_attachment_crc(f, record, index.offset + index.length)
    try:
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if schema is not None:
                out.schemas.setdefault(schema.id, schema)
            out.channels.setdefault(channel.id, channel)
            out.messages.append(message)
    except CRCValidationError as exc:
        chunk = exc.record
        offsets = [
            i.chunk_start_offset
            for i in (summary.chunk_indexes if summary else [])
            if (i.message_start_time, i.message_end_time, i.uncompressed_size)
            == (chunk.message_start_time, chunk.message_end_time, chunk.uncompressed_size)
        ]
        where = f" at byte {offsets[0]}" if offsets else ""
        raise _Corrupt(f"CRC mismatch in chunk{where}") from None
    if validate and summary_at:
        _check_data_crc(f, summary_at)
    return out


def _read_linear(f: IO[bytes], validate: bool) -> _Records:
    """Read a file without footer record by record; stop at the first damaged or missing byte.

    Chunks are decoded whole or not at all, so only complete, CRC-valid chunks contribute.
    """
    out = _Records()
    f.seek(0)
    try:
        for record in StreamReader(f, validate_crcs=validate).records:
            if isinstance(record, Header):
                out.header = record
            elif isinstance(record, Metadata):
                out.metadata.append(record)
            elif isinstance(record, Attachment):
                if validate:
                    _check_attachment_crc(f, record, f.tell())
                out.attachments.append(record)
            elif isinstance(record, Schema):
                out.schemas[record.id] = record
            elif isinstance(record, Channel):
                out.channels[record.id] = record
            elif isinstance(record, Message):
                out.messages.append(record)
    except Exception as exc:  # the torn end of a killed run, or damage: keep what came before
        torn = not _read_at(f, f.tell(), 1)  # the error came from running out of bytes
        out.stopped_by = "the file ends inside a record" if torn else str(exc) or type(exc).__name__
    # The indexed reader yields messages in log-time order; match it (stable for equal times).
    out.messages.sort(key=lambda m: m.log_time)
    return out


def _assemble(path: Path, rec: _Records, *, truncated: bool, size: int) -> Log:
    def error(message: str) -> LogError:
        return LogError.at(Position(str(path)), message)

    def cut(what: str) -> str:
        why = rec.stopped_by or "no footer"
        return f"the log is cut off or damaged before {what} ({why}; {size} bytes): nothing to recover"
    ours = rec.header is None or rec.header.profile == PROFILE
    metadata = {}
    for record in rec.metadata:
        metadata.setdefault(record.name, dict(record.metadata))
    if RUN_METADATA not in metadata:
        if truncated and ours:
            raise error(f"{cut(f'its {RUN_METADATA} metadata')}; {_RERUN}")
        library = rec.header.library if rec.header else "unknown"
        raise error(
            f"MCAP file written by another tool ({library!r}): no {RUN_METADATA} metadata; "
            "give a log written by `pbmsim run`"
        )
    scene = next((a for a in rec.attachments if a.media_type == SCENE_MEDIA_TYPE), None)
    if scene is None:
        if truncated:
            raise error(f"{cut('the scene attachment')}; {_RERUN}")
        raise error(f"the log has no scene attachment ({SCENE_MEDIA_TYPE}); {_RERUN}")

    topics = {c.topic: c for c in rec.channels.values()}
    state = topics.get(STATE_TOPIC)
    if state is None and not truncated:
        raise error(f"MCAP file written by another tool: no {STATE_TOPIC} channel")
    if state is not None:
        schema = rec.schemas.get(state.schema_id)
        name = schema.name if schema else "none"
        if name != STATE_SCHEMA_NAME or state.message_encoding != "cdr":
            raise error(
                f"MCAP file written by another tool: {STATE_TOPIC} is {state.message_encoding!r} "
                f"with schema {name!r}, not 'cdr' with {STATE_SCHEMA_NAME!r}"
            )

    log = Log(
        path=path,
        run=metadata[RUN_METADATA],
        run_end=metadata.get(RUN_END_METADATA),
        scene_name=scene.name,
        scene_bytes=bytes(scene.data),
        truncated=truncated,
    )
    for message in rec.messages:
        channel = rec.channels.get(message.channel_id)
        topic = channel.topic if channel else None
        where = f"{topic} message {message.sequence} at {message.log_time} ns"
        try:
            if topic == STATE_TOPIC:
                log.frames.append(StateFrame(*decode_state(message.data)))
            elif topic == DIAGNOSTICS_TOPIC:
                log.diagnostics.append(_json_object(message.data))
            elif topic == EVENTS_TOPIC:
                log.events.append(_json_object(message.data))
            # Other topics (added by later versions or other tools) are skipped.
        except (CdrError, ValueError) as exc:
            raise error(f"{where} is malformed ({exc}); the log is corrupt; {_RERUN}") from None
    return log


def _json_object(data: bytes) -> dict[str, Any]:
    value = json.loads(data)
    if not isinstance(value, dict):
        raise ValueError(f"expected a JSON object, got {type(value).__name__}")
    return value


def _read_at(f: IO[bytes], offset: int, n: int) -> bytes:
    """Read ``n`` bytes at ``offset`` without moving the stream (a linear read may be going on)."""
    back = f.tell()
    try:
        f.seek(offset)
        return f.read(n)
    finally:
        f.seek(back)


def _crc_of_range(f: IO[bytes], start: int, end: int) -> int:
    crc, f_pos = 0, start
    while f_pos < end:
        block = _read_at(f, f_pos, min(_BLOCK, end - f_pos))
        if not block:
            break
        crc = zlib.crc32(block, crc)
        f_pos += len(block)
    return crc


def _check_summary_crc(f: IO[bytes], size: int) -> int:
    """Check the footer's CRC over the summary; return where the summary (or footer) starts."""
    footer_at = size - len(MAGIC) - _FOOTER.size
    opcode, length, summary_start, _, crc = _FOOTER.unpack(_read_at(f, footer_at, _FOOTER.size))
    if opcode != Opcode.FOOTER or length != _FOOTER.size - 9:
        raise _Corrupt(f"no MCAP footer at byte {footer_at}")
    begin = summary_start or footer_at
    if not len(MAGIC) <= begin <= footer_at:
        raise _Corrupt(f"the footer points to byte {begin}, outside the file")
    # The CRC covers the summary and the footer up to (not including) the CRC field itself.
    if crc and _crc_of_range(f, begin, size - len(MAGIC) - 4) != crc:
        raise _Corrupt(f"CRC mismatch in the summary section at byte {begin}")
    return begin


def _check_data_crc(f: IO[bytes], summary_at: int) -> None:
    """Check the data-section CRC in the DataEnd record just before the summary, if present."""
    data_end_at = summary_at - _DATA_END.size
    if data_end_at < len(MAGIC):
        return
    opcode, length, crc = _DATA_END.unpack(_read_at(f, data_end_at, _DATA_END.size))
    if opcode != Opcode.DATA_END or length != 4 or crc == 0:
        return  # laid out differently (another writer) or written without a data CRC
    if _crc_of_range(f, 0, data_end_at) != crc:
        raise _Corrupt(f"CRC mismatch in the data section (bytes 0 to {data_end_at})")


def _check_attachment_crc(f: IO[bytes], a: Attachment, end: int) -> None:
    """Check an attachment's CRC (the mcap package skips it); ``end`` is where its record ends."""
    (stored,) = struct.unpack("<I", _read_at(f, end - 4, 4))
    if stored == 0:  # written without CRC
        return
    name, media = a.name.encode(), a.media_type.encode()
    body = b"".join(
        [
            struct.pack("<QQI", a.log_time, a.create_time, len(name)),
            name,
            struct.pack("<I", len(media)),
            media,
            struct.pack("<Q", len(a.data)),
            a.data,
        ]
    )
    if zlib.crc32(body) != stored:
        raise _Corrupt(f"CRC mismatch in attachment {a.name!r} ending at byte {end}")
