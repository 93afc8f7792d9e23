"""The run loop: step a built scene with a solver and hand every output frame to sinks.

Frames are written at exact output times whatever the solver's step. A fixed-step solver steps
on the grid t0 + k·dt (t0 the start or the last event): a frame within round-off of a grid time
is written there, so frames every multiple of dt never change the steps; a frame between grid
times gets a shortened step that lands on it, and the grid starts again there. Frame k is at
k·interval (computed by multiplication, so no drift accumulates), and a final frame is at
``duration``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from pbmsim.model.build import Model
from pbmsim.errors import SimulationFailure, Terminated
from pbmsim.solvers import NOT_BIT_PORTABLE, make_solver
from pbmsim.engine.time_grid import TIME_SLACK, frame_times
from pbmsim.solvers.base import grid_step, non_finite



@dataclass(frozen=True)
class RunSettings:
    """The solver settings of one run: the scene's, with command-line overrides applied."""

    method: str
    dt: float | None  # [s]; None for adaptive methods
    duration: float  # [s]
    interval: float  # [s] between frames
    diagnostics: bool = True
    rtol: float = 1e-6
    atol: float = 1e-9
    max_step: float | None = None
    #: "numpy" or "compiled": the backend that runs (``auto`` resolved, see pbmsim.engine.backends.compiled).
    backend: str = "numpy"
    #: Why the requested backend is not the one that runs ("" when it is), for a warning.
    backend_note: str = ""
    #: Threads of the compiled backend (None: all cores for a large scene, one for a small one;
    #: see pbmsim.engine.backends.compiled.resolve_threads). The bits do not depend on it.
    threads: int | None = None

    @classmethod
    def from_scene(cls, built: Model, *, method=None, dt=None, duration=None, rtol=None, atol=None,
                   backend=None) -> "RunSettings":
        """The scene's settings with these overrides, unchecked (``pbmsim.run.pipeline.settings``
        checks overrides against the limits)."""
        from pbmsim.engine.backends.compiled import resolve_backend
        from pbmsim.solvers import is_adaptive

        spec = built.scene.spec
        method = method or spec.solver.method
        if is_adaptive(method):
            dt = None
        elif dt is None:
            # A fixed-step override of an adaptive scene keeps the frame interval as its step.
            dt = spec.solver.dt if spec.solver.dt is not None else spec.output.interval
        duration = duration if duration is not None else spec.duration
        steps = duration / (dt if dt is not None else spec.output.interval)
        choice = resolve_backend(backend or spec.solver.backend, particles=built.system.n_particles,
                                 springs=built.spring_count, steps=steps)
        return cls(
            method=method,
            dt=dt,
            duration=duration,
            interval=spec.output.interval,
            diagnostics=spec.output.diagnostics,
            rtol=rtol if rtol is not None else spec.solver.rtol,
            atol=atol if atol is not None else spec.solver.atol,
            max_step=spec.solver.max_step,
            backend=choice.name,
            backend_note=choice.note,
        )

    @property
    def adaptive(self) -> bool:
        return self.dt is None

    @property
    def portable(self) -> str:
        """``yes`` when the run's bits are the same on every x86-64 CPU, else ``no: why``."""
        reason = NOT_BIT_PORTABLE.get(self.method)
        return f"no: {reason}" if reason else "yes"


class Sink:
    """Where a run's output goes (the MCAP log, an in-memory recorder, a checker): subclass it and
    override what you need; the run calls every method of every sink.

    * ``system(t, system)`` — the system the run steps from ``t`` [s] on: at the start, and after
      every timeline event that rebuilds it (its springs, walls and mouse springs are the
      topology a drawing follows). Read it; do not change it.
    * ``event(t, record)`` — a timeline event, collision, contact or layout change (a dict).
    * ``frame(t, step, y, diagnostics, layout)`` — an output frame: the flat state ``y`` [m, m/s],
      the diagnostics dict (or None) and the id of the particle table its rows follow."""

    def system(self, t: float, system) -> None:
        pass

    def event(self, t: float, record: dict) -> None:
        pass

    def frame(self, t: float, step: int, y: np.ndarray, diagnostics: dict | None, layout: int) -> None:
        pass


@dataclass
class Recorder(Sink):
    """Keeps every frame in memory (tests, the Python API)."""

    times: list[float] = field(default_factory=list)
    states: list[np.ndarray] = field(default_factory=list)
    diagnostics: list[dict] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)
    #: The particle names of the latest layout, when a create changed them.
    names: list[str] = field(default_factory=list)

    def event(self, t, event):
        self.events.append({"t": t, **event})
        if event.get("kind") == "layout":
            self.names = list(event["particle_names"])

    def frame(self, t, step, y, diagnostics, layout):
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
    #: The solver's statistics (steps, nfev, and per method: njev, linear solves, rejected …).
    stats: dict = field(default_factory=dict)


