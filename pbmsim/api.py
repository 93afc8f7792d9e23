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
    """Frames of one run: times [s], positions x [m] and velocities v [m/s] per particle."""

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
    return parse_scene(text.encode("utf-8"), file)


def simulate(
    scene: Scene | BuiltScene | str | Path,
    *,
    solver: str | None = None,
    dt: float | None = None,
    duration: float | None = None,
) -> Result:
    """Run a scene (a path, a loaded Scene or a built one) and return its frames as arrays."""
    if isinstance(scene, (str, Path)):
        scene = load_scene(scene)
    built = scene if isinstance(scene, BuiltScene) else build(scene)
    settings = RunSettings.from_scene(built, method=solver, dt=dt, duration=duration)
    recorder = Recorder()
    outcome = run(built, settings, sinks=[recorder])
    system = built.system
    shape = (len(recorder.times), system.n_particles, system.space_dim)
    states = np.array(recorder.states)
    half = states.shape[1] // 2
    return Result(
        names=list(system.particle_names),
        times=np.array(recorder.times),
        x=states[:, :half].reshape(shape),
        v=states[:, half:].reshape(shape),
        diagnostics=recorder.diagnostics,
        run=outcome,
    )
