"""What ``pbmsim replay`` shows of a log: a summary, the state at frame times, one particle's
trajectory (as a table, CSV or JSON), and :func:`verify`, which re-runs the attached scene and
checks that every logged frame comes out bit-identical.

A log whose scene creates particles mid-run has several particle layouts (see
:mod:`pbmsim.log.frames`): each frame shows the particles of its own layout, and a trajectory
covers the frames in which the particle exists."""

from __future__ import annotations

import csv
import hashlib
import io
import math
import struct
from dataclasses import dataclass, field

from pbmsim.errors import CommandError, Position
from pbmsim.log.frames import (
    LAYOUT_EVENT,
    Layouts,
    Particles,
    bits,
    component,
    find_time,
    first_flagged,
    format_time,
    format_value,
    json_value,
    layouts_of,
    nearest_times,
    pretty_json,
    rows,
    same_time,
    time_range,
)
from pbmsim.log.provenance import platform_notes, version_notes
from pbmsim.log.reader import Log, StateFrame

def truncation_note(log: Log) -> str | None:
    """``<path>: truncated after t = … s; …`` for a log of a killed run, else None."""
    if not log.truncated:
        return None
    return f"{log.path}: {_truncated(log)} ({_why_cut(log)}); showing the frames it has"


def _why_cut(log: Log) -> str:
    """Why a log has no end: a ``.partial`` file is one that `pbmsim run` never finished."""
    if log.path.name.endswith(".partial"):
        return ("an unfinished log: the .partial file of a run that was killed or is still running; "
                "a finished run renames it")
    return "the run was killed or the file was cut"


def _truncated(log: Log) -> str:
    if log.truncated_after is None:
        return "truncated before its first frame"
    return f"truncated after t = {format_time(log.truncated_after)} s"


def status_text(log: Log) -> str:
    """``ok``, ``failed: reason``, ``interrupted: reason``, or ``truncated after t = … s``."""
    if log.status == "truncated":
        return _truncated(log)
    reason = (log.run_end or {}).get("reason", "")
    return f"{log.status}: {reason}" if reason else log.status


def summary(log: Log) -> list[tuple[str, str]]:
    """(label, value) lines describing a log: scene, versions, solver, frames, particles (at the
    end, and how many were created), status."""
    run = log.run
    layouts = layouts_of(log)
    particles = layouts.at_end
    times = [f.t for f in log.frames]
    fixed = f", {len(particles.fixed)} nailed" if particles.fixed else ""
    at_end = " at the end" if layouts.end else ""
    lines = [
        ("log", str(log.path)),
        ("scene", f"{run.get('scene_name', '?')} ({log.scene_name})"),
        ("scene sha256", run.get("scene_sha256", "?")),
        ("pbmsim", f"{run.get('pbmsim', '?')} (numpy {run.get('numpy', '?')}, python {run.get('python', '?')})"),
        ("solver", f"{run.get('solver', '?')}, dt = {run.get('dt', '?')} s, {run.get('backend', 'numpy')} backend"),
        ("output", f"every {run.get('output_interval', '?')} s for {run.get('duration', '?')} s"),
        ("frames", f"{len(times)} ({time_range(times)})"),
        ("particles", f"{particles.count} in {particles.dim}-D{at_end}{fixed}"),
    ]
    if layouts.end:
        lines.append(("created", _created(layouts)))
    if particles.groups:
        lines.append(("groups", ", ".join(_group(name, g) for name, g in particles.groups.items())))
    status = status_text(log)
    if log.truncated:
        status += f" (the file ends early: {_why_cut(log)})"
    lines.append(("status", status))
    if log.run_end is not None:
        end = log.run_end
        lines.append(("steps", f"{end.get('steps', '?')} ({end.get('nfev', '?')} derivative evaluations)"))
        lines.append(("wall time", f"{end.get('wall_seconds', '?')} s"))
    return lines


def _created(layouts: Layouts) -> str:
    """``3 particles in 2 layouts (at t = 0.5, 1 s), 4 at the start``."""
    created = layouts.at_end.count - layouts.initial.count
    k = layouts.end
    when = [format_time(t.since) for t in layouts.tables[1 : k + 1]]
    shown = ", ".join(when[:8]) + (", …" if len(when) > 8 else "")
    return (
        f"{created} particle{'s' if created != 1 else ''} in {k} layout{'s' if k != 1 else ''} "
        f"(at t = {shown} s), {layouts.initial.count} at the start"
    )


def _group(name: str, group: dict) -> str:
    shape = group.get("shape") or []
    return f"{name} {'×'.join(str(s) for s in shape)}" if shape else name


def format_summary(log: Log) -> str:
    lines = summary(log)
    width = max(len(label) for label, _ in lines)
    return "".join(f"{label:<{width}}  {value}\n" for label, value in lines)


