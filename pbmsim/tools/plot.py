"""PNG plots of what a run recorded (``pbmsim plot``): energy over time, particle trajectories
and solver statistics from a log, and the work-precision plot from a ``pbmsim bench --csv`` file.

matplotlib (the ``plot`` extra) is imported only here, only when a plot is drawn, on a ``Figure``
of its own with the Agg backend: no pyplot, no display needed.
"""

from __future__ import annotations

import csv
import typing
from dataclasses import fields
from io import BytesIO
from pathlib import Path

import numpy as np

from pbmsim.errors import CommandError, LogError, Position

#: What ``--quantity`` can plot from a log.
QUANTITIES = ("energy", "trajectory", "stats")
#: The one message when matplotlib is missing.
MISSING = "pbmsim plot needs matplotlib: pip install 'pbmsim[plot]'"
#: Trajectories drawn without --particle at most (more is unreadable).
MAX_TRAJECTORIES = 20
#: Diagnostics that are counts, but not of the solver's work.
_NOT_STATS = {"step", "resting_contacts"}
_SIZE = (8.0, 5.0)  # [in] at 100 dpi: 800 × 500 pixels



def default_output(source: Path, quantity: str | None) -> Path:
    """``LOG-QUANTITY.png`` next to the log (``BENCH.png`` next to a bench CSV)."""
    stem = source.name.removesuffix(".partial").rsplit(".", 1)[0]
    return source.with_name(f"{stem}-{quantity}.png" if quantity else f"{stem}.png")


def _figure():
    from pbmsim.tools.bench.plot import load_matplotlib

    figure, canvas, _ = load_matplotlib()
    fig = figure(figsize=_SIZE, dpi=100, layout="constrained")
    canvas(fig)
    return fig


def _text(value: object, limit: int = 80) -> str:
    """Text from a log as matplotlib draws it literally (see ``pbmsim.tools.bench.plot.literal``)."""
    from pbmsim.tools.bench.plot import literal

    return literal(value, limit)


def _title(data) -> str:
    run = data.run
    solver = _text(run.get("solver", "?"), 20)
    step = f", dt = {_text(run['dt'], 20)} s" if run.get("dt", "adaptive") != "adaptive" else ""
    status = "" if data.status == "ok" else f" ({_text(data.status, 40)})"
    return f"{_text(run.get('scene_name', data.path.name))}: {solver}{step}{status}"


def _plain(value: object) -> str:
    from pbmsim.log.untrusted import plain

    return plain(value)


def _need_diagnostics(data, what: str) -> None:
    if not data.diagnostics:
        raise LogError.at(
            Position(str(data.path)),
            f"the log has no diagnostics (the scene sets output.diagnostics: false); run it again with diagnostics to plot {what}",
        )


def energy_figure(data):
    """Kinetic, each potential and the total energy [J] over time [s]."""
    _need_diagnostics(data, "its energy")
    fig = _figure()
    ax = fig.add_subplot()
    keys = ["kinetic", *sorted(k for k in data.diagnostics[0] if k.startswith("potential_")), "total"]
    for key in keys:
        t, values = data.diagnostic(key)
        if key.startswith("potential_") and not np.any(values):
            continue  # a potential the scene does not have
        ax.plot(t, values, label=_text(key.replace("_", " ")), linewidth=2.0 if key == "total" else 1.2)
    t, work = data.diagnostic("work_mouse")
    if np.isfinite(work).any():
        ax.plot(t, data.diagnostic("total")[1] - work, "--", label="total − work of the mouse springs")
    ax.set(xlabel="t [s]", ylabel="energy [J]", title=_title(data))
    ax.legend()
    ax.grid(alpha=0.3)
    return fig


