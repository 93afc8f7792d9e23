"""Mutations of pbmsim logs, and the log-reading commands run on each, for fuzzing the reader.

Structural mutations edit a log's records (benchmarks/mcap_model.py) and emit it again with
valid lengths, indexes and CRCs, so that they reach the reader's checks; raw mutations (cutting,
flipping bits, rewriting a length) act on the bytes themselves. ``run_case`` runs ``read_log``,
``pbmsim replay`` (summary), ``pbmsim diff`` against the original, the comparison ``pbmsim
check`` makes, the arrays of ``pbmsim.read_log`` and, on request, ``plot`` and ``replay
--verify``, each under a wall-time guard. Used by benchmarks/log_fuzz.py and tests/log/test_log_fuzz.py.
"""

from __future__ import annotations

import json
import random
import signal
import struct
import time
import traceback
from dataclasses import dataclass, field, replace
from pathlib import Path

from mcap_model import Attach, Chunk, Meta, Model, Msg, Raw, compress, emit, records, state_channel, zeros

# -- mutations ---------------------------------------------------------------------------------

DEEP = "[" * 50_000 + "]" * 50_000


def _messages(model: Model) -> list[tuple[Chunk, int]]:
    return [(c, i) for c in model.data if isinstance(c, Chunk) for i, r in enumerate(c.records) if isinstance(r, Msg)]




def _edit_message(rng: random.Random, model: Model) -> None:
    found = _messages(model)
    if not found:
        return
    chunk, i = rng.choice(found)
    m = chunk.records[i]
    state = m.channel == state_channel(model)
    how = rng.choice(["dup", "drop", "seq", "time", "t", "payload", "nx", "layout", "json", "swap"])
    if how == "dup":
        chunk.records.insert(i, replace(m))
    elif how == "drop":
        del chunk.records[i]
    elif how == "seq":
        m.seq = rng.choice([0, m.seq + 1, max(m.seq - 1, 0), 2**32 - 1])
    elif how == "time":
        m.log_time = rng.choice([0, m.log_time + 1, 2**64 - 1, m.log_time * 2])
    elif how == "swap" and i + 1 < len(chunk.records):
        chunk.records[i], chunk.records[i + 1] = chunk.records[i + 1], chunk.records[i]
    elif state and how in ("t", "payload", "nx", "layout"):
        d = bytearray(m.data)
        if how == "t" and len(d) >= 12:
            d[4:12] = struct.pack("<d", rng.choice([float("nan"), float("inf"), -1.0, 1e300, 0.0]))
        elif how == "payload" and len(d) > 28:
            k = rng.randrange(28, len(d) - 7)
            d[k : k + 8] = struct.pack("<d", struct.unpack_from("<d", d, k)[0] + 1.0)
        elif how == "nx" and len(d) >= 28:
            d[24:28] = struct.pack("<I", rng.choice([0, 1, 2**32 - 1, struct.unpack_from("<I", d, 24)[0] + 2]))
        elif len(d) >= 24:
            d[20:24] = struct.pack("<I", rng.choice([1, 7, 2**32 - 1]))
        m.data = bytes(d)
    elif not state:
        m.data = rng.choice([DEEP.encode(), b"NaN", b"[1,2]", b"\xff\xfe", b'{"t": 1e999}', b'{"t": "x", "kind": 3}',
                             b'{"kind": "layout", "layout": 1, "particle_names": 5, "t": 0}', b"{}" * 3,
                             json.dumps({"t": m.log_time / 1e9, "kind": "layout", "layout": 1,
                                         "particle_names": ["a"] * 3, "groups": 7}).encode()])


def _edit_metadata(rng: random.Random, model: Model) -> None:
    metas = [r for r in model.data if isinstance(r, Meta)]
    if not metas:
        return
    meta = metas[0] if rng.random() < 0.8 else rng.choice(metas)
    key = rng.choice(["particle_names", "groups", "fixed", "dim", "particles", "scene_sha256", "dt", "duration",
                      "status", "output_interval", "solver", "fingerprint"])
    value = rng.choice([DEEP, "5", "[1,2]", '{"a": 3}', '{"a": {"start": -1, "shape": [2]}}', '["x"]', "[1000000000]",
                        '["a","a"]', "4", "x", "", "NaN", "{" * 70 + "}" * 70, "\x00\u202e", "1e999", '{"g": {"start": 0, "shape": "ab"}}'])
    how = rng.random()
    if how < 0.7:
        meta.entries[key] = value
    elif how < 0.8:
        meta.entries.pop(key, None)
    elif how < 0.9:
        meta.entries.update({f"k{i}": "v" for i in range(rng.choice([100, 20_000]))})
    else:
        model.data.insert(model.data.index(meta) + 1, Meta(meta.name, dict(meta.entries)))


