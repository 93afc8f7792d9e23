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
=====================  ========================================================================

The first 13 columns are the ones issue 6 names; the last two are extras (HARD_CASES §4).

Cost to reach a target L2 error: along one sweep, ordered by force evaluations, the first point at
or below the target is found and log(cost) is interpolated linearly in log(error) between it and
the point before; ``<=`` marks a target already met at the cheapest point that ran (blow-ups do
not count), ``not reached`` a target no point met.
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

from pbmsim.bench.sweep import COLUMNS, Row

TARGETS = (1e-3, 1e-6)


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
        "machine": f"{platform.machine()}, {_cpu_model()}, {os.cpu_count()} logical CPUs",
        "os": platform.platform(),
        "python": sys.version.split()[0],
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "pbmsim": pbmsim_version,
    }
    if hasattr(os, "getloadavg"):
        info["load average (1, 5, 15 min)"] = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return info


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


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
    """Every row with the header line ``COLUMNS``; numbers to 10 significant digits."""
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in rows:
        writer.writerow([_cell(v) for v in astuple(row)])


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


def _cost_cell(cost, group: list[Row]) -> tuple[str, str]:
    if cost is None:
        return _no_runs(group) or "not reached", ""
    qualifier, seconds, nfev = cost
    mark = "<= " if qualifier else ""
    return f"{mark}{_ms(seconds)}", f"{mark}{nfev:.0f}"


def cost_summary(rows: list[Row], targets: tuple[float, ...] = TARGETS) -> str:
    """The plain-text "cost to reach L2 error 1e-3 | 1e-6" block (HARD_CASES §4's layout)."""
    groups = _groups(rows)
    width_p = max((len(p) for p, _ in groups), default=7)
    width_s = max((len(s) for _, s in groups), default=6)
    lines = [
        f"cost to reach L2 error {' | '.join(target_label(t) for t in targets)}      "
        '(time_min, force evaluations; "<=" = already met at the cheapest setting that ran)'
    ]
    for (problem, solver), group in groups.items():
        cells = []
        for target in targets:
            cost = cost_to_reach(group, target)
            if cost is None:
                cells.append(f"  {_no_runs(group) or 'not reached':<24s}")
            else:
                mark = "<=" if cost[0] else "  "
                cells.append(f"{mark}{cost[1] * 1e3:9.2f} ms {mark}{cost[2]:7.0f} fe")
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
    """Every point: knob, work, time, errors and notes."""
    header = ["problem", "solver", "knob", "value", "steps", "nfev", "time_min", "time_median",
              "err_final", "err_l2", "err_max", "energy_err", "note"]
    body = [[r.problem, r.solver, r.knob, _g(r.value, 4), _g(r.steps, 10), _g(r.nfev, 10), _ms(r.time_min_s),
             _ms(r.time_median_s), _g(r.err_final), _g(r.err_l2), _g(r.err_max), _g(r.energy_err), r.note]
            for r in rows]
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
    header = ["problem", "solver"]
    for t in targets:
        header += [f"time to L2 {target_label(t)}", f"fe to L2 {target_label(t)}"]
    body = []
    for (problem, solver), group in _groups(rows).items():
        cells = [problem, solver]
        for target in targets:
            cells += list(_cost_cell(cost_to_reach(group, target), group))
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
    """Header, the problems, every point, the observed orders and the cost to reach each target."""
    heading = (lambda s: f"## {s}") if markdown else (lambda s: f"{s}\n{'=' * len(s)}")
    parts = [heading("Environment"), header_lines(env, markdown=markdown)]
    if problems:
        parts += [heading("Problems"), problems_table(problems, markdown=markdown)]
    parts += [
        heading("Points"), points_table(rows, markdown=markdown),
        heading("Observed order (L2 over frames / final time), finest 4 points above the error floor"),
        orders_table(rows, markdown=markdown),
        heading("Cost to reach a target L2 error"),
        costs_table(rows, markdown=markdown) if markdown else cost_summary(rows),
    ]
    return "\n\n".join(parts) + "\n"
