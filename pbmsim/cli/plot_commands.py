"""``pbmsim plot``: PNG plots of a log (energy, trajectories, solver statistics) or of a
``pbmsim bench --csv`` file (the work-precision plot). Needs matplotlib: the ``plot`` extra."""

from pathlib import Path
from typing import Optional

import typer

from pbmsim.cli.app import app, fail
from pbmsim.cli.limit_option import limit_option, limits_from
from pbmsim.cli.outputs import check_output, write_output
from pbmsim.errors import CommandError, Position, UserError
from pbmsim.limits import using


@app.command()
def plot(
    source: Path = typer.Argument(..., help="A log written by `pbmsim run`, or a CSV of `pbmsim bench --csv`."),
    quantity: str = typer.Option(
        "energy", "--quantity", help="What to plot from a log: energy, trajectory or stats (solver counts)."),
    particle: Optional[list[str]] = typer.Option(
        None, "--particle", "-p", help="With --quantity trajectory: this particle (repeatable); default: all, up to 20."),
    axes: str = typer.Option("xy", "--axes", help="With --quantity trajectory: the two axes to project on (xy, xz, yz …)."),
    output: Optional[Path] = typer.Option(
        None, "-o", "--output", help="The PNG to write; default: LOG-QUANTITY.png next to the log (BENCH.png next to a CSV)."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing PNG."),
    limit: list[str] = limit_option(),
) -> None:
    """Draw a PNG of a log (energy, trajectories, solver counts) or a bench CSV.

    From a log, --quantity energy draws kinetic, potential and total energy
    over time, trajectory the particles' paths projected on --axes, stats
    the solver's counts so far. From a `pbmsim bench --csv` file: the
    work-precision plot.

    Example: pbmsim plot cloth.mcap --quantity trajectory -p 'cloth[9,9]'
    """
    from pbmsim.tools import plot as draw
    from pbmsim.tools.bench.plot import PlotUnavailable, check_available
    from pbmsim.errors import did_you_mean

    try:
        with using(limits_from(limit)):
            bench = source.suffix.lower() == ".csv"
            if not bench and quantity not in draw.QUANTITIES:
                raise CommandError.at(
                    Position("--quantity"),
                    f"unknown quantity '{quantity}'{did_you_mean(quantity, draw.QUANTITIES)}; choose one of: {', '.join(draw.QUANTITIES)}",
                )
            path = output if output is not None else draw.default_output(source, None if bench else quantity)
            if path.suffix.lower() != ".png":
                raise CommandError.at(Position(str(path)), "pbmsim plot writes a PNG; give a file name ending in .png")
            if path.exists() and source.exists() and path.resolve() == source.resolve():
                raise CommandError.at(Position(str(path)), "the PNG would overwrite its own input; choose another -o")
            check_output(path, force=force, what="PNG", example="plot.png")
            try:
                check_available()
            except PlotUnavailable:
                typer.echo(draw.MISSING, err=True)
                raise typer.Exit(2)
            if bench:
                from pbmsim.tools.bench.plot import figure

                fig = figure(draw.bench_rows(source), title=f"work-precision: {source.name}")
            else:
                from pbmsim.log.arrays import read_log

                fig = draw.log_figure(read_log(source), quantity, particles=particle or [], axes=axes)
            write_output(path, draw.png_bytes(fig), force=force, what="PNG")
    except UserError as error:
        from pbmsim.log.untrusted import escaped_error

        fail(escaped_error(error))  # particle names quoted from the log may hold control characters
    from pbmsim.log.untrusted import plain

    typer.echo(f"wrote {plain(path)}")
