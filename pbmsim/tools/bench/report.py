"""Reports of a sweep: the CSV, text and Markdown tables, and the cost to reach a target error.

CSV columns (one row per sweep point; empty cells where nothing was measured):

=====================  ========================================================================
problem, solver        names (``pbmsim bench --problem/--solver``)
knob, value            ``dt`` [s] for fixed-step solvers, ``rtol`` (atol = rtol·1e-2) for adaptive
steps, nfev            steps taken and derivative (force) evaluations — deterministic
time_min_s,            min and median wall time of the timed repeats [s] (noisy on a shared
time_median_s          machine; compare only runs from one machine)
err_final              max |x − x_ref| over free particles and components at the last frame [m]
err_l2                 √(mean over frames, free particles and components of (x − x_ref)²) [m]
err_max                max |x − x_ref| over all frames [m]
observed_order         slope of log err_l2 vs log dt over the finest 4 usable points (dt sweeps)
note                   ``blowup``, ``skipped: …``, ``unsupported: …``, ``timed once`` or empty
observed_order_final   the same slope from err_final (it can hide the order on periodic problems)
energy_err             max_t |E − E_ref(t)| / max_t |E_ref| (dimensionless), where E is defined
pareto                 ``yes`` on the problem's Pareto front (see below), else empty
=====================  ========================================================================

The first 13 columns are the ones issue 6 names; the next two are extras (HARD_CASES §4); ``pareto``
is derived from the others when the CSV is written (``CSV_COLUMNS``).

Pareto front: per problem, across every solver, the points that no other point beats in both wall
time (``time_min_s``) and ``err_l2``: a point is dominated when another is at least as fast *and*
at least as accurate, and strictly better in one of the two. Two points equal in both dominate
neither, so both stay on the front. Only points that ran and were timed take part: blow-ups,
skipped and unsupported rows are never on the front. The errors are deterministic, the times are
not, so on a shared machine points of nearly equal time can swap in and out of the front.

Cost to reach a target L2 error: along one sweep, ordered by force evaluations, the first point at
or below the target is found and log(cost) is interpolated linearly in log(error) between it and
the point before; ``<=`` marks a target already met at the cheapest point that ran (blow-ups do
not count), ``not reached`` a target no point met. Per problem and target, ``*`` marks the
cheapest solver: in the time cells by wall time, in the force-evaluation cells by evaluations (the
two can differ: an implicit step costs a linear solve that is not a force evaluation). The values
are compared as shown, a ``<=`` bound included.
"""

from __future__ import annotations

import csv
import datetime
import io
import math
import os
import platform
import sys
from dataclasses import astuple
from typing import Iterable, TextIO

from pbmsim.tools.bench.sweep import COLUMNS, Row
from pbmsim.fingerprint import cpu_model

TARGETS = (1e-3, 1e-6)
#: The CSV's columns: every field of a Row, then the derived ``pareto``.
CSV_COLUMNS = [*COLUMNS, "pareto"]
#: The marker of a Pareto point (points tables) and of the cheapest solver (cost tables).
MARK = "*"


# --- the environment -----------------------------------------------------------------------------


def environment() -> dict[str, str]:
    """Machine, versions and load: what a reader needs to judge the timings."""
    import numpy
    import scipy

    try:
        from importlib.metadata import version

        pbmsim_version = version("pbmsim")
    except Exception:  # not installed as a distribution: the source tree is being used
        pbmsim_version = "unknown"
    info = {
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": f"{platform.machine()}, {cpu_model()}, {os.cpu_count()} logical CPUs",
        "os": platform.platform(),
        "python": sys.version.split()[0],
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "pbmsim": pbmsim_version,
    }
    if hasattr(os, "getloadavg"):
        info["load average (1, 5, 15 min)"] = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return info


# --- CSV -----------------------------------------------------------------------------------------


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        if math.isnan(value):
            return ""
        return f"{value:.10g}"
    return str(value)


def write_csv(rows: Iterable[Row], out: TextIO) -> None:
    """Every row with the header line ``CSV_COLUMNS``; numbers to 10 significant digits."""
    rows = list(rows)
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for row, front in zip(rows, pareto_front(rows)):
        writer.writerow([_cell(v) for v in astuple(row)] + ["yes" if front else ""])


