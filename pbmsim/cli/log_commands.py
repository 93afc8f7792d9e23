"""Commands that read logs: replay, export, diff, check.

Exit codes: 0 success or equal, 1 a difference was found (``replay --verify``, ``diff``,
``check``), 2 bad input (an unreadable log, a bad scene, a bad option). The heavy modules
(numpy, mcap, the engine) are imported inside the commands so that ``pbmsim run`` starts fast.

What these commands print comes largely from files (names, metadata, paths); it is escaped
where it is put into a report, and each report and message passes :func:`_echo` or
:func:`_fail`, which escape any control character left, so that none reaches the terminal.
"""

import math
from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from pbmsim.cli.app import app, check_backend_option, fail
from pbmsim.cli.limit_option import limit_option, limits_from
from pbmsim.errors import CommandError, Position, UserError
from pbmsim.limits import capped, using


class Format(str, Enum):
    table = "table"
    csv = "csv"
    json = "json"


@app.command()
def replay(
    log: Path = typer.Argument(..., help="A log written by `pbmsim run` (the .partial of a killed run works too)."),
    at: Optional[list[float]] = typer.Option(None, "--at", help="Print the state at this frame time [s]; repeatable."),
    particle: Optional[str] = typer.Option(None, "--particle", "-p", help="Print the trajectory of this particle, or of those a selector picks (cloth[-1,*])."),
    fmt: Format = typer.Option(Format.table, "--format", help=(
        "Output format of --at and --particle; csv or json without them: every frame.")),
    verify: bool = typer.Option(
        False, "--verify", help="Re-run the attached scene and check that every frame is bit-identical."
    ),
    limit: list[str] = limit_option(),
) -> None:
    """Summarize LOG, print states at frame times or a particle's trajectory, or verify it.

    Example: pbmsim replay cloth.mcap --at 0.5 --particle 'cloth[9,9]'
    """
    from pbmsim.tools import replay as show
    from pbmsim.log.reader import read_log

    try:
        with using(limits_from(limit)):
            if verify and (at or particle is not None):
                raise CommandError.at(Position("--verify"), "--verify re-runs the whole log; use it without --at and --particle")
            opened = read_log(log)
            if verify:
                from pbmsim.tools.verify import format_verification, verify

                result = verify(opened)
                _echo(format_verification(result), nl=False)
                if not result.ok:
                    raise typer.Exit(1)
                return
            if not at and particle is None and fmt is Format.table:
                _echo(show.format_summary(opened), nl=False)
                return
            frames = show.frames_at(opened, at) if at else opened.frames
            if particle is not None:
                text = show.trajectories(opened, frames, particle, fmt.value)
            else:
                text = show.state_at(opened, frames, fmt.value)
    except UserError as error:
        _fail(error)
    note = show.truncation_note(opened)
    if note:  # on stderr, so that CSV and JSON on stdout stay clean
        _echo(note, err=True)
    _echo(text, nl=False)


class DiffFormat(str, Enum):
    text = "text"
    json = "json"


class ExportFormat(str, Enum):
    csv = "csv"
    parquet = "parquet"
    rerun = "rerun"


