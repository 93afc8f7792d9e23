"""The reports of a comparison of two logs (:mod:`pbmsim.tools.diff`): the text of ``pbmsim diff``
and ``pbmsim check``, and the same content as JSON. Particle names and paths in them come from
the logs and are escaped (:mod:`pbmsim.log.untrusted`); JSON escapes on its own."""

from __future__ import annotations

from typing import TYPE_CHECKING

from pbmsim.log.frames import format_time, format_value, pretty_json, time_range
from pbmsim.log.untrusted import plain

if TYPE_CHECKING:
    from pbmsim.tools.diff import Comparison, Location, SetDifference, Side

_UNITS = {"position": "m", "velocity": "m/s"}



def tolerance_text(atol: float, rtol: float) -> str:
    """``bit-identical`` for zero tolerances, else ``atol = …, rtol = …``."""
    if atol == 0 and rtol == 0:
        return "bit-identical"
    return f"atol = {atol:g}, rtol = {rtol:g}"


def _where(loc: Location, labels: tuple[str, str]) -> str:
    return (
        f"t = {format_time(loc.t)} s, particle '{plain(loc.particle)}', {loc.component}: "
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
        shown = [f"{plain(n)} ({labels[0]} has it {when(d.since[n][0])}, {labels[1]} {when(d.since[n][1])})" for n in names[:10]]
        more = f" and {len(names) - 10} more" if len(names) > 10 else ""
        parts.append(f"only in {label}: {', '.join(shown)}{more}")
    return f"at t = {format_time(d.t)} s " + "; ".join(parts)


def _names(names: list[str], limit: int = 10) -> str:
    shown = ", ".join(plain(n) for n in names[:limit])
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
