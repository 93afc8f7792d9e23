"""The run loop: step a built scene with a solver and hand every output frame to sinks.

Frames are written at exact output times whatever the solver's step: inside each output interval
the solver takes steps of ``dt`` and the last step is shortened to land on the frame time. Frame
k is at k·interval (computed by multiplication, so no drift accumulates), and a final frame is at
``duration``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from pbmsim.engine.build import BuiltScene
from pbmsim.errors import SimulationFailure, Terminated
from pbmsim.solvers import SOLVERS

#: Frame times closer than this fraction of the interval to ``duration`` merge with it.
_TIME_SLACK = 1e-9


@dataclass(frozen=True)
class RunSettings:
    """The solver settings of one run: the scene's, with command-line overrides applied."""

    method: str
    dt: float  # [s]
    duration: float  # [s]
    interval: float  # [s] between frames
    diagnostics: bool = True

    @classmethod
    def from_scene(cls, built: BuiltScene, *, method=None, dt=None, duration=None) -> "RunSettings":
        spec = built.scene.spec
        return cls(
            method=method or spec.solver.method,
            dt=dt if dt is not None else spec.solver.dt,
            duration=duration if duration is not None else spec.duration,
            interval=spec.output.interval,
            diagnostics=spec.output.diagnostics,
        )


def frame_times(duration: float, interval: float) -> np.ndarray:
    """0, interval, 2·interval, … below ``duration``, then ``duration`` itself [s]."""
    count = int(np.floor(duration / interval * (1 + _TIME_SLACK)))
    times = np.arange(count + 1) * interval
    times = times[times < duration * (1 - _TIME_SLACK)]
    return np.append(times, duration)


class Sink(Protocol):
    """Where frames go: the MCAP log, an in-memory recorder, a progress bar."""

    def frame(self, t: float, step: int, y: np.ndarray, diagnostics: dict | None) -> None: ...

    def event(self, t: float, event: dict) -> None: ...


@dataclass
class Recorder:
    """Keeps every frame in memory (tests, the Python API)."""

    times: list[float] = field(default_factory=list)
    states: list[np.ndarray] = field(default_factory=list)
    diagnostics: list[dict] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)

    def event(self, t, event):
        self.events.append({"t": t, **event})

    def frame(self, t, step, y, diagnostics):
        self.times.append(t)
        self.states.append(y.copy())
        if diagnostics is not None:
            self.diagnostics.append(diagnostics)


@dataclass
class RunResult:
    status: str  # ok | failed | interrupted
    steps: int
    nfev: int
    frames: int
    wall_seconds: float
    t_end: float  # [s] the last time reached
    reason: str = ""
    state: np.ndarray | None = None


def run(
    built: BuiltScene,
    settings: RunSettings,
    *,
    sinks: list[Sink] = (),
    on_progress: Callable[[float], None] | None = None,
) -> RunResult:
    """Integrate ``built`` under ``settings``; raise SimulationFailure on a non-finite state.

    KeyboardInterrupt and Terminated propagate after the result so far is recorded in
    ``exc.result`` (the caller finalizes its log)."""
    system = built.system
    solver = SOLVERS[settings.method](system)
    dt = settings.dt
    y = system.get_state()
    if system.walls is not None:
        from pbmsim.engine.collisions import CollidingStepper

        listeners = [sink.event for sink in sinks if hasattr(sink, "event")]

        def on_event(t_event: float, event: dict) -> None:
            for listen in listeners:
                listen(t_event, {"t": t_event, **event})

        solver = CollidingStepper(solver, system.walls, on_event=on_event)
        y = solver.start(0.0, y, dt)
    t, step, frames = 0.0, 0, 0
    started = time.perf_counter()

    def emit(t_frame: float) -> None:
        nonlocal frames
        diag = None
        if settings.diagnostics:
            diag = {"t": t_frame, "step": step, **system.energies(t_frame, y), **solver.stats()}
        for sink in sinks:
            sink.frame(t_frame, step, y, diag)
        frames += 1
        if on_progress is not None:
            on_progress(t_frame)

    def result(status: str, reason: str = "") -> RunResult:
        return RunResult(status, solver.steps, solver.nfev, frames, time.perf_counter() - started, t, reason, y)

    times = frame_times(settings.duration, settings.interval)
    # Overflow and 0/0 are detected explicitly after each step and reported with a name, so
    # numpy's warnings would only repeat it less clearly.
    errstate = np.errstate(all="ignore")
    errstate.__enter__()
    try:
        emit(0.0)
        for target in times[1:]:
            target = float(target)
            while t < target:
                remaining = target - t
                last = remaining <= dt * (1 + _TIME_SLACK)
                h = remaining if last else dt
                y_new = solver.step(t, y, h)
                # A sum is a cheap finiteness screen; confirm element-wise only when it trips.
                if not np.isfinite(y_new.sum()) and not np.isfinite(y_new).all():
                    raise _non_finite(built, settings, t, h, y, y_new, result)
                t = target if last else t + h
                y = y_new
                step += 1
            system.set_state(y, t)
            emit(target)
    except (KeyboardInterrupt, Terminated) as exc:
        system.set_state(y, t)
        exc.result = result("interrupted", f"interrupted at t = {t:.6g} s")
        raise
    finally:
        errstate.__exit__(None, None, None)
    system.set_state(y, t)
    return result("ok")


def _non_finite(built, settings, t, h, y, y_new, result) -> SimulationFailure:
    particle, force = built.system.blame(t, y, y_new)
    name = built.system.particle_names[particle]
    reason = (
        f"the state became non-finite in the step from t = {t:.9g} s to {t + h:.9g} s at particle "
        f"'{name}' (largest force there: {force}); the step h = {h:g} s may exceed the "
        "solver's stability limit: try a smaller dt or another solver"
    )
    failure = SimulationFailure(reason=reason, time=t, details={"particle": name, "force": force})
    failure.result = result("failed", reason)
    return failure
