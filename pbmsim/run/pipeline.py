"""The one way through for a run, used by ``pbmsim run``, ``pbmsim.simulate``, ``pbmsim sweep``,
``pbmsim check`` and ``pbmsim replay --verify``:

    settings(built, Overrides(...)) → RunSettings and the warnings a user should see, after every
                                      check an override needs (steps, frames, dt of an adaptive
                                      method) — the same checks whoever asks
    execute(built, settings, ...)   → the run into its sinks and, when given a LogWriter, its log
                                      (finished however the run ends), under the scene's limits

A built scene comes from ``pbmsim.scene.scene_file`` and ``pbmsim.model.build``; nothing here
re-derives what they checked.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from typing import Callable

from pbmsim.model.build import Model
from pbmsim.engine.time_grid import frames_problem, steps_problem
from pbmsim.errors import CommandError, Position
from pbmsim.limits import using
from pbmsim.log.writer import LogWriter
from pbmsim.run.loop import RunResult, RunSettings, run

#: How the overrides are named in messages: options of the command line, or keywords of the API.
OPTIONS = {"dt": "--dt", "duration": "--duration", "rtol": "--rtol", "atol": "--atol", "threads": "--threads"}
KEYWORDS = {"dt": "dt", "duration": "duration", "rtol": "rtol", "atol": "atol", "threads": "threads"}


@dataclass(frozen=True)
class Overrides:
    """What a user asks for instead of the scene's own ``solver`` and ``duration`` entries (None:
    the scene's): method, dt [s], duration [s], rtol, atol, backend; and the compiled backend's
    threads (None: as ``pbmsim.engine.backends.compiled.resolve_threads`` decides)."""

    method: str | None = None
    dt: float | None = None
    duration: float | None = None
    rtol: float | None = None
    atol: float | None = None
    backend: str | None = None
    threads: int | None = None


def settings(built: Model, overrides: Overrides = Overrides(), *, names: dict[str, str] = OPTIONS,
             advice: bool = False) -> tuple[RunSettings, list[str]]:
    """The run's settings and its warnings (a backend that cannot run, threads for a run not
    compiled; with ``advice``, a fixed step past the stability limit). CommandError, at
    ``names``, for a dt given to an adaptive method, threads below 1, or overrides past the
    ``steps`` or ``frames`` limits."""
    o = overrides
    if o.threads is not None and not (isinstance(o.threads, int) and o.threads >= 1):
        raise CommandError.at(Position(names["threads"]), f"must be a whole number >= 1; got {o.threads!r}")
    chosen = RunSettings.from_scene(built, method=o.method, dt=o.dt, duration=o.duration, rtol=o.rtol, atol=o.atol,
                                    backend=o.backend)
    if o.threads is not None:
        chosen = replace(chosen, threads=o.threads)
    _check_steps(built, chosen, o, names)
    if chosen.adaptive and o.dt is not None:
        instead = f"give {names['rtol']}/{names['atol']} instead of {names['dt']}"
        raise CommandError.at(Position(names["dt"]), f"'{chosen.method}' is adaptive: {instead}")
    too_many = frames_problem(chosen.duration, chosen.interval, built.scene.limits) if o.duration is not None else None
    if too_many:
        raise CommandError.at(Position(names["duration"]), too_many)
    warnings = [chosen.backend_note] if chosen.backend_note else []
    if o.threads is not None and chosen.backend != "compiled":
        warnings.append(f"{names['threads']} applies to the compiled backend only; this run is on {chosen.backend}")
    if advice and not chosen.adaptive:
        from pbmsim.engine.stability import stability_advice, step_taken

        # The step the run takes: frames or events closer than solver.dt shorten it.
        warning = stability_advice(built.system, chosen.method, step_taken(chosen, built.timeline),
                                   requested=chosen.dt)
        warnings += [warning] if warning else []
    return chosen, warnings


def _check_steps(built: Model, chosen: RunSettings, o: Overrides, names: dict[str, str]) -> None:
    """CommandError, at the override's name, when an overridden dt or duration makes a fixed-step
    run longer than the limit ``steps`` (the scene's own were checked when it was built)."""
    spec = built.scene.spec
    where = (names["dt"] if o.dt is not None and o.dt != spec.solver.dt else
             names["duration"] if o.duration is not None and o.duration != spec.duration else None)
    if chosen.adaptive or where is None:
        return
    problem = steps_problem(chosen.duration, chosen.dt, chosen.interval, built.scene.limits,
                            events=len(spec.events or ()), what=where)
    if problem:
        raise CommandError.at(Position(where), problem)


def flush_seconds() -> float:
    """Seconds of wall time between flushes of a log: ``PBMSIM_FLUSH_SECONDS`` (default 2), or
    none (inf) under ``SOURCE_DATE_EPOCH``: flushing by wall time bounds what a kill loses but
    makes chunk boundaries depend on timing, and reproducible output must not."""
    if "SOURCE_DATE_EPOCH" in os.environ:
        return math.inf
    text = os.environ.get("PBMSIM_FLUSH_SECONDS", "2.0")
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not value >= 0.0:
        raise CommandError.at(Position("PBMSIM_FLUSH_SECONDS"), f"must be a number of seconds >= 0; got '{text}'")
    return value


def execute(built: Model, chosen: RunSettings, *, sinks=(), log: LogWriter | None = None,
            command: list[str] | None = None, viz: bool | None = None, viz_every: int = 1,
            on_progress: Callable[[float], None] | None = None) -> RunResult:
    """Run ``built`` under ``chosen`` into ``sinks`` and, with ``log``, into that log (started
    here, finished however the run ends: see :func:`pbmsim.run.log_sink.record_run`), under the
    scene's limits. SimulationFailure, KeyboardInterrupt and Terminated propagate with the
    result so far in ``.result``."""
    with using(built.scene.limits):  # the adaptive solvers' step guard reads them
        if log is None:
            return run(built, chosen, sinks=list(sinks), on_progress=on_progress)
        from pbmsim.run.log_sink import record_run

        return record_run(built, chosen, log, command=command or ["pbmsim"], on_progress=on_progress, viz=viz,
                          viz_every=viz_every, sinks=list(sinks))[0]