def _edit_attachment(rng: random.Random, model: Model) -> None:
    atts = [r for r in model.data if isinstance(r, Attach)]
    if not atts:
        return
    a = atts[0]
    how = rng.choice(["data", "deep", "media", "second", "drop"])
    if how == "data":
        a.data = rng.choice([b"", b"\xff" * 10, b"version: 1\n", rng.randbytes(200)])
    elif how == "deep":
        a.data = b"x: " + b"[" * 10_000 + b"]" * 10_000 + b"\n"
    elif how == "media":
        a.media = "text/plain"
    elif how == "second":
        model.data.insert(model.data.index(a), Attach("other.yaml", a.media, b"a: 1\n"))
    else:
        model.data.remove(a)


def _edit_chunks(rng: random.Random, model: Model, other: Model) -> None:
    chunks = [i for i, r in enumerate(model.data) if isinstance(r, Chunk)]
    if not chunks:
        return
    k = rng.choice(chunks)
    c = model.data[k]
    how = rng.choice(["dup", "drop", "swap", "splice", "declared", "bomb", "zstd-bomb", "label", "index", "stats",
                      "unknown", "drop-defs", "none"])
    if how == "dup":
        model.data.insert(k, replace(c, records=list(c.records)))
    elif how == "drop":
        del model.data[k]
    elif how == "swap" and len(chunks) > 1:
        j = rng.choice(chunks)
        model.data[k], model.data[j] = model.data[j], model.data[k]
    elif how == "splice":
        theirs = [r for r in other.data if isinstance(r, Chunk)]
        if theirs:
            model.data.insert(k + rng.randrange(2), replace(rng.choice(theirs)))
    elif how == "declared":
        c.declared = rng.choice([0, 1, 2**30, 2**64 - 1, len(b"".join(r.encode() for r in c.records)) + rng.choice([-1, 1])])
    elif how in ("bomb", "zstd-bomb"):
        c.compression = "lz4" if how == "bomb" else "zstd"
        size = rng.choice([64 << 20, 1 << 30])
        c.payload = zeros(c.compression, size)
        c.declared = rng.choice([size, 1000])
    elif how == "label":
        c.compression = rng.choice(["zstd", "lz4", "", "brotli"])
        c.payload = compress(b"".join(r.encode() for r in c.records), rng.choice(["zstd", "lz4", ""]))
    elif how == "index":
        model.index_tweak = rng.choice(["dup", "many", "shift", "outside", "drop"])
    elif how == "stats":
        model.stats_tweak = rng.choice([-1, 1, 1000])
    elif how == "unknown":
        c.records.insert(rng.randrange(len(c.records) + 1), Raw(rng.choice([0, 2, 6, 0x80]), rng.randbytes(rng.randrange(20))))
    elif how == "drop-defs":
        c.records = [r for r in c.records if isinstance(r, Msg)]
    else:
        c.compression = ""


STRUCTURAL = [_edit_message, _edit_metadata, _edit_attachment]


def mutate(rng: random.Random, original: bytes, model: Model, other: Model) -> tuple[str, bytes]:
    """(family, bytes) of one mutated log."""
    family = rng.choices(["truncate", "flip", "length", "splice-bytes", "records", "records+raw"], [2, 2, 2, 1, 8, 2])[0]
    if family == "truncate":
        return family, original[: rng.randrange(len(original))]
    if family == "flip":
        data = bytearray(original)
        for _ in range(rng.choice([1, 1, 2, 8])):
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        return family, bytes(data)
    if family == "length":
        return family, _rewrite_length(rng, original)
    if family == "splice-bytes":
        a, b = sorted(rng.randrange(len(original)) for _ in range(2))
        return family, original[:a] + original[b:] if rng.random() < 0.5 else original[:b] + original[a:]
    m = Model([_copy(r) for r in model.data], list(model.defs))
    for _ in range(rng.choice([1, 1, 2, 3])):
        edit = rng.choice([*STRUCTURAL, lambda r, mm: _edit_chunks(r, mm, other), lambda r, mm: _edit_chunks(r, mm, other)])
        edit(rng, m)
    data = emit(m)
    if family == "records+raw":
        data = data[: rng.randrange(len(data))] if rng.random() < 0.5 else _rewrite_length(rng, data)
    return family, data