@app.command("export")
def export_log(
    log: Path = typer.Argument(..., help="A log written by `pbmsim run` (the .partial of a killed run works too)."),
    to: ExportFormat = typer.Option(..., "--to", help="csv; parquet (the export extra); rerun, an .rrd (the rerun extra)."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="The file to write; default LOG with the format's suffix."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing file."),
    limit: list[str] = limit_option(),
) -> None:
    """Write every frame of LOG as a table: one row per (frame, particle), positions [m] and velocities [m/s] exact.

    Example: pbmsim export cloth.mcap --to csv -o cloth.csv
    """
    from pbmsim.api import read_log
    from pbmsim.cli.outputs import check_output, write_output
    from pbmsim.tools.export import FORMATS, export

    target = output if output is not None else log.with_suffix(FORMATS[to.value])
    try:
        with using(limits_from(limit)):
            check_output(target, force=force, what="table", example=f"run{FORMATS[to.value]}", inputs=[(log, "the log")])
            data = read_log(log)
            try:
                table = export(data, to.value, springs=_springs_of(log) if to is ExportFormat.rerun else None)
            except ModuleNotFoundError as missing:
                raise CommandError.at(Position("--to"), str(missing)) from None
            write_output(target, table, force=force, what="table")
    except UserError as error:
        _fail(error)
    _echo(f"wrote {target}: {len(data.times)} frames of {len(data.names)} particles")


def _springs_of(log: Path) -> list:
    """Per frame, the (a, b) rows of the springs in effect, from the scene attached to the log."""
    from pbmsim.log.reader import read_log
    from pbmsim.tools.render.pictures import pictures

    opened = read_log(log)
    return [(p.a, p.b) for p in pictures(opened, list(range(len(opened.frames))))]


@app.command("diff")
def diff_logs(
    a: Path = typer.Argument(..., help="The log to check."),
    b: Path = typer.Argument(..., help="The reference log (|b| scales --rtol)."),
    atol: float = typer.Option(0.0, "--atol", help="Absolute tolerance [m for positions, m/s for velocities]."),
    rtol: float = typer.Option(0.0, "--rtol", help="Relative tolerance (dimensionless)."),
    fmt: DiffFormat = typer.Option(DiffFormat.text, "--format", help="text, or json: one JSON object."),
    as_json: bool = typer.Option(False, "--json", hidden=True, help="The same as --format json."),
    limit: list[str] = limit_option(),
) -> None:
    """Compare the state frames of two logs at their common frame times.

    Values match when |a - b| <= atol + rtol·|b|; the defaults (0) demand bit-identical frames.
    Exit 0 equal, 1 different (or no common frame times, or other particles), 2 bad input.

    Example: pbmsim diff run.mcap scenes/golden/hanging_cloth.mcap --atol 1e-12
    """
    from pbmsim.tools.diff import compare
    from pbmsim.tools.diff_report import format_json, format_text
    from pbmsim.log.reader import read_log

    try:
        with using(limits_from(limit)):
            _check_tolerances(atol, rtol)
            problems = []
            logs = []
            for path in (a, b):  # report both unreadable logs at once
                try:
                    logs.append(read_log(path))
                except UserError as error:
                    problems.extend(error.problems)
            if problems:
                raise UserError(problems)
            result = compare(*logs, atol=atol, rtol=rtol)
    except UserError as error:
        _fail(error)
    _echo(format_json(result) if as_json or fmt is DiffFormat.json else format_text(result), nl=False)
    if not result.equal:
        raise typer.Exit(1)


@app.command()
def check(
    scenes: Optional[list[Path]] = typer.Argument(None, help="Scene files; default: every scenes/*.yaml."),
    golden: Optional[Path] = typer.Option(
        None, "--golden", help="Directory of golden logs; default: golden/ next to each scene."
    ),
    update: bool = typer.Option(False, "--update", help="Write the golden logs instead of checking them."),
    backend: Optional[str] = typer.Option(
        None, "--backend", help="Run on this backend (auto, numpy, compiled) instead of each scene's own."
    ),
    limit: list[str] = limit_option(),
) -> None:
    """Run scenes and compare each log with its golden log (scenes/golden/<stem>.mcap).

    Tolerances come from each scene's `check: {atol, rtol}` (default 0: bit-identical).
    Exit 0 all match, 1 any differ or missing, 2 bad input.

    Example: pbmsim check scenes/hanging_cloth.yaml --golden scenes/golden
    """
    from pbmsim.tools.golden import check_scene, default_scenes, format_check, golden_path, summary_line

    try:
        paths = list(scenes) if scenes else default_scenes(Path("."))
        if not paths:
            raise CommandError.at(Position("scenes"), "no scenes given and no scenes/*.yaml here; name the scene files")
        _check_distinct_goldens(paths, golden, golden_path)
        check_backend_option(backend)
        limits = limits_from(limit)
    except UserError as error:
        _fail(error)
    results, problems = [], []
    for scene in paths:
        try:
            with using(limits):
                result = check_scene(scene, golden_dir=golden, update=update, backend=backend)
        except UserError as error:
            problems.extend(error.problems)
            continue
        results.append(result)
        _echo(format_check(result), nl=False)
    _echo(summary_line(results, update=update))
    if problems:
        _fail(UserError(capped(problems, limits.problems)))
    if not all(r.ok for r in results):
        raise typer.Exit(1)


def _check_tolerances(atol: float, rtol: float) -> None:
    for flag, value in (("--atol", atol), ("--rtol", rtol)):
        if not (math.isfinite(value) and value >= 0):
            raise CommandError.at(Position(flag), f"{flag} must be a finite number >= 0; got {value}")


def _check_distinct_goldens(scenes: list[Path], golden_dir: Path | None, golden_path) -> None:
    """Two scenes with the same file name would share one golden log with --golden."""
    seen: dict[Path, Path] = {}
    for scene in scenes:
        target = golden_path(scene, golden_dir)
        if target in seen and seen[target].resolve() != scene.resolve():
            raise CommandError.at(
                Position(str(scene)), f"has the same golden log {target} as {seen[target]}; check them separately"
            )
        seen[target] = scene


def _echo(text: str, *, nl: bool = True, err: bool = False) -> None:
    """Print a report; control characters still in it (a field missed) are escaped."""
    from pbmsim.log.untrusted import printable

    typer.echo(printable(text), nl=nl, err=err)


def _fail(error: UserError) -> None:
    """:func:`pbmsim.cli.app.fail` with the problems' files and messages escaped."""
    from pbmsim.log.untrusted import escaped_error

    fail(escaped_error(error))
