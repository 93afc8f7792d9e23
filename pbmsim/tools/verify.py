"""``pbmsim replay --verify``: re-run the scene attached to a log with the logged solver settings
and check that every logged frame comes out bit-identical.

What a log says is input, not a promise that pbmsim wrote it: before anything runs, the attached
scene goes through the scene loader with the limits in force (as a scene file does), and every
setting taken from the ``pbmsim.run`` metadata (solver, dt, rtol, atol, duration, output
interval, backend) is checked as the scene file and the command line are checked — a positive,
finite number where the scene takes one, a known solver and backend, and no more frames and
solver steps than the ``frames`` and ``steps`` limits allow. A bad value is one LogError naming
the log and the metadata key (exit 2)."""

from __future__ import annotations

import dataclasses
import hashlib
import struct
from dataclasses import dataclass, field

from pbmsim.errors import LogError, Position
from pbmsim.log.frames import LAYOUT_EVENT, Layouts, bits, component, first_flagged, format_time, format_value, layouts_of, rows
from pbmsim.tools.provenance import platform_notes, version_notes
from pbmsim.log.reader import Log
from pbmsim.log.untrusted import plain, short
from pbmsim.run.loop import Sink

#: The metadata record whose settings a re-run takes (see pbmsim.run.log_sink).
RUN = "pbmsim.run"
#: Settings of logs written before pbmsim recorded them.
_DEFAULTS = {"rtol": "1e-6", "atol": "1e-9", "backend": "numpy"}


@dataclass
class Verification:
    """The outcome of re-running a log's scene: ``compared`` frames matched bit for bit; if
    ``mismatch`` is set, it says how the next frame (or the run) differed."""

    log: Log
    compared: int
    mismatch: str | None = None
    #: Why bits may differ (the platforms, versions, a solver that is not bit-portable).
    notes: list[str] = field(default_factory=list)
    #: (atol, rtol) when the frames matched only within the scene's ``check:`` tolerances.
    tolerance: tuple[float, float] | None = None

    @property
    def ok(self) -> bool:
        return self.mismatch is None


# -- the settings a log asks for ---------------------------------------------------------------------


def _error(log: Log, message: str) -> LogError:
    return LogError.at(Position(plain(log.path)), message)


def _bad(log: Log, key: str, what: str, advice: str = "it cannot be re-run; verify a log written by `pbmsim run`") -> LogError:
    return _error(log, f"the {RUN} metadata '{key}' {what}; {advice}")


def _positive(log: Log, key: str, unit: str) -> float:
    """The metadata value ``key`` as the scene's own ``Positive`` fields take it: finite and > 0."""
    from pydantic import TypeAdapter

    from pbmsim.scene.spec import Positive

    text = log.run.get(key, _DEFAULTS.get(key))
    if text is None:
        raise _bad(log, key, "is missing")
    try:
        return TypeAdapter(Positive).validate_python(float(text))
    except (TypeError, ValueError):  # pydantic's ValidationError is a ValueError
        raise _bad(log, key, f"is '{short(text, 40)}', not a positive finite number{unit}") from None


def _limits_problem(log: Log, duration: float, interval: float, dt: float | None) -> LogError | None:
    """The frames (duration / interval) and fixed solver steps (duration / dt) of the re-run
    against the limits in force; the run lays every frame time out before its first step."""
    from pbmsim.limits import count_text
    from pbmsim.limits import current, how_to_raise

    limits = current()
    frames, steps = duration / interval, (duration / dt if dt is not None else 0.0)
    for key, count, name, what in (("output_interval", frames, "frames", "frames"),
                                   ("dt", steps, "steps", "solver steps")):
        limit = getattr(limits, name)
        if count > limit:
            return _bad(log, key, f"asks for {count_text(round(min(count, 1e300)))} {what} over {duration:g} s",
                        f"the limit is {limit:,}: {how_to_raise(name)}")
    return None