# -- choosing frames and particles -----------------------------------------------------------------


def frames_at(log: Log, times: list[float]) -> list[StateFrame]:
    """The frames at the given times [s]; CommandError (at --at) for a time that is not a frame
    time, naming the nearest frame times."""
    frame_times = [f.t for f in log.frames]
    chosen = []
    for t in times:
        if not math.isfinite(t):
            raise CommandError.at(Position("--at"), f"--at must be a finite time [s]; got {t}")
        k = find_time(frame_times, t)
        if k is None:
            raise CommandError.at(Position("--at"), _no_frame_at(log, frame_times, t))
        chosen.append(log.frames[k])
    return chosen


def _no_frame_at(log: Log, frame_times: list[float], t: float) -> str:
    if not frame_times:
        return f"no frame at t = {format_time(t)} s: {log.path} has no frames"
    near = " and ".join(format_time(n) for n in nearest_times(frame_times, t))
    message = f"no frame at t = {format_time(t)} s; the nearest frame times are {near} s"
    if len(nearest_times(frame_times, t)) == 1:
        message = f"no frame at t = {format_time(t)} s; the nearest frame time is {near} s"
    if log.truncated and t > frame_times[-1]:
        message += f" (the log is truncated after t = {format_time(frame_times[-1])} s)"
    return message


def particle_row(particles: Particles | Layouts, name: str) -> int:
    """The row of particle ``name`` (the same in every layout that has it); CommandError (at
    --particle) with a did-you-mean if no layout has it."""
    from pbmsim.scene.messages import did_you_mean

    table = particles.last if isinstance(particles, Layouts) else particles
    row = table.index(name)
    if row is None:
        listing = ", ".join(table.names[:12]) + (", …" if table.count > 12 else "")
        raise CommandError.at(
            Position("--particle"),
            f"no particle '{name}' in the log{did_you_mean(name, table.names)}; it has: {listing}",
        )
    return row


def _exists_from(layouts: Layouts, name: str) -> str:
    """``it exists from t = 0.5 s (created at t = 0.4 s)``, or when it is in no frame, when it
    is created."""
    created = layouts.layout_of(name).since
    seen = layouts.first_seen.get(name)
    if seen is None:
        return f"it is created at t = {format_time(created)} s, after the log's last frame"
    text = f"it exists from t = {format_time(seen)} s"
    if created is not None and not same_time(created, seen):
        text += f" (created at t = {format_time(created)} s)"
    return text


# -- tables ------------------------------------------------------------------------------------------


def _columns(dim: int) -> list[str]:
    return [f"x[{k}]" for k in range(dim)] + [f"v[{k}]" for k in range(dim)]


def state_at(log: Log, frames: list[StateFrame], fmt: str) -> str:
    """The position [m] and velocity [m/s] of every particle present at each of ``frames``."""
    layouts = layouts_of(log)
    blocks = []
    for frame in frames:
        x, v = rows(frame, layouts)
        blocks.append((frame, [(name, x[i], v[i]) for i, name in enumerate(layouts.names_at(frame))]))
    if fmt == "json":
        return pretty_json(
            {
                "frames": [
                    {
                        "t": frame.t,
                        "step": frame.step,
                        "layout": frame.layout,
                        "particles": [_json_row({"name": n}, x, v) for n, x, v in body],
                    }
                    for frame, body in blocks
                ]
            }
        )
    header = ["particle", *_columns(layouts.dim)]
    if fmt == "csv":
        return _csv(["t", *header], [[format_value(f.t), n, *_values(x, v)] for f, body in blocks for n, x, v in body])
    return "\n".join(
        f"t = {format_time(f.t)} s ({_frame_label(f, len(body))})\n" + _table(header, [[n, *_values(x, v)] for n, x, v in body])
        for f, body in blocks
    )


def _frame_label(frame: StateFrame, count: int) -> str:
    """``step 52``, or for a frame of a later layout ``step 52, layout 1: 7 particles``."""
    if frame.layout == 0:
        return f"step {frame.step}"
    return f"step {frame.step}, layout {frame.layout}: {count} particle{'s' if count != 1 else ''}"


