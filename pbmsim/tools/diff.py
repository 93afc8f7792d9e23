"""Compare the state frames of two logs, matched by simulated time — never their container bytes,
which change with chunking, compression and library versions.

A value a (from log A) matches b (from log B, the reference) when their bits are equal, or when
both are finite and |a - b| <= atol + rtol·|b|. With both tolerances 0 (the default) only
bit-identical values match: -0.0 differs from 0.0, and NaN equals NaN only with the same bits.

Particles are matched by name, in each pair of frames among the particles that both frames
hold: logs whose particles are created mid-run (new layouts) compare cleanly when they create
the same particles at the same times. Names that only one log has anywhere, and particles that
both logs have but from different times, make the particle sets differ.

Frame times must be finite and increase in each log, or nothing is compared (a LogError): a
frame at t = NaN matches no time, and matching by time would skip every frame after it. The
reports are in :mod:`pbmsim.tools.diff_report`.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pbmsim.errors import LogError, Position
from pbmsim.log.frames import (
    bits,
    component,
    first_flagged,
    format_time,
    json_value,
    Layouts,
    layouts_of,
    match_times,
    rows,
    same_time,
)
from pbmsim.log.reader import Log
from pbmsim.log.untrusted import plain, short

QUANTITIES = {"x": "position", "v": "velocity"}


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
class SetDifference:
    """The first common frame time at which particles that both logs have are present in one
    log's frame and not in the other's: they are created at different times."""

    t: float  # [s]
    only_in_a: list[str]  # in A's frame at t, not (yet) in B's
    only_in_b: list[str]
    since: dict[str, tuple[float | None, float | None]]  # name -> from when A and B have it [s]

    def to_json(self) -> dict:
        return {
            "t": self.t,
            "only_in_a": self.only_in_a,
            "only_in_b": self.only_in_b,
            "since": {n: {"a": a, "b": b} for n, (a, b) in self.since.items()},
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
        else:
            state = short(state, 40)
        return f"{plain(self.path)} ({self.frames} frames, {state})"


@dataclass
class Comparison:
    """The outcome of comparing log A against log B."""

    a: Side
    b: Side
    atol: float
    rtol: float
    only_in_a: list[str] = field(default_factory=list)  # particle names, over the whole run
    only_in_b: list[str] = field(default_factory=list)
    dims: tuple[int, int] = (0, 0)
    set_difference: SetDifference | None = None  # particles of both logs, present from other times
    #: Particles a log creates after the other log's last frame: not a difference, not compared.
    late: dict[str, list[str]] = field(default_factory=lambda: {"a": [], "b": []})
    common: int = 0  # frame times present in both
    differing_frames: int = 0
    first: Location | None = None
    worst: dict[str, Location | None] = field(default_factory=lambda: {"position": None, "velocity": None})

    @property
    def names_differ(self) -> bool:
        """Whether a log names particles the other never has, or the dimensions differ."""
        return bool(self.only_in_a or self.only_in_b) or self.dims[0] != self.dims[1]

    @property
    def particles_differ(self) -> bool:
        return self.names_differ or self.set_difference is not None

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
    particle layouts, or if its frame times are not finite and increasing (they could not be
    matched: a frame at t = NaN matches no frame, and would hide every frame after it)."""
    for log in (a, b):
        _check_times(log)
    la, lb = layouts_of(a), layouts_of(b)
    result = Comparison(Side.of(a), Side.of(b), atol, rtol, dims=(la.dim, lb.dim))
    result.only_in_a, result.late["a"] = _only_in(la, lb, result.b.times)
    result.only_in_b, result.late["b"] = _only_in(lb, la, result.a.times)
    if result.names_differ:
        return result
    pairs = match_times(result.a.times, result.b.times)
    result.common = len(pairs)
    tolerant = atol > 0 or rtol > 0
    plans: dict[tuple[int, int], _Plan] = {}
    for i, j in pairs:
        fa, fb = a.frames[i], b.frames[j]
        t = fa.t
        key = (fa.layout, fb.layout)
        plan = plans.get(key)
        if plan is None:
            plan = plans[key] = _Plan.of(la.tables[fa.layout], lb.tables[fb.layout])
        if plan.differs and result.set_difference is None:
            result.set_difference = _set_difference(t, plan, la, lb)
        mine = {q: plan.take_a(values) for q, values in zip("xv", rows(fa, la))}
        reference = {q: plan.take_b(values) for q, values in zip("xv", rows(fb, lb))}
        mismatches = {}
        for q in "xv":
            error, mismatches[q] = _errors(mine[q], reference[q], atol, rtol, tolerant)
            _update_worst(result, q, error, mismatches[q], t, mine[q], reference[q], plan.names)
        hit = first_flagged(mismatches["x"], mismatches["v"])
        if hit is None:
            continue
        result.differing_frames += 1
        if result.first is None:
            row, q, k = hit
            result.first = _location(t, plan.names[row], q, k, mine[q][row, k], reference[q][row, k])
    return result