def run_settings(log: Log, *, diagnostics: bool, max_step: float | None):
    """The RunSettings the log's metadata asks for, every value checked (see the module
    docstring); LogError naming the metadata key otherwise."""
    from pbmsim.engine.backends.compiled import BACKENDS, available as compiled_available, import_problem
    from pbmsim.run.loop import RunSettings
    from pbmsim.solvers import SOLVERS, is_adaptive

    meta = log.run
    method = meta.get("solver", "")
    if method not in SOLVERS:
        raise _error(log, f"the log's solver '{short(method, 40)}' is not one this pbmsim knows ({', '.join(SOLVERS)})")
    if is_adaptive(method):
        # Adaptive runs log dt as "adaptive" and their tolerances instead.
        if meta.get("dt") != "adaptive":
            raise _bad(log, "dt", f"is '{short(meta.get('dt'), 40)}', but '{method}' is adaptive (its logs say 'adaptive')")
        dt = None
    else:
        dt = _positive(log, "dt", " of seconds")
    duration = _positive(log, "duration", " of seconds")
    interval = _positive(log, "output_interval", " of seconds")
    rtol, atol = _positive(log, "rtol", ""), _positive(log, "atol", "")
    backend = meta.get("backend", _DEFAULTS["backend"])
    if backend not in BACKENDS:
        raise _bad(log, "backend", f"is '{short(backend, 40)}', not one of {', '.join(BACKENDS)}")
    problem = _limits_problem(log, duration, interval, dt)
    if problem is not None:
        raise problem
    # The backends agree bit for bit, so a compiled log verifies on numpy where numba is absent.
    runs_compiled = backend == "compiled" and compiled_available() and not import_problem()
    return RunSettings(method=method, dt=dt, duration=duration, interval=interval, diagnostics=diagnostics,
                       rtol=rtol, atol=atol, max_step=max_step, backend="compiled" if runs_compiled else "numpy")


# -- comparing frames --------------------------------------------------------------------------------


class RunStopped(Exception):
    """Ends the re-run early: at the first difference, or after the last frame of an
    incomplete log."""


class FrameChecker(Sink):
    """A run sink that compares each re-run frame with the logged one, bit for bit: time, layout
    id, size and every value. The re-run's layout ids are counted from its layout events, in
    order, as the log writes them."""

    def __init__(self, log: Log, layouts: Layouts, stop_after_last: bool, atol: float = 0.0, rtol: float = 0.0):
        self.log = log
        self.logged = layouts
        self.stop_after_last = stop_after_last
        self.compared = 0
        self.layout = 0  # layout events seen in the re-run so far
        self.mismatch: str | None = None
        #: The scene's ``check:`` tolerances: frames whose bits differ may still match within them.
        self.atol, self.rtol = atol, rtol
        #: The first difference in bits when the frames matched within the tolerances only.
        self.bits_differ: str | None = None

    def event(self, t, record):
        if record.get("kind") != LAYOUT_EVENT:
            return
        self.layout += 1
        names = list(record.get("particle_names", []))
        tables = self.logged.tables
        if self.layout >= len(tables):
            # Reported at the next frame, which the log (if it has one) then has in another layout.
            return
        logged = tables[self.layout].names
        if names != logged:
            if len(names) != len(logged):
                what = f"{len(names)} particles, the log's {len(logged)}"
            else:
                row = next(i for i, (a, b) in enumerate(zip(names, logged)) if a != b)
                what = f"row {row} is '{plain(names[row])}', in the log '{plain(logged[row])}'"
            self.mismatch = f"the re-run's layout {self.layout} at t = {format_time(t)} s has other particles than the log's: {what}"
            raise RunStopped

    def frame(self, t, step, y, diagnostics, layout):
        k = self.compared
        if k >= len(self.log.frames):
            self.mismatch = f"the re-run writes a frame at t = {format_time(t)} s after the log's last frame"
            raise RunStopped
        logged = self.log.frames[k]
        self.mismatch = self._placement(k, t, logged, layout)
        if self.mismatch is not None:
            raise RunStopped
        half = y.size // 2
        dim = self.logged.dim
        x, v = y[:half].reshape(-1, dim), y[half:].reshape(-1, dim)
        lx, lv = rows(logged, self.logged)
        if x.shape != lx.shape or v.shape != lv.shape:
            self.mismatch = (
                f"frame {k} at t = {format_time(t)} s: the re-run has {x.shape[0]} particles, "
                f"the log {lx.shape[0]}"
            )
            raise RunStopped
        hit = first_flagged(bits(x) != bits(lx), bits(v) != bits(lv))
        if hit is not None:
            row, q, c = hit
            rerun, mine = (x, lx) if q == "x" else (v, lv)
            what = (
                f"frame {k} at t = {format_time(t)} s differs: particle '{plain(self.logged.of(logged).names[row])}', "
                f"{component(q, c)}: logged {format_value(mine[row, c])}, re-run {format_value(rerun[row, c])}"
            )
            if not (self.atol or self.rtol) or not (self._within(x, lx) and self._within(v, lv)):
                self.mismatch = what
                raise RunStopped
            self.bits_differ = self.bits_differ or what
        self.compared += 1
        if self.stop_after_last and self.compared == len(self.log.frames):
            raise RunStopped

    def _placement(self, k: int, t: float, logged, layout: int | None) -> str | None:
        """How frame ``k`` of the re-run stands elsewhere than the logged one (time, layout)."""
        if struct.pack("<d", t) != struct.pack("<d", logged.t):
            return f"frame {k}: the re-run writes it at t = {t!r} s, the log at t = {logged.t!r} s"
        if layout is not None and layout != self.layout:
            return f"frame {k} at t = {format_time(t)} s: the re-run says layout {layout} after announcing {self.layout} layouts"
        if self.layout != logged.layout:
            return (f"frame {k} at t = {format_time(t)} s: the re-run writes it in layout {self.layout}, "
                    f"the log in layout {logged.layout}")
        return None

    def _within(self, rerun, logged) -> bool:
        """|re-run − logged| ≤ atol + rtol·|logged| everywhere (NaN only where both are NaN)."""
        import numpy as np

        both_nan = np.isnan(rerun) & np.isnan(logged)
        close = np.abs(rerun - logged) <= self.atol + self.rtol * np.abs(logged)
        return bool(np.all(close | both_nan))