def trajectory(log: Log, frames: list[StateFrame], name: str, fmt: str, *, at: bool | None = None) -> str:
    """One particle's position [m] and velocity [m/s] at each of ``frames`` in which it exists.
    With ``at`` (the frames were asked for by --at; by default, whenever ``frames`` is not the
    log's own list of frames), a frame without the particle is a CommandError that says from
    when it exists; otherwise such frames are left out."""
    if at is None:
        at = frames is not log.frames
    layouts = layouts_of(log)
    row = particle_row(layouts, name)
    present = [f for f in frames if row < layouts.of(f).count]
    if at and len(present) < len(frames):
        missing = next(f for f in frames if row >= layouts.of(f).count)
        raise CommandError.at(
            Position("--at"),
            f"particle '{name}' does not exist at t = {format_time(missing.t)} s; {_exists_from(layouts, name)}",
        )
    if not present:
        raise CommandError.at(Position("--particle"), f"particle '{name}' is in none of the frames; {_exists_from(layouts, name)}")
    samples = [(f, *(a[row] for a in rows(f, layouts))) for f in present]
    if fmt == "json":
        return pretty_json({"particle": name, "frames": [_json_row({"t": f.t, "step": f.step}, x, v) for f, x, v in samples]})
    header = ["t", *_columns(layouts.dim)]
    body = [[format_value(f.t), *_values(x, v)] for f, x, v in samples]
    if fmt == "csv":
        return _csv(header, body)
    count = f"{len(samples)} frame{'s' if len(samples) != 1 else ''}"
    since = ""
    if len(present) < len(frames):
        since = f" (it exists from t = {format_time(present[0].t)} s)"
    return f"particle '{name}', {count}{since}\n" + _table(header, body)


def _values(x, v) -> list[str]:
    return [format_value(c) for c in (*x, *v)]


def _json_row(head: dict, x, v) -> dict:
    return {**head, "x": [json_value(c) for c in x], "v": [json_value(c) for c in v]}


def _csv(header: list[str], body: list[list[str]]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(body)
    return out.getvalue()


def _table(header: list[str], body: list[list[str]]) -> str:
    """Columns aligned: the first left, numbers right (so decimal points of similar values line up)."""
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]

    def line(cells: list[str]) -> str:
        first, *rest = cells
        return "  ".join([first.ljust(widths[0]), *(c.rjust(w) for c, w in zip(rest, widths[1:]))]).rstrip()

    return "".join(line(r) + "\n" for r in [header, *body])


# -- verify ------------------------------------------------------------------------------------------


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


class _Stop(Exception):
    """Ends the re-run early: at the first difference, or after the last frame of an
    incomplete log."""


class _FrameChecker:
    """A run sink that compares each re-run frame with the logged one, bit for bit: time, layout
    id, size and every value. The re-run's layout ids are counted from its layout events, in
    order, as the log writes them."""

    #: Ask the run loop for the layout id of each frame (cross-checked with the count).
    layouts = True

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
                what = f"row {row} is '{names[row]}', in the log '{logged[row]}'"
            self.mismatch = f"the re-run's layout {self.layout} at t = {format_time(t)} s has other particles than the log's: {what}"
            raise _Stop

    def frame(self, t, step, y, diagnostics, *, layout: int | None = None):
        frames = self.log.frames
        k = self.compared
        if k >= len(frames):
            self.mismatch = f"the re-run writes a frame at t = {format_time(t)} s after the log's last frame"
            raise _Stop
        logged = frames[k]
        if struct.pack("<d", t) != struct.pack("<d", logged.t):
            self.mismatch = f"frame {k}: the re-run writes it at t = {t!r} s, the log at t = {logged.t!r} s"
            raise _Stop
        if layout is not None and layout != self.layout:
            self.mismatch = (
                f"frame {k} at t = {format_time(t)} s: the re-run says layout {layout} "
                f"after announcing {self.layout} layouts"
            )
            raise _Stop
        if self.layout != logged.layout:
            self.mismatch = (
                f"frame {k} at t = {format_time(t)} s: the re-run writes it in layout {self.layout}, "
                f"the log in layout {logged.layout}"
            )
            raise _Stop
        half = y.size // 2
        dim = self.logged.dim
        x, v = y[:half].reshape(-1, dim), y[half:].reshape(-1, dim)
        lx, lv = rows(logged, self.logged)
        if x.shape != lx.shape or v.shape != lv.shape:
            self.mismatch = (
                f"frame {k} at t = {format_time(t)} s: the re-run has {x.shape[0]} particles, "
                f"the log {lx.shape[0]}"
            )
            raise _Stop
        hit = first_flagged(bits(x) != bits(lx), bits(v) != bits(lv))
        if hit is not None:
            row, q, c = hit
            rerun, mine = (x, lx) if q == "x" else (v, lv)
            what = (
                f"frame {k} at t = {format_time(t)} s differs: particle '{self.logged.of(logged).names[row]}', "
                f"{component(q, c)}: logged {format_value(mine[row, c])}, re-run {format_value(rerun[row, c])}"
            )
            if not (self.atol or self.rtol) or not (self._within(x, lx) and self._within(v, lv)):
                self.mismatch = what
                raise _Stop
            self.bits_differ = self.bits_differ or what
        self.compared += 1
        if self.stop_after_last and self.compared == len(frames):
            raise _Stop

    def _within(self, rerun, logged) -> bool:
        """|re-run − logged| ≤ atol + rtol·|logged| everywhere (NaN only where both are NaN)."""
        import numpy as np

        both_nan = np.isnan(rerun) & np.isnan(logged)
        close = np.abs(rerun - logged) <= self.atol + self.rtol * np.abs(logged)
        return bool(np.all(close | both_nan))



