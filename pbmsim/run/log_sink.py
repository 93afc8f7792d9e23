"""What a run records about itself: the ``pbmsim.run`` and ``pbmsim.run_end`` metadata, and the
sink that writes frames of a run into an MCAP log."""

from __future__ import annotations

import json
import os
import platform
import sys

from pbmsim.errors import SimulationFailure, Terminated
from pbmsim import fingerprint
from pbmsim.log.writer import LogWriter
from pbmsim.run.loop import Sink

#: Version of the log layout, so readers can refuse logs they do not understand.
LOG_FORMAT = "pbmsim-log/1"


def run_metadata(built, settings, *, command: list[str]) -> dict[str, str]:
    """Everything needed to reproduce the run (the scene bytes travel as an attachment)."""
    import numpy

    system = built.system
    groups = {name: {"start": g.start, "shape": list(g.shape)} for name, g in built.names.groups.items()}
    return {
        "format": LOG_FORMAT,
        "pbmsim": fingerprint.package_version("pbmsim"),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "mcap": fingerprint.package_version("mcap"),
        "platform": platform.platform(),
        "command": " ".join(command),
        "scene_name": built.scene.spec.name,
        "scene_file": built.scene.path.name,
        "scene_sha256": built.scene.sha256,
        "dim": str(system.space_dim),
        "particles": str(system.n_particles),
        "springs": str(built.spring_count),
        "particle_names": json.dumps(system.particle_names, separators=(",", ":")),
        "groups": json.dumps(groups, separators=(",", ":")),
        "fixed": json.dumps([int(i) for i in system.particle_fixed.nonzero()[0]], separators=(",", ":")),
        "solver": settings.method,
        "backend": settings.backend,
        "dt": repr(settings.dt) if settings.dt is not None else "adaptive",
        "rtol": repr(settings.rtol),
        "atol": repr(settings.atol),
        "output_interval": repr(settings.interval),
        "duration": repr(settings.duration),
        "fingerprint": json.dumps(fingerprint.fingerprint(), separators=(",", ":")),
        "portable": settings.portable,
    }


def run_end_metadata(result) -> dict[str, str]:
    """How the run ended. ``wall_seconds`` is the one field that differs between identical runs;
    with SOURCE_DATE_EPOCH set (the reproducible-builds convention) it is written as 0 so the
    whole file is byte-identical."""
    wall = 0.0 if "SOURCE_DATE_EPOCH" in os.environ else result.wall_seconds
    return {
        "status": result.status,
        "reason": result.reason,
        "steps": str(result.steps),
        "nfev": str(result.nfev),
        "frames": str(result.frames),
        "t_end": repr(float(result.t_end)),
        "solver_stats": json.dumps(result.stats, separators=(",", ":"), default=float),
        "wall_seconds": f"{wall:.6f}",
    }


class LogSink(Sink):
    """Writes each frame's state (and diagnostics, and the viz channels if given) into a
    ``LogWriter``."""

    def __init__(self, writer: LogWriter, system, *, viz=None):
        self.writer = writer
        self.dim = system.space_dim
        #: A ``pbmsim.run.viz_sink.VizChannels``, or None for a log without viz channels.
        self.viz = viz

    def event(self, t, event):
        self.writer.write_event(t, event)

    def system(self, t, system):
        if self.viz is not None:
            self.viz.system(system)

    def frame(self, t, step, y, diagnostics, layout):
        half = y.size // 2
        x, v = y[:half].reshape(-1, self.dim), y[half:].reshape(-1, self.dim)
        self.writer.write_state(t, step, layout, x, v)
        if diagnostics is not None:
            self.writer.write_diagnostics(t, diagnostics)
        if self.viz is not None:
            self.viz.frame(t, x, v)




def default_command() -> list[str]:
    return ["pbmsim", *sys.argv[1:]]


def record_run(built, settings, writer: LogWriter, *, command: list[str], on_progress=None,
               viz: bool | None = None, viz_every: int = 1, sinks=()):
    """Start the log, run, and finish the log however the run ends; return (result, path).

    ``viz`` adds the Foxglove channels of :mod:`pbmsim.run.viz_sink` on every ``viz_every``-th frame
    (None: as the scene's ``output.viz`` says); ``sinks`` also get every frame and event (e.g. a
    ``Recorder``). A failed run (SimulationFailure) and an interrupted one (KeyboardInterrupt,
    Terminated) are re-raised after their log is finished, marked failed or interrupted;
    anything else removes the partial log."""
    from pbmsim.run.loop import RunResult, run

    if viz is None:
        viz = bool(getattr(built.scene.spec.output, "viz", False))
    try:
        writer.start(
            run=run_metadata(built, settings, command=command),
            scene_name=built.scene.path.name,
            scene_bytes=built.scene.source,
        )
        channels = None
        if viz:
            from pbmsim.run.viz_sink import VizChannels

            channels = VizChannels(writer, built, every=viz_every)
    except BaseException:
        writer.abort()
        raise
    try:
        sink = LogSink(writer, built.system, viz=channels)
        result = run(built, settings, sinks=[sink, *sinks], on_progress=on_progress)
    except SimulationFailure as failure:
        writer.finish(run_end_metadata(failure.result))
        raise
    except (KeyboardInterrupt, Terminated) as stop:
        # Interrupted inside the run loop: the result so far; before it: a log with no frames.
        stopped = getattr(stop, "result", None) or RunResult(
            "interrupted", 0, 0, 0, 0.0, 0.0, "interrupted before the first step"
        )
        writer.finish(run_end_metadata(stopped))
        raise
    except BaseException:
        writer.abort()
        raise
    return result, writer.finish(run_end_metadata(result))
