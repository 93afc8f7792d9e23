"""A pbmsim log taken apart into its MCAP records and put back together, for fuzzing the reader.

``parse`` splits a log into its records (chunks into the records they hold); ``emit`` writes a
model back with every length, index, offset and CRC recomputed, so that an edit of a record's
fields reaches the reader's checks instead of being stopped by a CRC. ``split`` spreads a
chunk's messages over several chunks; ``zeros`` makes a small compressed payload that expands to
many zero bytes. Used by benchmarks/log_mutations.py and tests/log/test_hostile_logs.py.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

import lz4.frame
import zstandard

MAGIC = b"\x89MCAP0\r\n"
HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK = 1, 2, 3, 4, 5, 6
MESSAGE_INDEX, CHUNK_INDEX, ATTACHMENT, ATTACHMENT_INDEX, STATISTICS = 7, 8, 9, 10, 11
METADATA, METADATA_INDEX, DATA_END = 12, 13, 15


def _s(text: str | bytes) -> bytes:
    raw = text.encode() if isinstance(text, str) else text
    return struct.pack("<I", len(raw)) + raw


def _map(entries: dict[str, str]) -> bytes:
    inner = b"".join(_s(k) + _s(v) for k, v in entries.items())
    return struct.pack("<I", len(inner)) + inner


def _rec(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


class _Cur:
    def __init__(self, data: bytes):
        self.d, self.p = data, 0

    def take(self, n):
        out = self.d[self.p : self.p + n]
        self.p += n
        return out

    def u(self, fmt):
        (v,) = struct.unpack_from(fmt, self.d, self.p)
        self.p += struct.calcsize(fmt)
        return v

    def s(self):
        return self.take(self.u("<I")).decode()


@dataclass
class Msg:
    channel: int
    seq: int
    log_time: int
    data: bytes

    def encode(self) -> bytes:
        return _rec(MESSAGE, struct.pack("<HIQQ", self.channel, self.seq, self.log_time, self.log_time) + self.data)


@dataclass
class Raw:
    opcode: int
    body: bytes

    def encode(self) -> bytes:
        return _rec(self.opcode, self.body)


@dataclass
class Chunk:
    records: list  # Msg or Raw (schemas, channels)
    compression: str = "lz4"
    declared: int | None = None  # uncompressed size written, if not the true one
    payload: bytes | None = None  # compressed bytes written, if not the true ones

    def encode(self) -> bytes:
        inner = b"".join(r.encode() for r in self.records)
        times = [r.log_time for r in self.records if isinstance(r, Msg)] or [0]
        payload = self.payload if self.payload is not None else compress(inner, self.compression)
        size = len(inner) if self.declared is None else self.declared
        body = struct.pack("<QQQI", min(times), max(times), size, zlib.crc32(inner)) + _s(self.compression)
        return _rec(CHUNK, body + struct.pack("<Q", len(payload)) + payload)


@dataclass
class Meta:
    name: str
    entries: dict

    def encode(self) -> bytes:
        return _rec(METADATA, _s(self.name) + _map(self.entries))


@dataclass
class Attach:
    name: str
    media: str
    data: bytes

    def encode(self) -> bytes:
        body = struct.pack("<QQ", 0, 0) + _s(self.name) + _s(self.media) + struct.pack("<Q", len(self.data)) + self.data
        return _rec(ATTACHMENT, body + struct.pack("<I", zlib.crc32(body)))


@dataclass
class Model:
    """A log as records: the data section (header first) and the summary's schemas/channels."""

    data: list
    defs: list  # Raw schema and channel records of the summary
    index_tweak: str = ""  # how to damage the chunk indexes: dup, many, shift, outside, drop
    stats_tweak: int = 0


def compress(inner: bytes, how: str) -> bytes:
    if how == "lz4":
        return lz4.frame.compress(inner)
    if how == "zstd":
        return zstandard.ZstdCompressor().compress(inner)
    return inner


def decompress(payload: bytes, how: str) -> bytes:
    if how == "lz4":
        return lz4.frame.decompress(payload)
    if how == "zstd":
        return zstandard.ZstdDecompressor().decompress(payload)
    return payload


def records(data: bytes, start: int, end: int):
    pos = start
    while pos + 9 <= end:
        opcode, length = struct.unpack_from("<BQ", data, pos)
        yield opcode, data[pos + 9 : pos + 9 + length], pos
        pos += 9 + length


def parse(data: bytes) -> Model:
    """A complete, valid log as a Model."""
    model = Model([], [])
    (summary_start,) = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)
    for opcode, body, _ in records(data, 8, summary_start or len(data)):
        if opcode == DATA_END:
            break
        c = _Cur(body)
        if opcode == CHUNK:
            c.take(28)
            how = c.s()
            inner = decompress(c.take(c.u("<Q")), how)
            model.data.append(Chunk([_inner(op, b) for op, b, _ in records(inner, 0, len(inner))], how))
        elif opcode == METADATA:
            name = c.s()
            c.u("<I")
            entries = {}
            while c.p < len(body):
                entries[c.s()] = c.s()
            model.data.append(Meta(name, entries))
        elif opcode == ATTACHMENT:
            c.take(16)
            name, media = c.s(), c.s()
            model.data.append(Attach(name, media, c.take(c.u("<Q"))))
        elif opcode != MESSAGE_INDEX:
            model.data.append(Raw(opcode, body))
    for opcode, body, _ in records(data, summary_start, len(data) - 8 - 29):
        if opcode in (SCHEMA, CHANNEL):
            model.defs.append(Raw(opcode, body))
    return model