def verify(log: Log) -> Verification:
    """Re-run the scene attached to ``log`` with the logged solver, dt and duration and compare
    every state frame bit for bit (so NaN payloads and -0.0 count). A truncated, interrupted or
    failed log is verified over the frames it has. Raises LogError if the log cannot be re-run
    (unknown solver, damaged settings) and SceneError if the attached scene no longer builds."""
    from pbmsim.engine.build import build
    from pbmsim.errors import LogError, SimulationFailure
    from pbmsim.runner import RunSettings, run
    from pbmsim.scene.load import parse_scene
    from pbmsim.solvers import SOLVERS

    layouts = layouts_of(log)
    meta = log.run

    def error(message: str) -> LogError:
        return LogError.at(Position(str(log.path)), message)

    if hashlib.sha256(log.scene_bytes).hexdigest() != meta.get("scene_sha256", ""):
        raise error("the attached scene does not match the SHA-256 in pbmsim.run; the log is corrupt")
    from pbmsim.engine.compiled import available as compiled_available, import_problem

    method = meta.get("solver", "")
    if method not in SOLVERS:
        raise error(f"the log's solver '{method}' is not one this pbmsim knows ({', '.join(SOLVERS)})")
    try:
        duration, interval = (float(meta[k]) for k in ("duration", "output_interval"))
        # Adaptive runs log dt as "adaptive" and their tolerances instead.
        dt = None if meta["dt"] == "adaptive" else float(meta["dt"])
        rtol, atol = float(meta.get("rtol", "1e-6")), float(meta.get("atol", "1e-9"))
    except (KeyError, ValueError) as exc:
        raise error(f"the pbmsim.run metadata has no valid solver settings ({exc}); the log is corrupt") from None

    scene = parse_scene(log.scene_bytes, f"{log.scene_name} (attached to {log.path})")
    built = build(scene)
    result = Verification(log, 0)
    if built.system.particle_names != layouts.initial.names:
        result.mismatch = "the attached scene builds other particles than the log records"
        return result
    settings = RunSettings(
        method=method, dt=dt, duration=duration, interval=interval, diagnostics=scene.spec.output.diagnostics,
        rtol=rtol, atol=atol, max_step=scene.spec.solver.max_step,
        # The backends agree bit for bit, so a compiled log verifies on numpy where numba is absent.
        backend="compiled" if meta.get("backend") == "compiled" and compiled_available() and not import_problem() else "numpy",
    )
    incomplete = log.status != "ok"
    if incomplete and not log.frames:
        return result  # nothing was logged, so nothing can differ
    check = scene.spec.check
    checker = _FrameChecker(log, layouts, stop_after_last=incomplete, atol=check.atol, rtol=check.rtol)
    ended = ""
    try:
        run(built, settings, sinks=[checker])
    except _Stop:
        pass
    except SimulationFailure as failure:
        ended = f"the re-run failed: {failure.reason}"
    result.compared = checker.compared
    result.mismatch = checker.mismatch
    result.tolerance = (check.atol, check.rtol) if checker.bits_differ else None
    differs = checker.mismatch is not None or checker.bits_differ is not None
    result.notes = version_notes(log.run)
    if checker.bits_differ:
        result.notes.insert(0, f"the bits differ ({checker.bits_differ}) within the scene's check tolerance")
    if differs:
        result.notes += platform_notes(log.run)
    if result.mismatch is None and checker.compared < len(log.frames):
        result.mismatch = (
            f"the re-run ended after {checker.compared} frames, the log has {len(log.frames)}"
            + (f"; {ended}" if ended else "")
        )
    return result


def format_verification(v: Verification) -> str:
    """``verified N frames bit-identical`` (with a note for an incomplete log), or the first
    difference."""
    lines = []
    if v.ok:
        how = "bit-identical" if v.tolerance is None else f"within atol = {v.tolerance[0]:g}, rtol = {v.tolerance[1]:g}"
        line = f"verified {v.compared} frame{'s' if v.compared != 1 else ''} {how}"
        incomplete = {"failed": "the run failed", "interrupted": "the run was interrupted"}
        if v.log.truncated:
            line += f" (the log is {_truncated(v.log)}; checked the frames it has)"
        elif v.log.status != "ok":
            line += f" ({incomplete.get(v.log.status, v.log.status)}; checked the frames it has)"
        lines.append(line)
    else:
        lines.append(f"{v.log.path}: verification failed after {v.compared} identical frames: {v.mismatch}")
    lines.extend(f"note: {n}" for n in v.notes)
    return "\n".join(lines) + "\n"
