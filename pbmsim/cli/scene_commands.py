"""Commands that read scenes: run, validate, schema."""

import math
import sys
from pathlib import Path
from typing import Optional

import typer

from pbmsim.cli.app import app, check_backend_option, fail
from pbmsim.errors import CommandError, Position, SimulationFailure, Terminated, UserError
from pbmsim.cli.limit_option import limit_option, limits_from
from pbmsim.limits import capped

@app.command()
def run(
    scene: Path = typer.Argument(..., help="The scene file (YAML)."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="Log file; default `<scene name>.mcap` here."),
    solver: Optional[str] = typer.Option(None, "--solver", "-s", help="Override solver.method."),
    dt: Optional[float] = typer.Option(None, "--dt", help="Override solver.dt [s]."),
    duration: Optional[float] = typer.Option(None, "--duration", help="Override duration [s]."),
    rtol: Optional[float] = typer.Option(None, "--rtol", help="Override solver.rtol (adaptive methods)."),
    atol: Optional[float] = typer.Option(None, "--atol", help="Override solver.atol (adaptive methods)."),
    backend: Optional[str] = typer.Option(None, "--backend", help="Override solver.backend: auto, numpy or compiled (numba, pbmsim[fast])."),
    threads: Optional[int] = typer.Option(None, "--threads", help="Threads of the compiled backend; default: all cores "
                                          "(NUMBA_NUM_THREADS) for a large scene, one for a small one. The results do not depend on it."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing log."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar, no summary."),
    viz: bool = typer.Option(
        False, "--viz", help="Add Foxglove channels (particles, springs, walls, mouse springs; docs/logs.md)."),
    viz_every: int = typer.Option(1, "--viz-every", help="With --viz: draw every Nth frame only."),
    live: bool = typer.Option(False, "--live", help="Also stream the Foxglove channels over WebSocket while the run goes (pbmsim[live])."),
    port: int = typer.Option(8765, "--port", help="With --live: the port to listen on."),
    host: str = typer.Option("127.0.0.1", "--host", help="With --live: the address to listen on; loopback unless given."),
    pace: str = typer.Option("1.0", "--pace", metavar="FACTOR|max", help="With --live: frames at FACTOR times real time, or max: as fast as the run goes."),
    limit: list[str] = limit_option(),
) -> None:
    """Simulate SCENE and write an MCAP log.

    Example: pbmsim run scenes/hanging_cloth.yaml -o cloth.mcap --solver rk4 --dt 0.001 --viz
    """
    from pbmsim.model.build import build
    from pbmsim.log.writer import LogWriter
    from pbmsim.run import pipeline
    from pbmsim.scene.scene_file import load_scene

    try:
        _check_run_options(solver, backend, {"--dt": dt, "--duration": duration, "--rtol": rtol, "--atol": atol},
                           viz_every=viz_every)
        speed = _pace(pace, port)
        limits = limits_from(limit)
        loaded = load_scene(scene, limits=limits)
        path = output if output is not None else Path.cwd() / f"{loaded.spec.name}.mcap"
        # The scene compared as a file (device and inode): a hard link or bind mount of it counts.
        writer = LogWriter(path, force=force, flush_seconds=pipeline.flush_seconds(), inputs=[(scene, "the scene file")])
    except UserError as error:
        fail(error)
    try:
        built = build(loaded)
        overrides = pipeline.Overrides(method=solver, dt=dt, duration=duration, rtol=rtol, atol=atol, backend=backend,
                                       threads=threads)
        settings, warnings = pipeline.settings(built, overrides, advice=True)
        for warning in warnings:
            typer.echo(f"{scene}: warning: {warning}", err=True)
    except BaseException as error:
        writer.abort()  # nothing was written: no partial log left
        if isinstance(error, UserError):
            fail(error)
        raise
    with writer:  # a stop before the run starts the log: the empty partial file goes
        streams = _live(built, writer, host, port, speed, viz_every) if live else None
        result = _execute(built, settings, writer, quiet=quiet, viz=viz, viz_every=viz_every, scene=scene, live=streams)
    if not quiet:
        typer.echo(f"wrote {writer.path}: {result.frames} frames, {result.steps} steps of {settings.method}, "
                   f"{result.nfev} derivative evaluations, {result.wall_seconds:.3f} s")


def _pace(pace: str, port: int) -> float | None:
    """--pace as a factor of real time, None for max; CommandError when it is neither."""
    if not 0 <= port <= 65535:
        raise CommandError.at(Position("--port"), f"must be a port number from 0 to 65535; got {port}")
    if pace == "max":
        return None
    try:
        factor = float(pace)
    except ValueError:
        factor = float("nan")
    if not 0 < factor < float("inf"):
        raise CommandError.at(Position("--pace"), f"give a factor of real time above 0 (1.0: real time) or max; got '{pace}'")
    return factor


def _live(built, writer, host: str, port: int, pace: float | None, every: int):
    """The live stream's sink, listening; one message and exit 2 if it cannot be."""
    from pbmsim.run.live_sink import LiveSink

    try:
        try:
            streams = LiveSink(built, host=host, port=port, pace=pace, every=every)
        except ModuleNotFoundError as missing:
            raise CommandError.at(Position("--live"), str(missing)) from None
        except Exception as error:  # the SDK's own error types: a port in use, an address not ours
            raise CommandError.at(Position(f"--host {host} --port {port}"), f"cannot listen there: {error}") from None
    except UserError as error:
        writer.abort()
        fail(error)
    typer.echo(f"live: ws://{host}:{streams.port} (open it in Foxglove)", err=True)
    return streams


