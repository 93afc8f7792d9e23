"""A log rendered to a file chosen by its suffix: ``.mp4`` (H.264 through imageio-ffmpeg's own
ffmpeg), ``.gif`` (Pillow), ``.png`` (one frame), ``.html`` (the player of ``html_player``)."""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from pbmsim.optional import load
from pbmsim.tools.render import pictures as P
from pbmsim.tools.render import raster

SUFFIXES = (".mp4", ".gif", ".png", ".html")


@dataclass(frozen=True)
class RenderSettings:
    fps: float = 30.0  # pictures per second of simulated time (and of the video)
    width: int = 800
    height: int = 600
    view: str | None = None  # None: xy in 2-D, 3d in 3-D
    trail: float = 0.0  # [s] of earlier positions drawn behind each particle
    at: float | None = None  # for .png: the frame at or after this time [s]; None: the last


def render(log, suffix: str, settings: RenderSettings, on_picture: Callable[[int, int], None] | None = None) -> bytes:
    """The bytes of ``log`` (a ``pbmsim.log.reader.Log``) rendered as ``suffix``."""
    if suffix == ".html":
        from pbmsim.tools.render.html_player import player

        return player(log, settings)
    load("PIL", what=f"rendering {suffix}", extra="render")
    times = [f.t for f in log.frames]
    if suffix == ".png":
        at = times[-1] if settings.at is None else settings.at
        chosen = [next((k for k, t in enumerate(times) if t >= at - 1e-12), len(times) - 1)]
    else:
        chosen = P.frames_at_fps(times, settings.fps)
    drawn = list(P.pictures(log, chosen))
    view = settings.view or ("xy" if log.run["dim"] == "2" else "3d")
    camera = raster.Camera(*raster.bounds(drawn, view), settings.width, settings.height)
    title = log.run.get("scene_name", log.scene_name)
    images = []
    for k, picture in enumerate(drawn):
        trail = [p.x for p in drawn[max(0, k - int(settings.trail * settings.fps)):k] if len(p.x) == len(picture.x)]
        images.append(raster.draw(picture, camera, view, title=title, trail=trail))
        if on_picture is not None:
            on_picture(k + 1, len(drawn))
    return _encode(images, suffix, settings.fps)


def _encode(images: list, suffix: str, fps: float) -> bytes:
    import io

    if suffix == ".png":
        out = io.BytesIO()
        images[0].save(out, format="PNG")
        return out.getvalue()
    if suffix == ".gif":
        out = io.BytesIO()
        images[0].save(out, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
        return out.getvalue()
    ffmpeg = load("imageio_ffmpeg", what=f"rendering {suffix}", extra="render")
    width, height = images[0].size
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "video.mp4"
        writer = ffmpeg.write_frames(str(path), (width, height), fps=fps, codec="libx264", pix_fmt_out="yuv420p",
                                     macro_block_size=2, ffmpeg_log_level="error")
        writer.send(None)
        for image in images:
            writer.send(np.asarray(image, np.uint8).tobytes())
        writer.close()
        return path.read_bytes()
