"""The Python API: the same pipeline as ``pbmsim run``, returning arrays.

    scene = pbmsim.load("scenes/projectile_drag.yaml")
    result = pbmsim.simulate(scene, solver="rk4", dt=1e-3)
    result.times, result.x, result.v     # (frames,), (frames, n, d), (frames, n, d)

User mistakes raise the same errors the CLI prints (``pbmsim.errors.SceneError`` …), each with
its file:line:col position in ``error.problems``. ``limits=`` bounds what a scene may hold
(``pbmsim.limits.Limits``; by default the defaults with the ``PBMSIM_MAX_*`` environment
variables applied); a scene keeps its limits for building and running it.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pbmsim.model.build import Model, build
from pbmsim.limits import Limits, current
from pbmsim.log.arrays import LogData, frames_summary, stack_frames
from pbmsim.run import pipeline
from pbmsim.run.loop import Recorder, RunResult
from pbmsim.scene.scene_file import Scene, load_scene, parse_scene


@dataclass(repr=False)
class Result:
    """Frames of one run: times [s], positions x [m] and velocities v [m/s] per particle.

    Particles created mid-run have NaN rows in the frames before they exist; ``names`` are the
    particles at the end of the run."""

    names: list[str]
    times: np.ndarray
    x: np.ndarray
    v: np.ndarray
    diagnostics: list[dict]
    run: RunResult

    def __repr__(self) -> str:
        return frames_summary("Result", self.names, self.times, self.x, self.run.status)

    def particle(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(x, v) trajectories of one particle, shape (frames, d) each."""
        i = self.names.index(name)
        return self.x[:, i], self.v[:, i]


def load(path: str | Path, *, limits: Limits | None = None) -> Scene:
    """Read and validate a scene file."""
    return load_scene(path, limits=limits)


def loads(text: str, *, file: str = "<scene>", limits: Limits | None = None) -> Scene:
    """Validate a scene given as YAML text (``file`` names it in error messages)."""
    limits = current() if limits is None else limits
    if len(text) > limits.file_bytes:  # no encoding can make it shorter: refuse before copying it
        from pbmsim.scene.source_text import check_scene_size

        check_scene_size(text, file, limits)
    try:
        source = text.encode("utf-8")
    except UnicodeEncodeError as exc:  # a lone surrogate: no file could hold it
        from pbmsim.errors import SceneError
        from pbmsim.scene.document import position_at

        raise SceneError.at(position_at(file, text, exc.start), "the text holds a lone surrogate character, which is not valid Unicode; remove it") from None
    return parse_scene(source, file, limits=limits)


def simulate(
    scene: Scene | Model | str | Path,
    *,
    solver: str | None = None,
    dt: float | None = None,
    duration: float | None = None,
    rtol: float | None = None,
    atol: float | None = None,
    backend: str | None = None,
    threads: int | None = None,
    log: str | Path | None = None,
    force: bool = False,
    viz: bool | None = None,
    set: dict | None = None,
) -> Result:
    """Run a scene (a path, a loaded Scene or a built one) and return its frames as arrays.

    ``set`` changes values of the scene before it runs, keyed as ``pbmsim sweep --set`` keys them
    (``{"forces.spring.ks": 10.0, "particles[0].x": [0, 1]}``); the scene run, and logged, is the
    changed one, so ``pbmsim replay --verify`` of the log re-runs it. (A loaded scene's spec is
    immutable: this is the way to change it.)

    ``solver``, ``dt`` [s], ``duration`` [s], ``rtol``, ``atol`` and ``backend`` ("auto", "numpy"
    or "compiled") override the scene's ``solver`` and ``duration`` entries; ``threads`` are the
    compiled backend's (None: all cores for a large scene; the results do not depend on it).
    ``log`` writes the run to that MCAP file too (never over one unless ``force``; ``viz`` adds
    the Foxglove channels, None: as the scene's ``output.viz`` says). A run that becomes
    non-finite raises ``pbmsim.errors.SimulationFailure``; its log, if any, is kept, marked failed."""
    if isinstance(scene, (str, Path)):
        scene = load_scene(scene)
    if set:
        from pbmsim.scene.overrides import with_values

        scene = with_values(scene.scene if isinstance(scene, Model) else scene, set, by="pbmsim.simulate")
    built = scene if isinstance(scene, Model) else build(scene)
    overrides = pipeline.Overrides(method=solver, dt=dt, duration=duration, rtol=rtol, atol=atol, backend=backend,
                                   threads=threads)
    settings, _ = pipeline.settings(built, overrides, names=pipeline.KEYWORDS)
    recorder = Recorder()
    writer = None
    if log is not None:
        from pbmsim.log.writer import LogWriter

        writer = LogWriter(Path(log), force=force, flush_seconds=math.inf)
    with writer if writer is not None else contextlib.nullcontext():  # a stop before the log starts: no partial
        outcome = pipeline.execute(built, settings, sinks=[recorder], log=writer, command=["pbmsim.simulate"], viz=viz)
    d = built.system.space_dim
    n = max(s.size for s in recorder.states) // (2 * d)
    # Layouts only append, so a frame fills the first rows.
    x = stack_frames([s[: s.size // 2] for s in recorder.states], n, d)
    v = stack_frames([s[s.size // 2 :] for s in recorder.states], n, d)
    names = recorder.names or list(built.system.particle_names)
    return Result(
        names=names,
        times=np.array(recorder.times),
        x=x,
        v=v,
        diagnostics=recorder.diagnostics,
        run=outcome,
    )


def read_log(path: str | Path) -> LogData:
    """Read a log written by ``pbmsim run`` into arrays: ``names``, ``times`` [s], ``x`` [m] and
    ``v`` [m/s] of shape (frames, n, d) as ``simulate`` returns them (NaN before a particle is
    created), ``diagnostics``, ``events``, the ``run`` / ``run_end`` metadata and ``status``.
    Raises ``pbmsim.errors.LogError`` if the file is not a readable pbmsim log."""
    from pbmsim.log.arrays import read_log as read_arrays

    return read_arrays(path)