def _execute(built, settings, writer, *, quiet: bool, viz: bool, viz_every: int, scene: Path, live=None):
    """The run into its log, with a progress bar; a failed run exits 3, a stopped one 130/143,
    each with one line saying the log is kept."""
    from pbmsim.run import pipeline
    from pbmsim.run.log_sink import default_command

    path = writer.path
    try:
        with _progress(settings.duration, enabled=not quiet) as on_progress:
            result = pipeline.execute(built, settings, log=writer, command=default_command(), on_progress=on_progress,
                                      viz=viz or None, viz_every=viz_every, sinks=[live] if live else [])
    except SimulationFailure as failure:
        typer.echo(f"{scene}: simulation failed: {failure.reason}; the log {path} is kept, marked failed", err=True)
        raise typer.Exit(3)
    except (KeyboardInterrupt, Terminated) as stop:
        typer.echo(f"{scene}: interrupted; the log {path} is kept, marked interrupted", err=True)
        raise typer.Exit(143 if isinstance(stop, Terminated) else 130)
    except UserError as error:
        fail(error)
    finally:
        if live is not None:
            live.close()
    return result


def _check_run_options(solver: str | None, backend: str | None, values: dict[str, float | None], *,
                       viz_every: int = 1) -> None:
    """Refuse an unknown --solver or --backend, a --dt, --duration, --rtol or --atol that is not
    a positive finite number, and a --viz-every below 1."""
    if viz_every < 1:
        raise CommandError.at(Position("--viz-every"), f"must be a whole number >= 1 (1 draws every frame); got {viz_every}")
    from pbmsim.solvers import SOLVERS

    if solver is not None and solver not in SOLVERS:
        from pbmsim.errors import did_you_mean

        raise CommandError.at(
            Position("--solver"),
            f"unknown solver '{solver}'{did_you_mean(solver, SOLVERS)}; choose one of: {', '.join(SOLVERS)}",
        )
    check_backend_option(backend)
    for flag, value in values.items():
        if value is not None and not (math.isfinite(value) and value > 0):
            unit = " of seconds" if flag in ("--dt", "--duration") else ""
            raise CommandError.at(Position(flag), f"{flag} must be a positive number{unit}; got {value}")


@app.command()
def validate(
    scenes: list[Path] = typer.Argument(..., help="Scene files to check."),
    limit: list[str] = limit_option(),
) -> None:
    """Check scenes without running them; print every problem as file:line:col: message, all in one round.

    Example: pbmsim validate scenes/*.yaml --limit particles=5000000
    """
    from pbmsim.model.every_problem import every_problem

    try:
        limits = limits_from(limit)
    except UserError as error:
        fail(error)
    problems = []
    for path in scenes:
        problems.extend(every_problem(path, limits))
    if problems:
        fail(UserError(capped(problems, limits.problems)))
    typer.echo(f"{len(scenes)} scene{'s' if len(scenes) != 1 else ''} valid")


@app.command()
def schema(
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="Write to this file instead of stdout."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing file."),
    path: bool = typer.Option(False, "--path", help="Print where the schema installed with pbmsim is (for an editor's $schema)."),
) -> None:
    """Print the scene format's JSON Schema (draft-07).

    Example: pbmsim schema -o schemas/scene.schema.json --force
    """
    from pbmsim.cli.outputs import check_output, write_output
    from pbmsim.scene.schema import installed_path, schema_text

    if path:
        typer.echo(str(installed_path()))
        return
    try:
        if output is not None:
            check_output(output, force=force, what="schema", example="scene.schema.json")
        text = schema_text()
        if output is None:
            typer.echo(text, nl=False)
        else:
            write_output(output, text.encode("utf-8"), force=force, what="schema")
    except UserError as error:
        fail(error)




def remaining_text(elapsed: float, t: float, duration: float) -> str:
    """What the progress bar says of the time left [s]: the run's average rate so far applied to
    the simulated time still to go, once there is a rate to go by (a second of wall time and 1 %
    of the run), else "estimating"."""
    if elapsed < 1.0 or t < 0.01 * duration or t <= 0.0:
        return "estimating"
    left = elapsed * (duration - t) / t
    return f"about {left:.0f} s left" if left >= 1.0 else "under 1 s left"


class _progress:
    """A rich progress bar on a terminal: simulated time reached, wall time so far and an estimate
    of the time left; nothing otherwise (rich is imported only then)."""

    def __init__(self, duration: float, *, enabled: bool):
        self.duration = duration
        self.enabled = enabled and sys.stderr.isatty()
        self.bar = None

    def __enter__(self):
        if not self.enabled:
            return None
        import time

        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        self.bar = Progress(TextColumn("simulating"), BarColumn(), TextColumn("t = {task.fields[t]} / {task.total:g} s"),
                            TimeElapsedColumn(), TextColumn("{task.fields[left]}"), transient=True)
        self.bar.start()
        task = self.bar.add_task("simulating", total=self.duration, t="0", left="estimating")
        started = time.perf_counter()

        shown = [-1.0]  # wall time of the last redraw [s]

        def show(t: float) -> None:
            # Redrawn at most ten times a second: a redraw costs far more than a small scene's frame.
            now = time.perf_counter()
            if now - shown[0] < 0.1 and t < self.duration:
                return
            shown[0] = now
            self.bar.update(task, completed=t, t=f"{t:.4g}", left=remaining_text(now - started, t, self.duration))
        return show

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.stop()
