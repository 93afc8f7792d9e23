"""The Python API: the same pipeline as ``pbmsim run``, returning arrays.

    scene = pbmsim.load("scenes/projectile_drag.yaml")
    result = pbmsim.simulate(scene, solver="rk4", dt=1e-3)
    result.times, result.x, result.v     # (frames,), (frames, n, d), (frames, n, d)

User mistakes raise the same errors the CLI prints (``pbmsim.errors.SceneError`` …), each with
its file:line:col position in ``error.problems``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pbmsim.engine.build import BuiltScene, build
from pbmsim.runner import Recorder, RunResult, RunSettings, run
from pbmsim.scene.load import Scene, load_scene, parse_scene


@dataclass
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

    def particle(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(x, v) trajectories of one particle, shape (frames, d) each."""
        i = self.names.index(name)
        return self.x[:, i], self.v[:, i]


def load(path: str | Path) -> Scene:
    """Read and validate a scene file."""
    return load_scene(path)


def loads(text: str, *, file: str = "<scene>") -> Scene:
    """Validate a scene given as YAML text (``file`` names it in error messages)."""
    try:
        source = text.encode("utf-8")
    except UnicodeEncodeError as exc:  # a lone surrogate: no file could hold it
        from pbmsim.errors import SceneError
        from pbmsim.scene.loader import position_at

        raise SceneError.at(position_at(file, text, exc.start), "the text holds a lone surrogate character, which is not valid Unicode; remove it") from None
    return parse_scene(source, file)


def simulate(
    scene: Scene | BuiltScene | str | Path,
    *,
    solver: str | None = None,
    dt: float | None = None,
    duration: float | None = None,
    rtol: float | None = None,
    atol: float | None = None,
) -> Result:
    """Run a scene (a path, a loaded Scene or a built one) and return its frames as arrays."""
    if isinstance(scene, (str, Path)):
        scene = load_scene(scene)
    built = scene if isinstance(scene, BuiltScene) else build(scene)
    settings = RunSettings.from_scene(built, method=solver, dt=dt, duration=duration, rtol=rtol, atol=atol)
    recorder = Recorder()
    outcome = run(built, settings, sinks=[recorder])
    d = built.system.space_dim
    n = max(s.size for s in recorder.states) // (2 * d)
    x = np.full((len(recorder.times), n, d), np.nan)
    v = np.full_like(x, np.nan)
    for k, state in enumerate(recorder.states):
        rows = state.size // (2 * d)  # layouts only append, so a frame fills the first rows
        x[k, :rows] = state[: rows * d].reshape(rows, d)
        v[k, :rows] = state[rows * d :].reshape(rows, d)
    names = recorder.names or list(built.system.particle_names)
    return Result(
        names=names,
        times=np.array(recorder.times),
        x=x,
        v=v,
        diagnostics=recorder.diagnostics,
        run=outcome,
    )