class _Integration:
    """The system and its solver (wrapped for walls), rebuilt whenever the timeline changes the
    world; solver statistics add up across rebuilds."""

    def __init__(self, built: Model, settings: RunSettings, sinks):
        self.built = built
        self.settings = settings
        self.sinks = list(sinks)
        self.totals = {"steps": 0, "nfev": 0, "collisions": 0}
        self.work_mouse = 0.0  # [J] done by mouse springs on the particles so far
        self.layout = 0  # index of the particle table in use; a create starts a new one
        # The run's own system and world: a run changes nothing of ``built``, so every run of it
        # starts alike (resting contacts, the timeline's changes and the backend are the run's).
        self.system = built.system.for_run()
        self.world = None if built.timeline is None else built.timeline.world.for_run()
        self.solver = None
        self.y = self.system.get_state()
        self._new_solver()
        for sink in self.sinks:
            sink.system(0.0, self.system)

    def event(self, t: float, record: dict) -> None:
        for sink in self.sinks:
            sink.event(t, {"t": t, **record})

    def _new_solver(self) -> None:
        if self.solver is not None:
            for key in self.totals:
                self.totals[key] += self.solver.stats().get(key, 0)
        s = self.settings
        if s.backend == "compiled" or self.system.compiled is not None:
            from pbmsim.engine.backends.compiled import attach

            attach(self.system, s.backend, threads=s.threads)
        # Interpolants of every internal step only where walls look between steps for crossings:
        # DOP853's costs 3 evaluations a step; elsewhere only a step a frame lands inside needs one.
        solver = make_solver(s.method, self.system, rtol=s.rtol, atol=s.atol, max_step=s.max_step, t_bound=s.duration,
                             keep_dense=self.system.walls is not None)
        if self.system.walls is not None:
            from pbmsim.engine.adaptive_collisions import AdaptiveCollidingStepper
            from pbmsim.engine.collisions import CollidingStepper

            stepper = AdaptiveCollidingStepper if s.adaptive else CollidingStepper
            solver = stepper(solver, self.system.walls, on_event=self.event, dt=s.dt)
            self.y = solver.start(self.system.time, self.y)
        elif s.adaptive:
            # The ends t + h of the steps from frame to frame (_Loop.step_to): where frames land
            # inside one internal step, the solver interpolates them all in one call.
            frames = frame_times(s.duration, s.interval)
            solver.landings = frames[:-1] + (frames[1:] - frames[:-1])
        self.solver = solver
        #: What of a step's result the finiteness screen reads (a declared part of every solver).
        self.screened = solver.screened
        self.mouse = next((f for f in self.system.forces if f.kind == "mouse"), None)
        #: The solver's many-steps-in-one-call method, when this run can use it (fixed step, no
        #: mouse spring whose work is summed step by step); it may still decline (None).
        usable = s.dt is not None and self.mouse is None
        self.advance = solver.advance if usable else None

    @property
    def steps(self) -> int:
        return self.totals["steps"] + self.solver.steps

    @property
    def nfev(self) -> int:
        return self.totals["nfev"] + self.solver.nfev

    def stats(self) -> dict:
        stats = {**self.solver.stats(), "steps": self.steps, "nfev": self.nfev}
        if "collisions" in stats:
            stats["collisions"] += self.totals["collisions"]
        if self.mouse is not None or self.work_mouse:
            stats["work_mouse"] = self.work_mouse
        return stats

    def step(self, t: float, h: float) -> np.ndarray:
        y_new = self.solver.step(t, self.y, h)
        if self.mouse is not None:  # trapezoidal work of the mouse springs over the step
            power = lambda y, s: self.mouse.power(s, *self.system.split(y))  # noqa: E731
            self.work_mouse += 0.5 * h * (power(self.y, t) + power(y_new, t + h))
        return y_new

    def apply_events(self, t: float) -> None:
        """Apply the timeline's changes due at ``t`` and rebuild the system and solver."""
        x, v = (a.copy() for a in self.system.split(self.y))
        previous = self.system
        records, self.system = self.built.timeline.apply_due(t, self.world, previous, x, v)
        for record in records:
            self.event(t, record)
        self.y = self.system.get_state()
        for sink in self.sinks:
            sink.system(t, self.system)
        if self.system.n_particles != previous.n_particles:
            self.layout += 1
            self.event(t, self._layout_record())
        self._new_solver()

    def _layout_record(self) -> dict:
        """The particle table from now on (layouts only append rows), for replay and diff."""
        world = self.world
        groups = {name: {"start": g.start, "shape": list(g.shape)} for name, g in world.names.groups.items()}
        return {
            "kind": "layout",
            "layout": self.layout,
            "particle_names": list(self.system.particle_names),
            "groups": groups,
            "fixed": [int(i) for i in np.flatnonzero(self.system.particle_fixed)],
        }


