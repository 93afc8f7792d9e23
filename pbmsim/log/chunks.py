"""Expanding one MCAP chunk of a log within a bound, and the records inside it.

A chunk declares the size it expands to. That size is checked against the bound before any
byte is decompressed, and the decompressor is never asked for more than the declared size
(plus one byte, to notice a payload that expands further), so a few kB of LZ4 or zstd that
would expand to a GiB cost what the bound allows, not a GiB.
"""

from __future__ import annotations

import io
import zlib
from collections.abc import Iterator

from pbmsim.log.records import (
    CHANNEL,
    MESSAGE,
    RECORD_HEAD,
    SCHEMA,
    Body,
    ChunkHead,
    ContainerError,
    LimitExceeded,
)

#: The compressions a chunk may use (the empty string: stored as it is).
COMPRESSIONS = ("", "lz4", "zstd")


def expand(head: ChunkHead, at: int, bound: int, *, validate: bool) -> bytes:
    """The records of the chunk at byte ``at``, at most ``bound`` bytes; ContainerError if the
    chunk is damaged, LimitExceeded (before decompressing) if it declares more than ``bound``."""
    where = f"the chunk at byte {at}"
    size = head.uncompressed_size
    if head.compression not in COMPRESSIONS:
        raise ContainerError(f"{where} uses the compression {head.compression[:20]!r}, not lz4, zstd or none")
    if size > bound:
        raise LimitExceeded(
            f"{where} declares {size:,} bytes of records; a chunk of this log may hold at most {bound:,}",
            "chunk_bytes",
        )
    try:
        data = _decompress(head, size)
    except ContainerError:
        raise
    except Exception as exc:  # the decompressors' own errors for damaged payloads
        raise ContainerError(f"{where} does not decompress ({type(exc).__name__})") from None
    if len(data) != size:
        more = "more" if len(data) > size else f"only {len(data):,}"
        raise ContainerError(f"{where} declares {size:,} bytes of records but expands to {more}")
    if validate and head.uncompressed_crc and zlib.crc32(data) != head.uncompressed_crc:
        raise ContainerError(f"CRC mismatch in {where}")
    return data


def _decompress(head: ChunkHead, size: int) -> bytes:
    """At most ``size + 1`` bytes of the payload, decompressed."""
    if head.compression == "":
        return bytes(head.payload)
    if head.compression == "lz4":
        import lz4.frame

        d = lz4.frame.LZ4FrameDecompressor()
        out = d.decompress(bytes(head.payload), max_length=size + 1)
        if len(out) == size and not d.eof:
            raise ContainerError(f"an LZ4 payload does not end after its {size:,} bytes")
        return out
    import zstandard

    reader = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(head.payload))
    parts, got = [], 0
    while got <= size:
        part = reader.read(size + 1 - got)
        if not part:
            break
        parts.append(part)
        got += len(part)
    return b"".join(parts)


def records(data: bytes, at: int) -> Iterator[tuple[int, Body]]:
    """(opcode, body) of every record inside the expanded chunk that starts at byte ``at``:
    schemas, channels and messages only, each inside the chunk."""
    view = memoryview(data)
    pos = 0
    while pos < len(view):
        if len(view) - pos < RECORD_HEAD.size:
            raise ContainerError(f"the chunk at byte {at} ends inside a record header (at {pos} of its records)")
        opcode, length = RECORD_HEAD.unpack_from(view, pos)
        body_at = pos + RECORD_HEAD.size
        if length > len(view) - body_at:
            raise ContainerError(
                f"a record in the chunk at byte {at} declares {length:,} bytes, more than the chunk holds"
            )
        if opcode not in (SCHEMA, CHANNEL, MESSAGE):
            raise ContainerError(f"the chunk at byte {at} holds a record of opcode {opcode:#04x}, which chunks may not")
        yield opcode, Body(view[body_at : body_at + length], at, "a record in the chunk")
        pos = body_at + length