def csv_text(rows: Iterable[Row]) -> str:
    out = io.StringIO()
    write_csv(rows, out)
    return out.getvalue()


# --- derived quantities --------------------------------------------------------------------------


def _groups(rows: Iterable[Row]) -> dict[tuple[str, str], list[Row]]:
    """Rows by (problem, solver), in first-seen order."""
    groups: dict[tuple[str, str], list[Row]] = {}
    for row in rows:
        groups.setdefault((row.problem, row.solver), []).append(row)
    return groups


def _on_time_and_error(row: Row) -> bool:
    """Can the row take part in the Pareto front: it ran, and has a finite time and L2 error?"""
    return (row.measured and row.time_min_s is not None and row.err_l2 is not None
            and math.isfinite(row.time_min_s) and math.isfinite(row.err_l2))


def pareto_front(rows: Iterable[Row]) -> list[bool]:
    """Per row (in order): is it on its problem's Pareto front of (time_min_s, err_l2)?

    A row is off the front when another row of the same problem (any solver) is at least as fast
    and at least as accurate, and strictly better in one; rows equal in both stay on together.
    Rows that did not run or were not timed (blow-ups, skipped, unsupported) are never on it."""
    rows = list(rows)
    by_problem: dict[str, list[int]] = {}
    for i, row in enumerate(rows):
        if _on_time_and_error(row):
            by_problem.setdefault(row.problem, []).append(i)
    front = [False] * len(rows)
    for indices in by_problem.values():
        for i in indices:
            t, e = rows[i].time_min_s, rows[i].err_l2
            front[i] = not any(
                rows[j].time_min_s <= t and rows[j].err_l2 <= e and (rows[j].time_min_s < t or rows[j].err_l2 < e)
                for j in indices)
    return front


def front_rows(rows: Iterable[Row]) -> list[Row]:
    """The Pareto points, per problem (first-seen order) from the fastest to the most accurate."""
    rows = list(rows)
    on = [row for row, front in zip(rows, pareto_front(rows)) if front]
    problems = list(dict.fromkeys(r.problem for r in rows))
    return sorted(on, key=lambda r: (problems.index(r.problem), r.time_min_s, -r.err_l2))


def cost_to_reach(rows: list[Row], target: float) -> tuple[str, float, float] | None:
    """(qualifier, time_min [s], force evaluations) to reach err_l2 ≤ target, or None.

    The qualifier is ``"<="`` when the cheapest point that ran already meets the target, ``""``
    when interpolated log–log between two points."""
    points = sorted((r for r in rows if r.measured and r.err_l2 is not None and r.nfev), key=lambda r: r.nfev)
    for i, row in enumerate(points):
        if row.err_l2 > target:
            continue
        if i == 0:
            return "<=", row.time_min_s, float(row.nfev)
        before = points[i - 1]
        span = math.log(row.err_l2) - math.log(before.err_l2) if row.err_l2 > 0 else -math.inf
        frac = 1.0 if not math.isfinite(span) or span == 0 else (math.log(target) - math.log(before.err_l2)) / span

        def between(a: float, b: float) -> float:
            return math.exp(math.log(a) + frac * (math.log(b) - math.log(a)))

        return "", between(before.time_min_s, row.time_min_s), between(before.nfev, row.nfev)
    return None


def costs(rows: Iterable[Row], targets: tuple[float, ...] = TARGETS) -> dict:
    """{(problem, solver): [cost_to_reach(group, target) for target in targets]}."""
    return {key: [cost_to_reach(group, t) for t in targets] for key, group in _groups(rows).items()}


def cheapest(found: dict, n_targets: int) -> dict[tuple[str, int, int], set[str]]:
    """{(problem, target index, 1 for time or 2 for evaluations): the solvers with the least cost}.

    Ties are all marked; values are compared as reported (an upper bound ``<=`` as its value)."""
    out: dict[tuple[str, int, int], set[str]] = {}
    for problem in dict.fromkeys(p for p, _ in found):
        for k in range(n_targets):
            for column in (1, 2):
                values = {s: c[k][column] for (p, s), c in found.items()
                          if p == problem and c[k] is not None and c[k][column] is not None}
                if values:
                    least = min(values.values())
                    out[problem, k, column] = {s for s, v in values.items() if v == least}
    return out