def run(
    built: Model,
    settings: RunSettings,
    *,
    sinks: list[Sink] = (),
    on_progress: Callable[[float], None] | None = None,
) -> RunResult:
    """Integrate ``built`` under ``settings``; raise SimulationFailure on a non-finite state.

    The run lands exactly on every frame time and every timeline event time. KeyboardInterrupt
    and Terminated propagate after the result so far is recorded in ``exc.result`` (the caller
    finalizes its log)."""
    loop = _Loop(_Integration(built, settings, sinks), settings, sinks, on_progress)
    frames_at = frame_times(settings.duration, settings.interval)
    event_times = [e for e in (built.timeline.times if built.timeline else []) if e <= settings.duration]
    targets = sorted({float(f) for f in frames_at} | set(event_times))
    is_frame, is_event = {float(f) for f in frames_at}, set(event_times)
    # Overflow and 0/0 are detected explicitly after each step and reported with a name, so
    # numpy's warnings would only repeat it less clearly.
    with np.errstate(all="ignore"):
        try:
            for target in targets:
                loop.step_to(target)
                if target in is_event:
                    loop.integration.apply_events(target)
                    loop.t0, loop.k = target, 0  # the grid starts again at an event
                if target in is_frame:
                    loop.emit(target)
        except (KeyboardInterrupt, Terminated) as exc:
            loop.integration.system.set_state(loop.integration.y, loop.t)
            exc.result = loop.result("interrupted", f"interrupted at t = {loop.t:.6g} s")
            raise
    loop.integration.system.set_state(loop.integration.y, loop.t)
    return loop.result("ok")


class _Loop:
    """Where a run is: time ``t`` [s], steps taken, frames emitted, and the fixed-step grid
    t0 + k·dt it steps on (``solvers.base.grid_step``)."""

    def __init__(self, integration: "_Integration", settings: RunSettings, sinks, on_progress):
        self.integration, self.settings, self.sinks, self.on_progress = integration, settings, sinks, on_progress
        self.t, self.step, self.frames = 0.0, 0, 0
        self.t0, self.k = 0.0, 0
        self.started = time.perf_counter()

    def result(self, status: str, reason: str = "") -> RunResult:
        run_ = self.integration
        return RunResult(status, run_.steps, run_.nfev, self.frames, time.perf_counter() - self.started, self.t,
                         reason, run_.y, run_.stats())

    def emit(self, t_frame: float) -> None:
        run_ = self.integration
        diag = None
        if self.settings.diagnostics:
            diag = {"t": t_frame, "step": self.step, **run_.system.energies(t_frame, run_.y), **run_.stats()}
        for sink in self.sinks:
            sink.frame(t_frame, self.step, run_.y, diag, run_.layout)
        self.frames += 1
        if self.on_progress is not None:
            self.on_progress(t_frame)

    def step_to(self, target: float) -> None:
        """Take the steps to ``target`` [s] and land there (the state set on the system)."""
        run_, dt = self.integration, self.settings.dt
        if run_.advance is not None and self.t < target:
            # The solver may take all the steps to the target in one call (symplectic Euler;
            # interrupted, the run then reports the state before the call).
            self._advance(target)
        while (nxt := _next_step(self.t, self.t0, self.k, dt, target)) is not None:
            t, h, self.t0, self.k = nxt
            self.t = t
            try:
                y_new = run_.step(t, h)
            except SimulationFailure as failure:  # e.g. CG or scipy failed inside the step
                failure.result = self.result("failed", failure.reason)
                raise
            if non_finite(y_new, run_.screened(y_new)):
                raise _non_finite(run_.system, self.settings, t, h, run_.y, y_new, self.result)
            self.t = target if dt is None else self.t0 + self.k * dt
            run_.y = y_new
            self.step += 1
        self.t = target
        run_.system.set_state(run_.y, self.t)

    def _advance(self, target: float) -> None:
        run_, dt = self.integration, self.settings.dt
        try:
            taken = run_.advance(self.t0, self.k, run_.y, dt, target, TIME_SLACK)
        except SimulationFailure as failure:
            failure.result = self.result("failed", failure.reason)
            raise
        if taken is not None:
            run_.y, self.t0, self.k, count, bad = taken
            self.t, self.step = self.t0 + self.k * dt, self.step + count
            if bad is not None:
                raise _non_finite(run_.system, self.settings, *grid_step(self.t0, self.k, dt, target, TIME_SLACK)[:2],
                                  run_.y, bad, self.result)


def _next_step(t: float, t0: float, k: int, dt: float | None, target: float):
    """(t, h, t0, k) of the next step to ``target`` [s], or None when it is reached: adaptive
    methods choose their own steps and land on the target in one call; fixed steps follow the
    grid (``grid_step``)."""
    if dt is None:
        return (t, target - t, t0, k) if t < target else None
    return grid_step(t0, k, dt, target, TIME_SLACK)


def _non_finite(system, settings, t, h, y, y_new, result) -> SimulationFailure:
    particle, force = system.blame(t, y, y_new)
    name = system.particle_names[particle]
    reason = (
        f"the state became non-finite in the step from t = {t:.9g} s to {t + h:.9g} s at particle "
        f"'{name}' (largest force there: {force}); the step h = {h:g} s may exceed the "
        "solver's stability limit: try a smaller dt or another solver"
    )
    failure = SimulationFailure(reason=reason, time=t, details={"particle": name, "force": force})
    failure.result = result("failed", reason)
    return failure
