"""``pbmsim sweep``: run every combination of scene overrides and solvers, one log each, and
summarize them in a CSV (docs/sweep.md)."""

import dataclasses
import os
from contextlib import suppress
from pathlib import Path
from typing import Optional

import typer

from pbmsim.cli.app import app, check_backend_option, fail
from pbmsim.cli.limit_option import limit_option, limits_from
from pbmsim.limits import using
from pbmsim.errors import CommandError, Position, Terminated, UserError


@app.command()
def sweep(
    scene: Path = typer.Argument(..., help="The scene file (YAML) to sweep."),
    set_: Optional[list[str]] = typer.Option(
        None, "--set", metavar="KEY=V1,V2", help="KEY=V1,V2,...: values of a scene field, by dotted path (repeatable; docs/sweep.md)."),
    solver: Optional[list[str]] = typer.Option(
        None, "--solver", "-s", help="Solvers to sweep too: repeatable, or a comma list, e.g. rk4,verlet."),
    jobs: Optional[int] = typer.Option(None, "-j", "--jobs", help="Runs at once; default: the number of CPUs."),
    scheduler: str = typer.Option(
        "pool", "--scheduler", help="pool (processes here), dask (a local Dask cluster) or a Dask address tcp://HOST:PORT."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", metavar="DIR", help="Directory for the logs and sweep.csv; default `<scene name>-sweep`."),
    reference: Optional[Path] = typer.Option(
        None, "--reference", help="A log to measure each run against: the CSV gets error_final [m] at the last common frame."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing logs and sweep.csv."),
    backend: Optional[str] = typer.Option(None, "--backend", help="Run every run on this backend (auto, numpy, compiled)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print only the summary line."),
    limit: list[str] = limit_option(),
) -> None:
    """Run every combination of --set values: one log each, and a CSV summary.

    KEY is a dotted path into the scene: solver.dt, forces.0.ks,
    forces.tie.ks (an entry by name), forces.spring.ks (by type, if only
    one entry has it). Each run writes DIR/<scene>-<run>_<values>.mcap and
    a row of DIR/sweep.csv. Exit 0 all ok, 3 some run failed. At most 10,000 runs
    (--limit runs=N).

    Example: pbmsim sweep scenes/spring_pendulum.yaml -o pendulum
    --set solver.dt=0.01,0.005 --set forces.spring.ks=500,1000 -j 2
    """
    try:
        _check_options(jobs, scheduler)
        limits = limits_from(limit)
        out_dir = output if output is not None else _default_dir(scene, limits)
        check_backend_option(backend)
        plan = _plan(scene, set_, solver, out_dir, force=force, limits=limits, reference=reference)
        if scheduler.startswith("tcp://"):
            from pbmsim.tools import sweep_cluster

            sweep_cluster.check_scheduler(scheduler)  # before any file is made: is it one at all?
        created = not out_dir.exists()
        out_dir.mkdir(exist_ok=True)
        summary = _summary(plan, out_dir, force=force, reference=reference)
    except UserError as error:
        fail(error)

    rows = _execute(plan, summary, jobs=jobs, scheduler=scheduler, quiet=quiet, scene=scene, created=created,
                    backend=backend)
    _report(rows, plan.total, summary.path)


def _execute(plan, summary, *, jobs: int | None, scheduler: str, quiet: bool, scene: Path, created: bool,
             backend: str | None = None):
    """Run the plan, each row into the summary as it comes; a stop (exit 130/143) keeps what ran,
    a scheduler that fails before anything ran removes what the sweep made."""
    from pbmsim.tools import sweep as runs

    out_dir = summary.path.parent

    def show(row) -> None:
        summary.add(row)
        if not quiet:
            detail = f"{row.frames} frames, {row.steps} steps" if row.ok else row.reason
            typer.echo(f"run {row.task.index + 1}/{plan.total} {row.status}: {Path(row.task.log).name} ({detail})")

    try:
        tasks = (dataclasses.replace(task, backend=backend) for task in plan.tasks())
        rows = runs.execute(tasks, jobs=jobs or os.cpu_count() or 1, scheduler=scheduler, on_row=show,
                            total=plan.total)
    except (KeyboardInterrupt, Terminated) as stop:
        summary.close()
        typer.echo(f"{scene}: sweep interrupted; the logs so far are kept in {out_dir} (cut short ones marked interrupted); "
                   f"{summary.path} has a row for each run that finished", err=True)
        raise typer.Exit(143 if isinstance(stop, Terminated) else 130)
    except UserError as error:  # e.g. no Dask scheduler at that address: nothing ran
        summary.close()
        with suppress(OSError):
            summary.path.unlink()
            if created:
                out_dir.rmdir()  # only if nothing else is in it
        fail(error)
    summary.close()
    return rows


def _check_options(jobs: int | None, scheduler: str) -> None:
    from pbmsim.tools import sweep_cluster

    if jobs is not None and jobs < 1:
        raise CommandError.at(Position("--jobs"), f"must be a whole number >= 1; got {jobs}")
    problem = sweep_cluster.address_problem(scheduler)
    if problem:
        raise CommandError.at(Position("--scheduler"), problem)
    if scheduler != "pool":
        _need_dask(sweep_cluster.CLUSTER_MISSING)


def _default_dir(scene: Path, limits) -> Path:
    from pbmsim.scene.scene_file import load_scene

    return Path(f"{load_scene(scene, limits=limits).spec.name}-sweep")


def _plan(scene: Path, sets, solver: list[str] | None, out_dir: Path, *, force: bool, limits, reference: Path | None):
    """The checked plan of the sweep; CommandError for a bad directory, an unreadable reference or
    outputs that exist (without ``force``)."""
    from pbmsim.tools import sweep_plan

    if out_dir.exists() and not out_dir.is_dir():
        raise CommandError.at(Position(str(out_dir)), "is a file, not a directory; give a directory for the logs with -o")
    if not out_dir.parent.is_dir():
        raise CommandError.at(Position(str(out_dir)), f"the directory {out_dir.parent} does not exist; create it first")
    if reference is not None:
        from pbmsim.log.reader import read_log

        with using(limits):
            read_log(reference)  # unreadable: say so before running anything
    from pbmsim.cli.option_lists import names_given

    solvers = names_given(solver)
    plan = sweep_plan.prepare(scene, list(sets or []), solvers, out_dir, force=force, limits=limits)
    existing = sweep_plan.existing_outputs(plan, out_dir)
    if existing and not force:
        others = f" and {len(existing) - 1} more" if len(existing) > 1 else ""
        raise CommandError.at(Position(str(existing[0])), f"already exists{others}; pass --force to overwrite, or choose another -o")
    # sweep.csv is replaced with --force only if a regular file (and never the scene, should it be named so).
    if out_dir.is_dir():
        from pbmsim.destination import check_target

        check_target(out_dir / sweep_plan.CSV_NAME, force=True, refuse=lambda p, m: CommandError.at(Position(str(p)), m),
                     what="summary", example=sweep_plan.CSV_NAME, inputs=[(scene, "the scene file")])
    return plan


def _summary(plan, out_dir: Path, *, force: bool, reference: Path | None):
    from pbmsim.tools import sweep_plan, sweep_summary

    against = sweep_summary.Reference(reference) if reference is not None else None
    return sweep_summary.SummaryCsv(out_dir / sweep_plan.CSV_NAME, plan.keys, compared=reference is not None,
                                    force=force, reference=against)


def _report(rows, total: int, csv_path: Path) -> None:
    counts = ", ".join(f"{sum(r.status == s for r in rows)} {s}" for s in ("ok", "failed", "error", "interrupted")
                       if s == "ok" or any(r.status == s for r in rows))
    typer.echo(f"{total} run{'s' if total != 1 else ''}: {counts}; wrote {csv_path}")
    if any(not r.ok for r in rows):
        raise typer.Exit(3)


def _need_dask(message: str) -> None:
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        typer.echo(message, err=True)
        raise typer.Exit(2)
