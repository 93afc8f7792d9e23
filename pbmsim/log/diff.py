"""Compare the state frames of two logs, matched by simulated time — never their container bytes,
which change with chunking, compression and library versions.

A value a (from log A) matches b (from log B, the reference) when their bits are equal, or when
both are finite and |a - b| <= atol + rtol·|b|. With both tolerances 0 (the default) only
bit-identical values match: -0.0 differs from 0.0, and NaN equals NaN only with the same bits.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pbmsim.log.frames import (
    bits,
    component,
    first_flagged,
    format_time,
    format_value,
    json_value,
    match_times,
    pretty_json,
    particles_of,
    rows,
    time_range,
)
from pbmsim.log.reader import Log

QUANTITIES = {"x": "position", "v": "velocity"}
_UNITS = {"position": "m", "velocity": "m/s"}


@dataclass(frozen=True)
class Location:
    """One value compared: where (time [s], particle, component) and both sides."""

    t: float
    particle: str
    component: str  # x[1], v[0], ...
    a: float
    b: float
    error: float  # |a - b|; inf when a NaN meets anything but the same NaN

    def to_json(self) -> dict:
        return {
            "t": self.t,
            "particle": self.particle,
            "component": self.component,
            "a": json_value(self.a),
            "b": json_value(self.b),
            "error": json_value(self.error),
        }


@dataclass(frozen=True)
class Side:
    """What a report says about one of the two logs."""

    path: Path
    frames: int
    status: str  # ok | failed | interrupted | truncated
    truncated_after: float | None  # [s]
    times: list[float] = field(repr=False, default_factory=list)

    @classmethod
    def of(cls, log: Log) -> "Side":
        return cls(log.path, len(log.frames), log.status, log.truncated_after, [f.t for f in log.frames])

    def describe(self) -> str:
        state = self.status
        if state == "truncated":
            after = self.truncated_after
            state = "truncated before its first frame" if after is None else f"truncated after t = {format_time(after)} s"
        return f"{self.path} ({self.frames} frames, {state})"


@dataclass
class Comparison:
    """The outcome of comparing log A against log B."""

    a: Side
    b: Side
    atol: float
    rtol: float
    only_in_a: list[str] = field(default_factory=list)  # particle names
    only_in_b: list[str] = field(default_factory=list)
    dims: tuple[int, int] = (0, 0)
    common: int = 0  # frame times present in both
    differing_frames: int = 0
    first: Location | None = None
    worst: dict[str, Location | None] = field(default_factory=lambda: {"position": None, "velocity": None})

    @property
    def particles_differ(self) -> bool:
        return bool(self.only_in_a or self.only_in_b) or self.dims[0] != self.dims[1]

    @property
    def outcome(self) -> str:
        """``equal``, ``differ``, ``particles differ`` or ``no common frame times``."""
        if self.particles_differ:
            return "particles differ"
        if self.common == 0:
            return "no common frame times"
        return "differ" if self.first is not None else "equal"

    @property
    def equal(self) -> bool:
        return self.outcome == "equal"

    @property
    def same_frame_times(self) -> bool:
        """Whether both logs have exactly the same frames (as a golden check demands)."""
        return self.common == self.a.frames == self.b.frames


def compare(a: Log, b: Log, *, atol: float = 0.0, rtol: float = 0.0) -> Comparison:
    """Compare the frames of ``a`` and ``b`` at their common times; ``b`` is the reference (the
    golden) in the relative tolerance. Tolerances: ``atol`` [m for positions, m/s for
    velocities], ``rtol`` dimensionless. Raises LogError if a log's frames do not fit its own
    particle table."""
    pa, pb = particles_of(a), particles_of(b)
    result = Comparison(Side.of(a), Side.of(b), atol, rtol, dims=(pa.dim, pb.dim))
    result.only_in_a = [n for n in pa.names if pb.index(n) is None]
    result.only_in_b = [n for n in pb.names if pa.index(n) is None]
    if result.particles_differ:
        return result
    # B's rows in A's order: logs of the same scene may list particles differently.
    order = np.array([pb.index(n) for n in pa.names], dtype=np.intp)
    pairs = match_times(result.a.times, result.b.times)
    result.common = len(pairs)
    tolerant = atol > 0 or rtol > 0
    for i, j in pairs:
        t = a.frames[i].t
        mine = dict(zip("xv", rows(a.frames[i], pa)))
        reference = {q: values[order] for q, values in zip("xv", rows(b.frames[j], pb))}
        mismatches = {}
        for q in "xv":
            error, mismatches[q] = _errors(mine[q], reference[q], atol, rtol, tolerant)
            _update_worst(result, q, error, mismatches[q], t, mine[q], reference[q], pa.names)
        hit = first_flagged(mismatches["x"], mismatches["v"])
        if hit is None:
            continue
        result.differing_frames += 1
        if result.first is None:
            row, q, k = hit
            result.first = _location(t, pa.names[row], q, k, mine[q][row, k], reference[q][row, k])
    return result


def _errors(a: np.ndarray, b: np.ndarray, atol: float, rtol: float, tolerant: bool):
    """|a - b| per value (inf where a NaN is involved and the bits differ) and the mismatch mask."""
    same_bits = bits(a) == bits(b)
    with np.errstate(all="ignore"):
        error = np.abs(a - b)
        error = np.where(same_bits, 0.0, np.where(np.isnan(a) | np.isnan(b), np.inf, error))
        within = same_bits
        if tolerant:
            finite = np.isfinite(a) & np.isfinite(b)
            within = same_bits | (finite & (error <= atol + rtol * np.abs(b)))
    return error, ~within


def _update_worst(result, q, error, mismatch, t, a, b, names):
    """Keep the largest |a - b| of quantity ``q`` over the run (the earliest if tied); a bitwise
    difference of size 0 (-0.0 against 0.0) counts when nothing larger is seen."""
    quantity = QUANTITIES[q]
    current = result.worst[quantity]
    if error.size == 0:
        return
    flat = int(np.argmax(error))
    value = float(error.flat[flat])
    if value == 0.0:
        if current is not None or not mismatch.any():
            return
        flat = int(np.flatnonzero(mismatch)[0])
    elif current is not None and value <= current.error:
        return
    row, k = divmod(flat, error.shape[1])
    result.worst[quantity] = _location(t, names[row], q, k, a[row, k], b[row, k])


def _location(t, particle, q, k, a, b) -> Location:
    a, b = float(a), float(b)
    same = struct.pack("<d", a) == struct.pack("<d", b)
    error = 0.0 if same else (float("inf") if a != a or b != b else abs(a - b))
    return Location(t, particle, component(q, k), a, b, error)


# -- reports -------------------------------------------------------------------------------------


def tolerance_text(atol: float, rtol: float) -> str:
    """``bit-identical`` for zero tolerances, else ``atol = …, rtol = …``."""
    if atol == 0 and rtol == 0:
        return "bit-identical"
    return f"atol = {atol:g}, rtol = {rtol:g}"


def _where(loc: Location, labels: tuple[str, str]) -> str:
    return (
        f"t = {format_time(loc.t)} s, particle '{loc.particle}', {loc.component}: "
        f"{labels[0]} = {format_value(loc.a)}, {labels[1]} = {format_value(loc.b)}"
    )


def _result_line(c: Comparison, labels: tuple[str, str]) -> str:
    la, lb = labels
    outcome = c.outcome
    if outcome == "particles differ":
        parts = []
        if c.dims[0] != c.dims[1]:
            parts.append(f"{la} is {c.dims[0]}-D, {lb} is {c.dims[1]}-D")
        if c.only_in_a:
            parts.append(f"only in {la}: {_names(c.only_in_a)}")
        if c.only_in_b:
            parts.append(f"only in {lb}: {_names(c.only_in_b)}")
        return "the particle sets differ: " + "; ".join(parts)
    if outcome == "no common frame times":
        return f"no common frame times ({la}: {time_range(c.a.times)}; {lb}: {time_range(c.b.times)})"
    if outcome == "equal":
        return f"equal at {c.common} common frame times"
    return f"differ in {c.differing_frames} of {c.common} common frame times"


def _names(names: list[str], limit: int = 10) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def format_lines(c: Comparison, labels: tuple[str, str] = ("a", "b")) -> list[str]:
    """The report as lines: result, first divergence, worst errors, frames only on one side."""
    la, lb = labels
    lines = [_result_line(c, labels)]
    if c.particles_differ or c.common == 0:
        return lines
    if c.first is not None:
        lines.append(f"first divergence: {_where(c.first, labels)}")
    for quantity, loc in c.worst.items():
        if loc is None:
            lines.append(f"worst {quantity} error: 0 (bit-identical)")
        else:
            lines.append(
                f"worst {quantity} error: {loc.error:.3g} {_UNITS[quantity]} at {_where(loc, labels)}"
            )
    for label, side in ((la, c.a), (lb, c.b)):
        extra = side.frames - c.common
        if extra:
            lines.append(f"{extra} frame time{'s' if extra != 1 else ''} only in {label}, not compared")
        if side.truncated_after is not None:
            lines.append(f"{label} is truncated after t = {format_time(side.truncated_after)} s")
    return lines


def format_text(c: Comparison) -> str:
    """The ``pbmsim diff`` report."""
    head = [
        f"a: {c.a.describe()}",
        f"b: {c.b.describe()}",
        f"tolerance: |a - b| <= atol + rtol·|b|, {tolerance_text(c.atol, c.rtol)}",
    ]
    return "\n".join(head + format_lines(c)) + "\n"


def to_json(c: Comparison) -> dict:
    """The same content as :func:`format_text`, as one JSON-ready object. Non-finite values are
    the strings "nan", "inf", "-inf"."""

    def side(s: Side) -> dict:
        return {"path": str(s.path), "frames": s.frames, "status": s.status, "truncated_after": s.truncated_after}

    return {
        "outcome": c.outcome,
        "equal": c.equal,
        "a": side(c.a),
        "b": side(c.b),
        "atol": c.atol,
        "rtol": c.rtol,
        "particles": {"only_in_a": c.only_in_a, "only_in_b": c.only_in_b, "dim": {"a": c.dims[0], "b": c.dims[1]}},
        "common_frames": c.common,
        "differing_frames": c.differing_frames,
        "first_divergence": c.first.to_json() if c.first else None,
        "worst": {q: (loc.to_json() if loc else None) for q, loc in c.worst.items()},
    }


def format_json(c: Comparison) -> str:
    return pretty_json(to_json(c))
