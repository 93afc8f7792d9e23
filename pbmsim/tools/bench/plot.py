"""The work-precision plot of a sweep as a PNG (``pbmsim bench --plot FILE.png``).

An optional extra: ``pip install "pbmsim[plot]"`` brings matplotlib, which is imported only here,
only when a plot is asked for, and drawn with the Agg backend on a ``Figure`` of its own (no
pyplot, no global backend switch, no display needed).

One log–log panel per problem: L2 position error [m] on x, wall time (``time_min_s``) [s] on y,
one line per solver through its sweep points (solid for dt sweeps, dashed for rtol sweeps), the
problem's Pareto points ringed in black and joined by a grey staircase. Points that have no error
or time to plot are listed in the panel's own legend, never dropped silently: blow-ups, skipped
points and points the solver refused ("unsupported"), counted per solver. An L2 error of exactly
zero is drawn at ``ZERO_ERROR`` (a log axis has no 0).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable

from pbmsim.tools.bench.report import pareto_front
from pbmsim.tools.bench.sweep import Row

#: The one message when matplotlib is missing.
MISSING = '--plot needs matplotlib: pip install "pbmsim[plot]"'
#: Where an L2 error of exactly 0 m is drawn.
ZERO_ERROR = 1e-17
#: Panels per row of the figure.
COLUMNS = 3


#: matplotlib's ten "tab" colours, in its order: the lines of every pbmsim plot.
PALETTE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
           "#17becf"]


class PlotUnavailable(RuntimeError):
    """matplotlib cannot be imported; ``str()`` is ``MISSING``."""

    def __init__(self) -> None:
        super().__init__(MISSING)


def load_matplotlib():
    """(Figure, FigureCanvasAgg, Line2D), or PlotUnavailable when matplotlib is not installed."""
    from pbmsim.interrupts import critical

    # Whole, with a Ctrl-C waiting for its end: a stop inside a C extension's initialization
    # would fail the import as if matplotlib were missing, and can leave the interpreter unable
    # to shut down cleanly.
    try:
        with critical():
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure
            from matplotlib.lines import Line2D
    except ImportError as error:
        raise PlotUnavailable() from error
    return Figure, FigureCanvasAgg, Line2D


def check_available() -> None:
    """Raise PlotUnavailable now, before a long sweep, if the plot could not be drawn later."""
    load_matplotlib()


def literal(text: object, limit: int = 200) -> str:
    """Text from a file (a bench CSV's problem and solver names, a file name) as matplotlib
    draws it literally: control characters escaped, and '$' escaped (a pair of them would start
    mathtext, whose parse error ends the drawing)."""
    from pbmsim.errors import shown

    return shown(text, limit).replace("$", r"\$")


def _not_plotted(group: list[Row]) -> str:
    """"3 blow-ups, 1 skipped" for the rows of one solver that have nothing to plot."""
    kinds: dict[str, int] = {}
    for row in group:
        if row.note.startswith("blowup"):
            kind = "blow-up"
        elif row.note.startswith("skipped"):
            kind = "skipped"
        elif row.note.startswith("unsupported"):
            kind = "unsupported"
        elif row.err_l2 is None or row.time_min_s is None:
            kind = "not measured"
        else:
            continue
        kinds[kind] = kinds.get(kind, 0) + 1
    return ", ".join(f"{n} {kind}{'s' if n > 1 and kind == 'blow-up' else ''}" for kind, n in kinds.items())


def _plottable(row: Row) -> bool:
    return (row.measured and row.err_l2 is not None and row.time_min_s is not None
            and math.isfinite(row.err_l2) and math.isfinite(row.time_min_s) and row.time_min_s > 0)


def figure(rows: Iterable[Row], *, title: str | None = None, footer: str | None = None):
    """The matplotlib Figure (on an Agg canvas) of every problem in ``rows``."""
    Figure, FigureCanvasAgg, Line2D = load_matplotlib()
    rows = list(rows)
    front = pareto_front(rows)
    problems = list(dict.fromkeys(r.problem for r in rows))
    solvers = list(dict.fromkeys(r.solver for r in rows))
    if not problems:
        raise ValueError("no rows to plot")

    shapes = "os^vDP<>XpH*"
    # By the solver's place in the method table, not in these rows: a solver has its colour and
    # marker in every plot, whichever solvers it is plotted with.
    from pbmsim.solvers import METHOD_NAMES

    place = {s: (METHOD_NAMES.index(s) if s in METHOD_NAMES else len(METHOD_NAMES) + i) for i, s in enumerate(solvers)}
    color = {s: PALETTE[place[s] % len(PALETTE)] for s in solvers}
    shape = {s: shapes[place[s] % len(shapes)] for s in solvers}
    adaptive = {s: any(r.knob == "rtol" for r in rows if r.solver == s) for s in solvers}

    ncols = min(COLUMNS, len(problems))
    nrows = math.ceil(len(problems) / ncols)
    # at least 8 in wide, so that the title, the legend and the footer fit above one panel too
    fig = Figure(figsize=(max(4.6 * ncols, 8.0), 3.7 * nrows + 1.3), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for ax in axes.flat[len(problems):]:
        ax.set_visible(False)

    style = {"color": color, "shape": shape, "adaptive": adaptive, "Line2D": Line2D}
    for ax, problem in zip(axes.flat, problems):
        _panel(ax, problem, rows, front, solvers, style)
    for ax in axes[-1]:
        ax.set_xlabel("L2 position error [m]", fontsize=8)
    for ax in axes[:, 0]:
        ax.set_ylabel("wall time, min of repeats [s]", fontsize=8)

    handles = [Line2D([], [], color=color[s], marker=shape[s], markersize=5, linestyle="--" if adaptive[s] else "-",
                      label=f"{literal(s)} (rtol)" if adaptive[s] else literal(s)) for s in solvers]
    handles.append(Line2D([], [], linestyle="none", marker="o", markersize=10, markerfacecolor="none",
                          markeredgecolor="black", label="Pareto front"))
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 6), fontsize=8, frameon=False)
    fig.suptitle(literal(title) if title else "Work-precision: wall time against L2 error (lower left is better)", fontsize=11)
    if footer:
        fig.text(0.5, 0.004, literal(footer), ha="center", va="bottom", fontsize=6, color="0.4")
    legend_rows = math.ceil(len(handles) / min(len(handles), 6))
    fig.legends[0].set_bbox_to_anchor((0.5, 0.14 / fig.get_figheight()))
    fig.tight_layout(rect=(0, (0.3 + 0.22 * legend_rows) / fig.get_figheight(), 1, 0.97))
    return fig


def _panel(ax, problem: str, rows: list[Row], front: list[bool], solvers: list[str], style: dict) -> None:
    """One problem's panel: each solver's points, the Pareto front, what could not be plotted."""
    missing = []
    for solver in solvers:
        group = [(r, f) for r, f in zip(rows, front) if r.problem == problem and r.solver == solver]
        if not group:
            continue
        points = [(max(r.err_l2, ZERO_ERROR), r.time_min_s) for r, _ in group if _plottable(r)]
        if points:
            ax.plot(*zip(*points), color=style["color"][solver], marker=style["shape"][solver], markersize=4,
                    linewidth=1.2, linestyle="--" if style["adaptive"][solver] else "-")
        absent = _not_plotted([r for r, _ in group])
        if absent:
            missing.append(style["Line2D"]([], [], color=style["color"][solver], marker="x", linestyle="none",
                                  markersize=6, markeredgewidth=1.5, label=f"{literal(solver)}: {absent}"))
    on_front = sorted((max(r.err_l2, ZERO_ERROR), r.time_min_s)
                      for r, f in zip(rows, front) if f and r.problem == problem)
    if on_front:
        ax.step(*zip(*on_front), where="post", color="0.55", linewidth=0.9, zorder=1)
        ax.plot(*zip(*on_front), linestyle="none", marker="o", markersize=10, markerfacecolor="none",
                markeredgecolor="black", markeredgewidth=1.1, zorder=5)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_title(literal(problem), fontsize=10)
    ax.grid(True, which="major", linewidth=0.4, alpha=0.5)
    ax.tick_params(which="both", labelsize=7)
    if missing:
        ax.legend(handles=missing, title="not plotted", loc="best", fontsize=6,
                  title_fontsize=6, framealpha=0.85, handlelength=1.0, borderpad=0.4, labelspacing=0.25)
    if not ax.has_data():
        ax.text(0.5, 0.5, "no measured point", transform=ax.transAxes, ha="center", va="center", fontsize=8)


def write_plot(rows: Iterable[Row], path: Path | str, *, force: bool = False, title: str | None = None,
               footer: str | None = None) -> None:
    """Draw ``figure(rows)`` into the PNG ``path``; FileExistsError if it exists and not ``force``.

    The figure is drawn before the file is opened, so a failed drawing leaves no empty file."""
    from io import BytesIO

    fig = figure(rows, title=title, footer=footer)
    data = BytesIO()
    fig.savefig(data, format="png")
    with open(path, "wb" if force else "xb") as out:
        out.write(data.getvalue())