# -- the re-run --------------------------------------------------------------------------------------


def verify(log: Log) -> Verification:
    """Re-run the scene attached to ``log`` with the logged solver, dt and duration and compare
    every state frame bit for bit (so NaN payloads and -0.0 count). A truncated, interrupted or
    failed log is verified over the frames it has. Raises LogError if the log cannot be re-run
    (unknown solver, settings that are damaged or past the limits) and SceneError if the attached
    scene does not load or build; both before anything runs."""
    from pbmsim.model.build import build
    from pbmsim.errors import SimulationFailure
    from pbmsim.run.pipeline import execute
    from pbmsim.scene.scene_file import parse_scene

    layouts = layouts_of(log)
    if hashlib.sha256(log.scene_bytes).hexdigest() != log.run.get("scene_sha256", ""):
        raise _error(log, f"the attached scene does not match the SHA-256 in {RUN}; the log is corrupt")
    # Checked before the scene is even read: settings that would hang or exhaust memory.
    settings = run_settings(log, diagnostics=True, max_step=None)
    scene = parse_scene(log.scene_bytes, f"{short(log.scene_name, 80)} (attached to {plain(log.path)})")
    built = build(scene)
    result = Verification(log, 0)
    if built.system.particle_names != layouts.initial.names:
        result.mismatch = "the attached scene builds other particles than the log records"
        return result
    settings = dataclasses.replace(settings, diagnostics=scene.spec.output.diagnostics, max_step=scene.spec.solver.max_step)
    incomplete = log.status != "ok"
    if incomplete and not log.frames:
        return result  # nothing was logged, so nothing can differ
    check = scene.spec.check
    checker = FrameChecker(log, layouts, stop_after_last=incomplete, atol=check.atol, rtol=check.rtol)
    ended = ""
    try:
        execute(built, settings, sinks=[checker])
    except RunStopped:
        pass
    except SimulationFailure as failure:
        ended = f"the re-run failed: {failure.reason}"
    result.compared = checker.compared
    result.mismatch = checker.mismatch
    result.tolerance = (check.atol, check.rtol) if checker.bits_differ else None
    result.notes = version_notes(log.run)
    if checker.bits_differ:
        result.notes.insert(0, f"the bits differ ({checker.bits_differ}) within the scene's check tolerance")
    if checker.mismatch is not None or checker.bits_differ is not None:
        result.notes += platform_notes(log.run)
    if result.mismatch is None and checker.compared < len(log.frames):
        result.mismatch = (
            f"the re-run ended after {checker.compared} frames, the log has {len(log.frames)}"
            + (f"; {plain(ended)}" if ended else "")
        )
    return result


def format_verification(v: Verification) -> str:
    """``verified N frames bit-identical`` (with a note for an incomplete log), or the first
    difference."""
    from pbmsim.tools.replay import status_text

    lines = []
    if v.ok:
        how = "bit-identical" if v.tolerance is None else f"within atol = {v.tolerance[0]:g}, rtol = {v.tolerance[1]:g}"
        line = f"verified {v.compared} frame{'s' if v.compared != 1 else ''} {how}"
        incomplete = {"failed": "the run failed", "interrupted": "the run was interrupted"}
        if v.log.truncated:
            line += f" (the log is {status_text(v.log)}; checked the frames it has)"
        elif v.log.status != "ok":
            line += f" ({incomplete.get(v.log.status, short(v.log.status, 40))}; checked the frames it has)"
        lines.append(line)
    else:
        lines.append(f"{plain(v.log.path)}: verification failed after {v.compared} identical frames: {v.mismatch}")
    lines.extend(f"note: {n}" for n in v.notes)
    return "\n".join(lines) + "\n"