def orders(rows: Iterable[Row]) -> dict[tuple[str, str], tuple[float | None, float | None]]:
    """(L2 order, final-time order) per (problem, solver) of the dt sweeps."""
    out = {}
    for key, group in _groups(rows).items():
        measured = [r for r in group if r.measured and r.knob == "dt"]
        if measured:
            out[key] = (measured[0].observed_order, measured[0].observed_order_final)
    return out


# --- formatting ----------------------------------------------------------------------------------


def target_label(target: float) -> str:
    """1e-3 rather than 0.001."""
    exponent = math.log10(target)
    return f"1e{round(exponent)}" if abs(exponent - round(exponent)) < 1e-9 else f"{target:g}"


def _ms(seconds: float | None) -> str:
    return "" if seconds is None else f"{seconds * 1e3:.2f} ms"


def _g(value: float | None, digits: int = 3) -> str:
    return "" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}g}"


def _order(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}"


def _no_runs(group: list[Row]) -> str | None:
    """Why a sweep has no measured point ("skipped", "blowup", …), or None when it has one."""
    if any(r.measured for r in group):
        return None
    kinds = dict.fromkeys(r.note.split(":")[0] for r in group)
    return "/".join(kinds)


def _cost_cell(cost, group: list[Row], marks: tuple[bool, bool] = (False, False)) -> tuple[str, str]:
    if cost is None:
        return _no_runs(group) or "not reached", ""
    qualifier, seconds, nfev = cost
    mark = "<= " if qualifier else ""
    star_time, star_fe = (f" {MARK}" if m else "" for m in marks)
    return f"{mark}{_ms(seconds)}{star_time}", f"{mark}{nfev:.0f}{star_fe}"


def _marks(best: dict, problem: str, solver: str, k: int) -> tuple[bool, bool]:
    """(cheapest by time, cheapest by evaluations) of this solver for target k."""
    return tuple(solver in best.get((problem, k, column), ()) for column in (1, 2))


def cost_summary(rows: list[Row], targets: tuple[float, ...] = TARGETS) -> str:
    """The plain-text "cost to reach L2 error 1e-3 | 1e-6" block (HARD_CASES §4's layout), with
    ``*`` after the least time and the fewest evaluations of each problem and target."""
    groups = _groups(rows)
    found = costs(rows, targets)
    best = cheapest(found, len(targets))
    width_p = max((len(p) for p, _ in groups), default=7)
    width_s = max((len(s) for _, s in groups), default=6)
    lines = [
        f"cost to reach L2 error {' | '.join(target_label(t) for t in targets)}      "
        '(time_min, force evaluations; "<=" = already met at the cheapest setting that ran; '
        f'"{MARK}" = cheapest of the problem)'
    ]
    for (problem, solver), group in groups.items():
        cells = []
        for k, cost in enumerate(found[problem, solver]):
            if cost is None:
                cells.append(f"  {_no_runs(group) or 'not reached':<27s}")
            else:
                mark = "<=" if cost[0] else "  "
                star_time, star_fe = (MARK if m else " " for m in _marks(best, problem, solver, k))
                cells.append(f"{mark}{cost[1] * 1e3:9.2f} ms{star_time} {mark}{cost[2]:7.0f} fe{star_fe}")
        lines.append(f"{problem:<{width_p}s}  {solver:<{width_s}s}  " + " |".join(cells))
    return "\n".join(lines)