def _inner(opcode: int, body: bytes):
    if opcode == MESSAGE:
        channel, seq, log_time, _ = struct.unpack_from("<HIQQ", body)
        return Msg(channel, seq, log_time, body[22:])
    return Raw(opcode, body)


def emit(model: Model) -> bytes:
    """The bytes of a Model, with every offset, index and CRC recomputed (then damaged as the
    model's tweaks say)."""
    out = bytearray(MAGIC)
    chunks, attachments, metas, messages = [], [], [], 0
    for r in model.data:
        at, raw = len(out), r.encode()
        out += raw
        if isinstance(r, Chunk):
            times = [m.log_time for m in r.records if isinstance(m, Msg)] or [0]
            messages += sum(isinstance(m, Msg) for m in r.records)
            chunks.append((min(times), max(times), at, len(raw), r.compression, len(r.payload or b""), r.declared or 0))
        elif isinstance(r, Attach):
            attachments.append((at, len(raw), r.name, r.media, len(r.data)))
        elif isinstance(r, Meta):
            metas.append((at, len(raw), r.name))
        elif isinstance(r, Msg):
            messages += 1
    out += _rec(DATA_END, struct.pack("<I", zlib.crc32(out)))
    data_end = len(out)
    summary_start = len(out)
    for d in model.defs:
        out += d.encode()
    out += _rec(STATISTICS, struct.pack("<QHIIII", messages + model.stats_tweak, 3, 3, len(attachments), len(metas), len(chunks))
                + struct.pack("<QQ", 0, 0) + struct.pack("<I", 0))
    for index in _tweak_indexes(chunks, model.index_tweak, data_end):
        start, end, at, length, how, csize, usize = index
        out += _rec(CHUNK_INDEX, struct.pack("<QQQQ", start, end, at, length) + struct.pack("<I", 0)
                    + struct.pack("<Q", 0) + _s(how) + struct.pack("<QQ", csize, usize))
    for at, length, name, media, size in attachments:
        out += _rec(ATTACHMENT_INDEX, struct.pack("<QQQQQ", at, length, 0, 0, size) + _s(name) + _s(media))
    for at, length, name in metas:
        out += _rec(METADATA_INDEX, struct.pack("<QQ", at, length) + _s(name))
    footer = struct.pack("<BQQQ", FOOTER, 20, summary_start, 0)
    crc = zlib.crc32(footer, zlib.crc32(bytes(out[summary_start:])))
    return bytes(out + footer + struct.pack("<I", crc) + MAGIC)


def _tweak_indexes(chunks: list, how: str, data_end: int) -> list:
    if not chunks or not how:
        return chunks
    if how == "dup":
        return chunks + chunks[:1]
    if how == "many":
        return chunks + chunks[:1] * 20_000
    if how == "drop":
        return chunks[1:]
    first = list(chunks[0])
    first[2] += 1 if how == "shift" else data_end
    return [tuple(first)] + chunks[1:]

def state_channel(model: Model) -> int:
    """The id of the log's state channel."""
    for c in [*model.defs, *(r for ch in model.data if isinstance(ch, Chunk) for r in ch.records)]:
        if isinstance(c, Raw) and c.opcode == CHANNEL:
            channel_id = struct.unpack_from("<H", c.body)[0]
            if b"/pbmsim/state" in c.body:
                return channel_id
    return 1


_ZEROS: dict = {}


def zeros(how: str, size: int) -> bytes:
    """``size`` zero bytes compressed as one LZ4 or zstd frame, made 1 MiB at a time (so the
    fuzzing process itself never holds the expanded bytes) and kept for later cases."""
    if (how, size) not in _ZEROS:
        block = bytes(1 << 20)
        if how == "zstd":
            z = zstandard.ZstdCompressor().compressobj(size=size)
            parts = [z.compress(block) for _ in range(size >> 20)] + [z.flush()]
        else:
            z = lz4.frame.LZ4FrameCompressor()
            parts = [z.begin(size)] + [z.compress(block) for _ in range(size >> 20)] + [z.flush()]
        _ZEROS[how, size] = b"".join(parts)
    return _ZEROS[how, size]


def split(model: Model, pieces: int) -> Model:
    """The same log with its one chunk's messages in ``pieces`` chunks (as a longer run has)."""
    out = Model([], list(model.defs))
    for r in model.data:
        if not isinstance(r, Chunk):
            out.data.append(r)
            continue
        defs = [x for x in r.records if not isinstance(x, Msg)]
        msgs = [x for x in r.records if isinstance(x, Msg)]
        step = max(1, -(-len(msgs) // pieces))
        for k in range(0, len(msgs), step):
            out.data.append(Chunk((defs if k == 0 else []) + msgs[k : k + step], r.compression))
    return out