def _check_times(log: Log) -> None:
    """LogError at the first frame whose time [s] is not finite or not after the one before."""
    before = -math.inf
    for k, frame in enumerate(log.frames):
        t = frame.t
        if not (math.isfinite(t) and t > before):
            after = "" if k == 0 else f", after t = {format_time(before)} s"
            raise LogError.at(Position(plain(log.path)), (
                f"frame {k} is at t = {t!r} s{after}: frame times must be finite and increase, so the frames "
                "cannot be compared; the log is corrupt, run the scene again"))
        before = t


def _only_in(mine: Layouts, other: Layouts, other_times: list[float]) -> tuple[list[str], list[str]]:
    """The particles of ``mine`` that ``other`` never names, and those of them that ``mine``
    creates only after the other log's last frame (the other log ended first: not a difference)."""
    end = other_times[-1] if other_times else None
    missing, late = [], []
    for name in mine.all_names():
        if other.last.index(name) is not None:
            continue
        since = mine.layout_of(name).since
        if since is not None and (end is None or (since > end and not same_time(since, end))):
            late.append(name)
        else:
            missing.append(name)
    return missing, late


@dataclass(frozen=True)
class _Plan:
    """How to compare a frame of layout A with one of layout B: the rows, in each, of the
    particles that both hold (in A's row order), and their names."""

    names: list[str]
    rows_a: np.ndarray | None  # None: every row of A, in order
    rows_b: np.ndarray
    only_a: list[str]
    only_b: list[str]

    @classmethod
    def of(cls, ta, tb) -> "_Plan":
        rows_a = [i for i, name in enumerate(ta.names) if tb.index(name) is not None]
        names = [ta.names[i] for i in rows_a]
        rows_b = np.array([tb.index(n) for n in names], dtype=np.intp)
        only_b = [n for n in tb.names if ta.index(n) is None]
        only_a = [n for n in ta.names if tb.index(n) is None]
        whole = len(rows_a) == ta.count
        return cls(names, None if whole else np.array(rows_a, dtype=np.intp), rows_b, only_a, only_b)

    @property
    def differs(self) -> bool:
        return bool(self.only_a or self.only_b)

    def take_a(self, values: np.ndarray) -> np.ndarray:
        return values if self.rows_a is None else values[self.rows_a]

    def take_b(self, values: np.ndarray) -> np.ndarray:
        return values[self.rows_b]


def _set_difference(t: float, plan: _Plan, la: Layouts, lb: Layouts) -> SetDifference:
    def since(layouts: Layouts, name: str) -> float | None:
        seen = layouts.first_seen.get(name)
        if seen is not None:
            return seen
        layout = layouts.layout_of(name)  # created after the log's last frame
        return layout.since if layout is not None else None

    names = plan.only_a + plan.only_b
    return SetDifference(t, plan.only_a, plan.only_b, {n: (since(la, n), since(lb, n)) for n in names})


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
