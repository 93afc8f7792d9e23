"""What ``pbmsim replay`` shows of a log: a summary, the state at frame times, one particle's
trajectory (as a table, CSV or JSON), and :func:`verify`, which re-runs the attached scene and
checks that every logged frame comes out bit-identical."""

from __future__ import annotations

import csv
import hashlib
import io
import math
import struct
from dataclasses import dataclass, field

from pbmsim.errors import CommandError, Position
from pbmsim.log.frames import (
    Particles,
    bits,
    component,
    find_time,
    first_flagged,
    format_time,
    format_value,
    json_value,
    nearest_times,
    pretty_json,
    particles_of,
    rows,
    time_range,
)
from pbmsim.log.reader import Log, StateFrame

def truncation_note(log: Log) -> str | None:
    """``<path>: truncated after t = … s; …`` for a log of a killed run, else None."""
    if not log.truncated:
        return None
    return f"{log.path}: {_truncated(log)} (the run was killed or the file was cut); showing the frames it has"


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
    """(label, value) lines describing a log: scene, versions, solver, frames, particles, status."""
    run = log.run
    particles = particles_of(log)
    times = [f.t for f in log.frames]
    fixed = f", {len(particles.fixed)} nailed" if particles.fixed else ""
    lines = [
        ("log", str(log.path)),
        ("scene", f"{run.get('scene_name', '?')} ({log.scene_name})"),
        ("scene sha256", run.get("scene_sha256", "?")),
        ("pbmsim", f"{run.get('pbmsim', '?')} (numpy {run.get('numpy', '?')}, python {run.get('python', '?')})"),
        ("solver", f"{run.get('solver', '?')}, dt = {run.get('dt', '?')} s"),
        ("output", f"every {run.get('output_interval', '?')} s for {run.get('duration', '?')} s"),
        ("frames", f"{len(times)} ({time_range(times)})"),
        ("particles", f"{particles.count} in {particles.dim}-D{fixed}"),
    ]
    if particles.groups:
        lines.append(("groups", ", ".join(_group(name, g) for name, g in particles.groups.items())))
    status = status_text(log)
    if log.truncated:
        status += " (the file ends early: the run was killed or the file was cut)"
    lines.append(("status", status))
    if log.run_end is not None:
        end = log.run_end
        lines.append(("steps", f"{end.get('steps', '?')} ({end.get('nfev', '?')} derivative evaluations)"))
        lines.append(("wall time", f"{end.get('wall_seconds', '?')} s"))
    return lines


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


def particle_row(particles: Particles, name: str) -> int:
    """The row of particle ``name``; CommandError (at --particle) with a did-you-mean if unknown."""
    from pbmsim.scene.messages import did_you_mean

    row = particles.index(name)
    if row is None:
        listing = ", ".join(particles.names[:12]) + (", …" if particles.count > 12 else "")
        raise CommandError.at(
            Position("--particle"),
            f"no particle '{name}' in the log{did_you_mean(name, particles.names)}; it has: {listing}",
        )
    return row


# -- tables ------------------------------------------------------------------------------------------


def _columns(dim: int) -> list[str]:
    return [f"x[{k}]" for k in range(dim)] + [f"v[{k}]" for k in range(dim)]


def state_at(log: Log, frames: list[StateFrame], fmt: str) -> str:
    """Every particle's position [m] and velocity [m/s] at each of ``frames``."""
    particles = particles_of(log)
    blocks = []
    for frame in frames:
        x, v = rows(frame, particles)
        blocks.append((frame, [(name, x[i], v[i]) for i, name in enumerate(particles.names)]))
    if fmt == "json":
        return pretty_json(
            {
                "frames": [
                    {"t": frame.t, "step": frame.step, "particles": [_json_row({"name": n}, x, v) for n, x, v in body]}
                    for frame, body in blocks
                ]
            }
        )
    header = ["particle", *_columns(particles.dim)]
    if fmt == "csv":
        return _csv(["t", *header], [[format_value(f.t), n, *_values(x, v)] for f, body in blocks for n, x, v in body])
    return "\n".join(
        f"t = {format_time(f.t)} s (step {f.step})\n" + _table(header, [[n, *_values(x, v)] for n, x, v in body])
        for f, body in blocks
    )


def trajectory(log: Log, frames: list[StateFrame], name: str, fmt: str) -> str:
    """One particle's position [m] and velocity [m/s] at each of ``frames``."""
    particles = particles_of(log)
    row = particle_row(particles, name)
    samples = [(f, *(a[row] for a in rows(f, particles))) for f in frames]
    if fmt == "json":
        return pretty_json({"particle": name, "frames": [_json_row({"t": f.t, "step": f.step}, x, v) for f, x, v in samples]})
    header = ["t", *_columns(particles.dim)]
    body = [[format_value(f.t), *_values(x, v)] for f, x, v in samples]
    if fmt == "csv":
        return _csv(header, body)
    count = f"{len(samples)} frame{'s' if len(samples) != 1 else ''}"
    return f"particle '{name}', {count}\n" + _table(header, body)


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
    notes: list[str] = field(default_factory=list)  # e.g. the log was made with another numpy

    @property
    def ok(self) -> bool:
        return self.mismatch is None


