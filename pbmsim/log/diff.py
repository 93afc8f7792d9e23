"""Compare the state frames of two logs, matched by simulated time — never their container bytes,
which change with chunking, compression and library versions.

A value a (from log A) matches b (from log B, the reference) when their bits are equal, or when
both are finite and |a - b| <= atol + rtol·|b|. With both tolerances 0 (the default) only
bit-identical values match: -0.0 differs from 0.0, and NaN equals NaN only with the same bits.

Particles are matched by name, in each pair of frames among the particles that both frames
hold: logs whose particles are created mid-run (new layouts) compare cleanly when they create
the same particles at the same times. Names that only one log has anywhere, and particles that
both logs have but from different times, make the particle sets differ.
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
    Layouts,
    layouts_of,
    match_times,
    pretty_json,
    rows,
    same_time,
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
        return f"{self.path} ({self.frames} frames, {state})"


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
    particle layouts."""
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
        if c.set_difference is not None and not c.names_differ:
            parts.append(_set_difference_text(c.set_difference, labels))
        return "the particle sets differ: " + "; ".join(parts)
    if outcome == "no common frame times":
        return f"no common frame times ({la}: {time_range(c.a.times)}; {lb}: {time_range(c.b.times)})"
    if outcome == "equal":
        return f"equal at {c.common} common frame times"
    return f"differ in {c.differing_frames} of {c.common} common frame times"


def _set_difference_text(d: SetDifference, labels: tuple[str, str]) -> str:
    """``at t = 0.5 s only in a: p (a has it from t = 0.5 s, b from t = 0.75 s)``."""

    def when(t: float | None) -> str:
        return "never in a frame" if t is None else f"from t = {format_time(t)} s"

    parts = []
    for label, names in zip(labels, (d.only_in_a, d.only_in_b)):
        if not names:
            continue
        shown = [f"{n} ({labels[0]} has it {when(d.since[n][0])}, {labels[1]} {when(d.since[n][1])})" for n in names[:10]]
        more = f" and {len(names) - 10} more" if len(names) > 10 else ""
        parts.append(f"only in {label}: {', '.join(shown)}{more}")
    return f"at t = {format_time(d.t)} s " + "; ".join(parts)


def _names(names: list[str], limit: int = 10) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def format_lines(c: Comparison, labels: tuple[str, str] = ("a", "b")) -> list[str]:
    """The report as lines: result, first divergence, worst errors, frames only on one side."""
    la, lb = labels
    lines = [_result_line(c, labels)]
    if c.names_differ or c.common == 0:
        return lines
    if c.set_difference is not None:
        lines.append("values compared for the particles present in both frames at each common time")
    if c.first is not None:
        lines.append(f"first divergence: {_where(c.first, labels)}")
    for quantity, loc in c.worst.items():
        if loc is None:
            lines.append(f"worst {quantity} error: 0 (bit-identical)")
        else:
            lines.append(
                f"worst {quantity} error: {loc.error:.3g} {_UNITS[quantity]} at {_where(loc, labels)}"
            )
    for label, other, side, late in ((la, lb, c.a, c.late["a"]), (lb, la, c.b, c.late["b"])):
        extra = side.frames - c.common
        if extra:
            lines.append(f"{extra} frame time{'s' if extra != 1 else ''} only in {label}, not compared")
        if late:
            n = len(late)
            lines.append(
                f"{n} particle{'s' if n != 1 else ''} created in {label} after the last frame of {other}, "
                f"not compared: {_names(late)}"
            )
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
        "particles": {
            "only_in_a": c.only_in_a,
            "only_in_b": c.only_in_b,
            "dim": {"a": c.dims[0], "b": c.dims[1]},
            "differ_at": c.set_difference.to_json() if c.set_difference else None,
            "created_after_the_other_ends": dict(c.late),
        },
        "common_frames": c.common,
        "differing_frames": c.differing_frames,
        "first_divergence": c.first.to_json() if c.first else None,
        "worst": {q: (loc.to_json() if loc else None) for q, loc in c.worst.items()},
    }


def format_json(c: Comparison) -> str:
    return pretty_json(to_json(c))
