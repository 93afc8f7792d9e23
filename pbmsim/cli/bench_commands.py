"""``pbmsim bench``: work-precision sweeps (error against cost) of the solvers."""

import sys
from pathlib import Path
from typing import Optional

import typer

from pbmsim.cli.app import app, check_backend_option, fail
from pbmsim.cli.outputs import check_output, write_output
from pbmsim.errors import CommandError, Position, Problem, UserError


@app.command()
def bench(
    scene: Optional[Path] = typer.Argument(
        None, help="A scene to benchmark against a DOP853 reference (rtol = atol = 1e-12) of itself."),
    problem: Optional[list[str]] = typer.Option(
        None, "--problem", help="A built-in problem (repeatable, or a comma list); default: all of them unless SCENE is given."),
    solver: Optional[list[str]] = typer.Option(
        None, "--solver", "-s", help="A solver (repeatable, or a comma list); default: every registered one."),
    csv: Optional[Path] = typer.Option(None, "--csv", help="Also write every point to this CSV file."),
    plot: Optional[Path] = typer.Option(
        None, "--plot", help="Also draw the work-precision plot to this PNG file (needs matplotlib: the 'plot' extra)."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing --csv or --plot file."),
    quick: bool = typer.Option(False, "--quick", help="3 coarse points per solver and 1 timed repeat (a smoke test)."),
    backend: Optional[str] = typer.Option(None, "--backend", help="Run every point on this backend (auto, numpy, compiled)."),
    markdown: bool = typer.Option(False, "--markdown", help="Print Markdown tables instead of plain text."),
) -> None:
    """Sweep solvers over dt = T/2^k (rtol for adaptive ones) and report error against cost.

    The built-in problems are damped_oscillator, drag_projectile, kepler,
    sinusoidal_wind, bouncing_ball and stiff_chain (docs/bench.md). Prints every
    point (* = on the problem's Pareto front of time and error), the observed
    orders, and the cost to reach L2 error 1e-3 and 1e-6 (* = cheapest solver).

    Example: pbmsim bench --problem kepler -s rk4,verlet --csv kepler.csv --plot kepler.png
    """
    from pbmsim.tools.bench.report import csv_text, environment, text_report
    from pbmsim.tools.bench.sweep import sweep

    try:
        from pbmsim.cli.option_lists import names_given

        problem_names, solver_names = names_given(problem), names_given(solver)
        _check_names(problem_names, solver_names)
        check_backend_option(backend)
        _check_outputs(scene, csv, plot, force=force)
        chosen, solvers = _choices(scene, problem_names, solver_names)
    except UserError as error:
        fail(error)
    env = environment()
    rows = sweep(chosen, solvers, quick=quick, on_row=_progress() if sys.stderr.isatty() else None, backend=backend)
    try:
        # Whole files or none, and again never over a file that appeared while the benchmark ran.
        if csv is not None:
            write_output(csv, csv_text(rows).encode("utf-8"), force=force, what="CSV")
        if plot is not None:
            from pbmsim.tools.bench.plot import figure
            from pbmsim.tools.plot import png_bytes

            fig = figure(rows, footer=f"{env.get('date', '')}; {env.get('machine', '')}")
            write_output(plot, png_bytes(fig), force=force, what="PNG")
    except UserError as error:
        fail(error)
    typer.echo(text_report(rows, env, problems=chosen, markdown=markdown), nl=False)


def _check_names(problem_names: list[str], solver_names: list[str]) -> None:
    """CommandError listing every unknown problem and solver name."""
    from pbmsim.errors import did_you_mean
    from pbmsim.solvers import SOLVERS
    from pbmsim.tools.bench.problems import PROBLEMS

    mistakes = [
        Problem(Position(flag), f"unknown {kind} '{name}'{did_you_mean(name, known)}; choose one of: {', '.join(known)}")
        for flag, kind, names, known in (("--problem", "problem", problem_names, PROBLEMS),
                                         ("--solver", "solver", solver_names, SOLVERS))
        for name in names if name not in known
    ]
    if mistakes:
        raise CommandError(mistakes)


def _choices(scene: Path | None, problem_names: list[str], solver_names: list[str]):
    """The problems (the named ones, the scene, or all) and the solvers (the named ones, or all)."""
    from pbmsim.solvers import SOLVERS
    from pbmsim.tools.bench.problems import PROBLEMS, scene_problem

    chosen = [PROBLEMS[name] for name in dict.fromkeys(problem_names)]
    if scene is not None:
        chosen.append(_scene_problem(scene, scene_problem))
    elif not chosen:
        chosen = list(PROBLEMS.values())
    return chosen, list(dict.fromkeys(solver_names)) or list(SOLVERS)


def _check_outputs(scene: Path | None, csv: Path | None, plot: Path | None, *, force: bool) -> None:
    """The --csv and --plot files, checked before anything runs (matplotlib must be there for a plot)."""
    from pbmsim.destination import same_file

    if plot is not None:
        from pbmsim.tools.bench.plot import PlotUnavailable, check_available

        try:
            check_available()
        except PlotUnavailable as missing:
            typer.echo(str(missing), err=True)
            raise typer.Exit(2)
        if plot.suffix.lower() != ".png":
            raise CommandError.at(Position(str(plot)), "--plot writes a PNG; give a file name ending in .png")
    if csv is not None and plot is not None and (csv.resolve() == plot.resolve() or same_file(csv, plot)):
        raise CommandError.at(Position(str(csv)), "--csv and --plot name the same file")
    inputs = [(scene, "the scene file")] if scene is not None else []
    if csv is not None:
        check_output(csv, force=force, what="CSV", example="bench.csv", inputs=inputs)
    if plot is not None:
        check_output(plot, force=force, what="PNG", example="bench.png", inputs=inputs)


def _scene_problem(path: Path, make):
    """A user scene as a problem; scenes the smooth reference cannot follow are refused."""
    from pbmsim.model.build import build
    from pbmsim.scene.scene_file import load_scene

    scene = load_scene(path)
    build(scene)  # report scene mistakes now, before any sweep
    spec = scene.spec
    for key, what in (("walls", "walls (collisions)"), ("events", "timeline events")):
        if getattr(spec, key, None):
            raise CommandError.at(
                scene.position(key),
                f"the scene has {what}: its reference, a smooth DOP853 solve of the equations of motion, "
                f"cannot follow them; remove '{key}' to benchmark it, or use the built-in bouncing_ball problem",
            )
    return make(scene, label=spec.name)


def _progress():
    def show(row) -> None:
        typer.echo(f"  {row.problem} {row.solver} {row.knob}={row.value:.4g} {row.note}".rstrip(), err=True)

    return show