def _table(header: list[str], body: list[list[str]], *, markdown: bool) -> str:
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
        lines += ["| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in body]
        return "\n".join(lines)
    widths = [max(len(h), *(len(r[i]) for r in body)) if body else len(h) for i, h in enumerate(header)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join([fmt.format(*header), fmt.format(*("-" * w for w in widths))] + [fmt.format(*r) for r in body])


def points_table(rows: list[Row], *, markdown: bool = False) -> str:
    """Every point: knob, work, time, errors, notes, and ``*`` in ``pareto`` for a Pareto point."""
    header = ["problem", "solver", "knob", "value", "steps", "nfev", "time_min", "time_median",
              "err_final", "err_l2", "err_max", "energy_err", "pareto", "note"]
    body = [[r.problem, r.solver, r.knob, _g(r.value, 4), _g(r.steps, 10), _g(r.nfev, 10), _ms(r.time_min_s),
             _ms(r.time_median_s), _g(r.err_final), _g(r.err_l2), _g(r.err_max), _g(r.energy_err),
             MARK if front else "", r.note]
            for r, front in zip(rows, pareto_front(rows))]
    return _table(header, body, markdown=markdown)


def front_table(rows: list[Row], *, markdown: bool = False) -> str:
    """The Pareto points alone, per problem from the fastest to the most accurate."""
    header = ["problem", "solver", "knob", "value", "time_min", "err_l2", "nfev"]
    body = [[r.problem, r.solver, r.knob, _g(r.value, 4), _ms(r.time_min_s), _g(r.err_l2), _g(r.nfev, 10)]
            for r in front_rows(rows)]
    return _table(header, body, markdown=markdown)


def orders_table(rows: list[Row], *, markdown: bool = False) -> str:
    """Observed orders, one row per problem and a column per solver: "L2 / final"."""
    found = orders(rows)
    problems = list(dict.fromkeys(p for p, _ in found))
    solvers = list(dict.fromkeys(s for _, s in found))
    body = [[p] + [f"{_order(found[p, s][0])} / {_order(found[p, s][1])}" if (p, s) in found else ""
                   for s in solvers] for p in problems]
    return _table(["problem (L2 / final)"] + solvers, body, markdown=markdown)


def costs_table(rows: list[Row], targets: tuple[float, ...] = TARGETS, *, markdown: bool = False) -> str:
    """One row per problem × solver: time and evaluations to each target, ``*`` on the cheapest."""
    header = ["problem", "solver"]
    for t in targets:
        header += [f"time to L2 {target_label(t)}", f"fe to L2 {target_label(t)}"]
    found = costs(rows, targets)
    best = cheapest(found, len(targets))
    body = []
    for (problem, solver), group in _groups(rows).items():
        cells = [problem, solver]
        for k, cost in enumerate(found[problem, solver]):
            cells += list(_cost_cell(cost, group, _marks(best, problem, solver, k)))
        body.append(cells)
    return _table(header, body, markdown=markdown)


def problems_table(problems, *, markdown: bool = False) -> str:
    """What each problem is, its end time, its reference and its fixed-step sweep."""
    body = [[p.name, p.title, f"{p.duration:.6g}", p.reference_kind,
             f"T/2^{p.k_range[0]} … T/2^{p.k_range[1]}", f"{p.error_floor:g}"] for p in problems]
    return _table(["problem", "what", "T [s]", "reference", "full dt sweep", "error floor [m]"], body, markdown=markdown)


def header_lines(env: dict[str, str], *, markdown: bool = False) -> str:
    prefix = "* " if markdown else ""
    return "\n".join(f"{prefix}{key}: {value}" for key, value in env.items())


def text_report(rows: list[Row], env: dict[str, str], *, problems=(), markdown: bool = False) -> str:
    """Header, the problems, every point, the Pareto front, the observed orders and the cost to
    reach each target."""
    heading = (lambda s: f"## {s}") if markdown else (lambda s: f"{s}\n{'=' * len(s)}")
    parts = [heading("Environment"), header_lines(env, markdown=markdown)]
    if problems:
        parts += [heading("Problems"), problems_table(problems, markdown=markdown)]
    parts += [
        heading(f"Points ({MARK} in pareto: on the problem's Pareto front of time_min and err_l2)"),
        points_table(rows, markdown=markdown),
        heading("Pareto front (per problem, fastest first; no other point is both faster and more accurate)"),
        front_table(rows, markdown=markdown),
        heading("Observed order (L2 over frames / final time), finest 4 points above the error floor"),
        orders_table(rows, markdown=markdown),
        heading(f"Cost to reach a target L2 error ({MARK} = cheapest solver of the problem for that target)"),
        costs_table(rows, markdown=markdown) if markdown else cost_summary(rows),
    ]
    return "\n\n".join(parts) + "\n"