def _copy(r):
    if isinstance(r, Chunk):
        return replace(r, records=[replace(x) for x in r.records])
    if isinstance(r, Meta):
        return replace(r, entries=dict(r.entries))
    return replace(r)


def _rewrite_length(rng: random.Random, data: bytes) -> bytes:
    starts = [pos for _, _, pos in records(data, 8, len(data))]
    if not starts:
        return data
    at = rng.choice(starts)
    out = bytearray(data)
    (old,) = struct.unpack_from("<Q", out, at + 1)
    out[at + 1 : at + 9] = struct.pack("<Q", rng.choice([0, 1, old - 1, old + 1, 2**31, 2**63, 2**64 - 1]) % 2**64)
    return bytes(out)


# -- running the log-reading commands on a case -----------------------------------------------------


class Hang(BaseException):
    """The wall-time guard went off."""


def _alarm(signum, frame):
    raise Hang()


@dataclass
class Outcome:
    family: str
    code: int  # exit code of `pbmsim replay` (0, 2, ...)
    seconds: float
    tracebacks: list[str] = field(default_factory=list)  # "command: exception" for each one
    hang: str = ""


def run_case(path: Path, original: Path, family: str, *, seconds: float = 5.0, verify: bool = False,
             plot: bool = False) -> Outcome:
    """Run every log-reading command on ``path``; each must end in a result or a UserError."""
    from typer.testing import CliRunner

    from pbmsim.cli import app
    from pbmsim.errors import UserError
    from pbmsim.log import read_log
    from pbmsim.log.arrays import read_log as read_arrays
    from pbmsim.tools.diff import compare

    runner = CliRunner()
    out = Outcome(family, -1, 0.0)
    start = time.perf_counter()

    def guarded(name, call):
        previous = signal.signal(signal.SIGALRM, _alarm)
        signal.setitimer(signal.ITIMER_REAL, seconds)
        try:
            return call()
        except UserError:
            return None
        except Hang:
            out.hang = out.hang or name
        except Exception as exc:  # noqa: BLE001 - what the fuzz is looking for
            out.tracebacks.append(f"{name}: {type(exc).__name__}: {str(exc)[:200]}\n{traceback.format_exc(limit=-3)}")
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
        return None

    def cli(name, args):
        result = guarded(name, lambda: runner.invoke(app, args, catch_exceptions=True))
        if result is None:
            return None
        exc = result.exception
        if exc is not None and not isinstance(exc, SystemExit):
            if isinstance(exc, Hang):
                out.hang = out.hang or name
            else:
                text = "".join(traceback.format_exception(exc, limit=-3))
                out.tracebacks.append(f"{name}: {type(exc).__name__}: {str(exc)[:200]}\n{text}")
        elif "Traceback" in (result.output or ""):
            out.tracebacks.append(f"{name}: traceback in output\n{result.output[-2000:]}")
        return result.exit_code

    log = guarded("read_log", lambda: read_log(path))
    guarded("arrays", lambda: read_arrays(path))
    code = cli("replay", ["replay", str(path)])
    out.code = -1 if code is None else code
    cli("diff", ["diff", str(path), str(original)])
    if log is not None:
        reference = read_log(original)
        guarded("check-compare", lambda: compare(log, reference))
    if plot:
        guarded("plot", lambda: _plot(path))
    if verify:
        cli("replay --verify", ["replay", str(path), "--verify"])
    out.seconds = time.perf_counter() - start
    return out


def _plot(path: Path) -> None:
    from pbmsim.tools import plot as draw
    from pbmsim.log.arrays import read_log as read_arrays

    data = read_arrays(path)
    for quantity in ("energy", "trajectory"):
        fig = draw.log_figure(data, quantity, particles=[], axes="xy")
        try:
            import matplotlib.pyplot as plt

            plt.close(fig)
        except Exception:  # noqa: BLE001 - another figure library: nothing to close
            pass