class _Stop(Exception):
    """Ends the re-run early: at the first difference, or after the last frame of an
    incomplete log."""


class _FrameChecker:
    """A run sink that compares each re-run frame with the logged one, bit for bit."""

    def __init__(self, log: Log, particles: Particles, system, stop_after_last: bool):
        self.log = log
        self.particles = particles
        self.system = system
        self.stop_after_last = stop_after_last
        self.compared = 0
        self.mismatch: str | None = None

    def frame(self, t, step, y, diagnostics):
        frames = self.log.frames
        k = self.compared
        if k >= len(frames):
            self.mismatch = f"the re-run writes a frame at t = {format_time(t)} s after the log's last frame"
            raise _Stop
        logged = frames[k]
        x, v = self.system.split(y)
        lx, lv = rows(logged, self.particles)
        if struct.pack("<d", t) != struct.pack("<d", logged.t):
            self.mismatch = f"frame {k}: the re-run writes it at t = {t!r} s, the log at t = {logged.t!r} s"
            raise _Stop
        hit = first_flagged(bits(x) != bits(lx), bits(v) != bits(lv))
        if hit is not None:
            row, q, c = hit
            rerun, mine = (x, lx) if q == "x" else (v, lv)
            self.mismatch = (
                f"frame {k} at t = {format_time(t)} s differs: particle '{self.particles.names[row]}', "
                f"{component(q, c)}: logged {format_value(mine[row, c])}, re-run {format_value(rerun[row, c])}"
            )
            raise _Stop
        self.compared += 1
        if self.stop_after_last and self.compared == len(frames):
            raise _Stop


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

    particles = particles_of(log)
    meta = log.run

    def error(message: str) -> LogError:
        return LogError.at(Position(str(log.path)), message)

    if hashlib.sha256(log.scene_bytes).hexdigest() != meta.get("scene_sha256", ""):
        raise error("the attached scene does not match the SHA-256 in pbmsim.run; the log is corrupt")
    method = meta.get("solver", "")
    if method not in SOLVERS:
        raise error(f"the log's solver '{method}' is not one this pbmsim knows ({', '.join(SOLVERS)})")
    try:
        dt, duration, interval = (float(meta[k]) for k in ("dt", "duration", "output_interval"))
    except (KeyError, ValueError) as exc:
        raise error(f"the pbmsim.run metadata has no valid solver settings ({exc}); the log is corrupt") from None

    scene = parse_scene(log.scene_bytes, f"{log.scene_name} (attached to {log.path})")
    built = build(scene)
    result = Verification(log, 0, notes=_version_notes(meta))
    if built.system.particle_names != particles.names:
        result.mismatch = "the attached scene builds other particles than the log records"
        return result
    settings = RunSettings(
        method=method, dt=dt, duration=duration, interval=interval, diagnostics=scene.spec.output.diagnostics
    )
    incomplete = log.status != "ok"
    if incomplete and not log.frames:
        return result  # nothing was logged, so nothing can differ
    checker = _FrameChecker(log, particles, built.system, stop_after_last=incomplete)
    ended = ""
    try:
        run(built, settings, sinks=[checker])
    except _Stop:
        pass
    except SimulationFailure as failure:
        ended = f"the re-run failed: {failure.reason}"
    result.compared = checker.compared
    result.mismatch = checker.mismatch
    if result.mismatch is None and checker.compared < len(log.frames):
        result.mismatch = (
            f"the re-run ended after {checker.compared} frames, the log has {len(log.frames)}"
            + (f"; {ended}" if ended else "")
        )
    return result


def _version_notes(meta: dict[str, str]) -> list[str]:
    """Say so when the log was written by other versions: bits may then legitimately differ."""
    from importlib.metadata import PackageNotFoundError, version

    notes = []
    for package in ("pbmsim", "numpy"):
        try:
            here = version(package)
        except PackageNotFoundError:
            continue
        there = meta.get(package)
        if there and there != here:
            notes.append(f"the log was written with {package} {there}; this is {package} {here}")
    return notes


def format_verification(v: Verification) -> str:
    """``verified N frames bit-identical`` (with a note for an incomplete log), or the first
    difference."""
    lines = []
    if v.ok:
        line = f"verified {v.compared} frame{'s' if v.compared != 1 else ''} bit-identical"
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
