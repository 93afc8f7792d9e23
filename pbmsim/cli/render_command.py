"""``pbmsim render``: draw a run from its log as MP4, GIF, PNG or a self-contained HTML player
(the ``render`` extra for the pictures; the HTML page needs nothing)."""

import re
import sys
from pathlib import Path
from typing import Optional

import typer

from pbmsim.cli.app import app, fail
from pbmsim.cli.limit_option import limit_option, limits_from
from pbmsim.cli.outputs import check_output, write_output
from pbmsim.errors import CommandError, Position, UserError
from pbmsim.limits import using


@app.command()
def render(
    log: Path = typer.Argument(..., help="A log written by `pbmsim run` (the .partial of a killed run works too)."),
    output: Optional[Path] = typer.Option(
        None, "-o", "--output", help="The file to write, .mp4, .gif, .png or .html by its suffix; default LOG.mp4."),
    fps: float = typer.Option(30.0, "--fps", help="Pictures per second of simulated time (and of the video)."),
    size: str = typer.Option("800x600", "--size", metavar="WxH", help="The picture's size in pixels."),
    view: Optional[str] = typer.Option(None, "--view", metavar="xy|xz|yz|3d", help="Axes to draw; default xy in 2-D, 3d in 3-D."),
    trail: float = typer.Option(0.0, "--trail", metavar="SECONDS", help="Draw each particle's positions of the last S [s]."),
    at: Optional[float] = typer.Option(None, "--at", metavar="SECONDS", help="For .png: the frame at this time [s]; default the last."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing file."),
    limit: list[str] = limit_option(),
) -> None:
    """Draw LOG: particles, springs coloured by strain, walls and mouse springs, with the clock.

    Example: pbmsim render cloth.mcap -o cloth.gif --fps 20 --view 3d
    """
    from pbmsim.log.reader import read_log
    from pbmsim.tools.render.raster import VIEWS
    from pbmsim.tools.render.video import SUFFIXES, render as draw

    target = output if output is not None else log.with_suffix(".mp4")
    try:
        with using(limits_from(limit)):
            settings = _settings(fps, size, view, trail, at, VIEWS)
            suffix = target.suffix.lower()
            if suffix not in SUFFIXES:
                raise CommandError.at(Position("-o"), f"'{target.name}' ends in neither of {', '.join(SUFFIXES)}; "
                                                      "the suffix chooses the format")
            check_output(target, force=force, what="rendering", example=f"run{suffix}", inputs=[(log, "the log")])
            opened = read_log(log)
            if not opened.frames:
                raise CommandError.at(Position(str(log)), "has no frames to draw")
            try:
                data = draw(opened, suffix, settings, _progress() if sys.stderr.isatty() else None)
            except ModuleNotFoundError as missing:
                raise CommandError.at(Position("-o"), str(missing)) from None
            write_output(target, data, force=force, what="rendering")
    except UserError as error:
        fail(error)
    typer.echo(f"wrote {target}")


def _settings(fps: float, size: str, view: str | None, trail: float, at: float | None, views):
    from pbmsim.tools.render.video import RenderSettings

    match = re.fullmatch(r"(\d{2,5})x(\d{2,5})", size)
    if not match or not all(16 <= int(v) <= 8192 for v in match.groups()):
        raise CommandError.at(Position("--size"), f"give WIDTHxHEIGHT in pixels, each 16 to 8192, e.g. 800x600; got '{size}'")
    if not 0 < fps <= 1000:
        raise CommandError.at(Position("--fps"), f"must be above 0 and at most 1000; got {fps:g}")
    if view is not None and view not in views:
        raise CommandError.at(Position("--view"), f"choose one of {', '.join(views)}; got '{view}'")
    if not 0 <= trail < float("inf"):
        raise CommandError.at(Position("--trail"), f"must be a duration >= 0 [s]; got {trail:g}")
    width, height = (int(v) + int(v) % 2 for v in match.groups())  # even sizes, as H.264 needs
    return RenderSettings(fps=fps, width=width, height=height, view=view, trail=trail, at=at)


def _progress():
    def show(done: int, total: int) -> None:
        end = "\n" if done == total else ""
        print(f"\rrendering: {done}/{total} pictures", end=end, file=sys.stderr, flush=True)
    return show