def trajectory_figure(data, names: list[str], axes: str = "xy"):
    """The paths of particles ``names`` (default: all, up to ``MAX_TRAJECTORIES``) projected
    on two axes [m], each from a dot at its first frame."""
    from pbmsim.tools.bench.plot import PALETTE

    dims = "xyz"[: data.dim]
    if len(axes) != 2 or axes[0] == axes[1] or not set(axes) <= set(dims):
        pairs = ", ".join(a + b for a in dims for b in dims if a != b)
        raise CommandError.at(Position("--axes"), f"'{axes}' is not two different axes of this {data.dim}-D log; give one of: {pairs}")
    if names:  # names or scene selectors (cloth[9,*], cloth[-1,-1])
        from pbmsim.tools.selection import select_particles

        names = select_particles(data.names, data.groups, list(names))
        if len(names) > MAX_TRAJECTORIES:
            raise CommandError.at(Position("--particle"), f"selects {len(names)} particles; choose up to {MAX_TRAJECTORIES}")
    else:
        if len(data.names) > MAX_TRAJECTORIES:
            raise CommandError.at(
                Position("--particle"),
                f"the log has {len(data.names)} particles; choose up to {MAX_TRAJECTORIES} with "
                f"--particle NAME (repeatable), e.g. --particle '{_plain(data.names[0])}'",
            )
        names = data.names
    paths = {}
    for name in names:
        try:
            paths[name] = data.particle(name)[0]
        except ValueError as exc:
            raise CommandError.at(Position("--particle"), _plain(exc)) from None
    i, j = (dims.index(a) for a in axes)
    fig = _figure()
    ax = fig.add_subplot()
    for k, (name, x) in enumerate(paths.items()):
        # Ten colours, then the same ten dashed: every particle of the MAX_TRAJECTORIES its own line.
        colour, dashes = PALETTE[k % len(PALETTE)], ("-", "--")[(k // len(PALETTE)) % 2]
        line, = ax.plot(x[:, i], x[:, j], dashes, color=colour, label=_text(name), linewidth=1.2)
        first = np.flatnonzero(np.isfinite(x[:, i]))
        if first.size:
            ax.plot(x[first[0], i], x[first[0], j], "o", color=line.get_color(), markersize=4)
    ax.set(xlabel=f"{axes[0]} [m]", ylabel=f"{axes[1]} [m]", title=_title(data), aspect="equal", adjustable="datalim")
    ax.legend(fontsize="small" if len(paths) <= 12 else "x-small", ncol=1 if len(paths) <= 12 else 2)
    ax.grid(alpha=0.3)
    return fig


def stats_figure(data):
    """The solver's counts so far (steps, derivative evaluations, Jacobians, …) over time."""
    _need_diagnostics(data, "its solver statistics")
    counters = [k for k, v in data.diagnostics[0].items()
                if isinstance(v, int) and not isinstance(v, bool) and k not in _NOT_STATS]
    fig = _figure()
    ax = fig.add_subplot()
    for key in counters:
        ax.plot(*data.diagnostic(key), label=_text(key), drawstyle="steps-post")
    ax.set(xlabel="t [s]", ylabel="count so far", title=_title(data))
    ax.set_yscale("log")  # counters differ by orders of magnitude (steps against evaluations); 0 is not drawn
    ax.legend()
    ax.grid(alpha=0.3)
    return fig


def log_figure(data, quantity: str, *, particles: list[str] = (), axes: str = "xy"):
    if quantity == "energy":
        return energy_figure(data)
    if quantity == "trajectory":
        return trajectory_figure(data, list(particles), axes)
    return stats_figure(data)


def bench_rows(path: Path) -> list:
    """The rows of a ``pbmsim bench --csv`` file, typed as the sweep wrote them."""
    from pbmsim.tools.bench.sweep import Row

    hints = typing.get_type_hints(Row)
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            table = list(reader)
        missing = [spec.name for spec in fields(Row) if spec.name not in (reader.fieldnames or [])]
        if missing:
            raise CommandError.at(Position(str(path), 1, 1), f"not a CSV file of `pbmsim bench --csv`: no column "
                                  f"'{missing[0]}'; give one, or a log written by `pbmsim run`")
        rows = []
        for line, record in enumerate(table, start=2):
            values = {}
            for spec in fields(Row):
                text = record[spec.name]
                kind = hints[spec.name]
                if kind is str:
                    values[spec.name] = text
                elif text != "":
                    values[spec.name] = (int if int in typing.get_args(kind) else float)(text)
            rows.append(Row(**values))
    except (KeyError, TypeError, ValueError) as exc:
        at = Position(str(path), line, 1) if "line" in locals() else Position(str(path))
        raise CommandError.at(at, f"not a CSV file of `pbmsim bench --csv` ({type(exc).__name__}: {exc}); give one, or a log") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CommandError.at(Position(str(path)), f"cannot read the file ({exc}); give a bench CSV or a log") from None
    if not rows:
        raise CommandError.at(Position(str(path)), "the bench CSV has no rows; run `pbmsim bench --csv FILE` first")
    return rows


def png_bytes(fig) -> bytes:
    """The figure as PNG bytes (drawn before any file is opened: a failed drawing leaves none)."""
    data = BytesIO()
    fig.savefig(data, format="png")
    return data.getvalue()
