"""What ``pbmsim replay`` shows of a log: a summary, the state at frame times, and one particle's
trajectory (as a table, CSV or JSON). :func:`verify` (in :mod:`pbmsim.tools.verify`) re-runs the
attached scene and checks that every logged frame comes out bit-identical.

A log whose scene creates particles mid-run has several particle layouts (see
:mod:`pbmsim.log.frames`): each frame shows the particles of its own layout, and a trajectory
covers the frames in which the particle exists. Every name and metadata value shown is escaped
(:mod:`pbmsim.log.untrusted`): the log may not be pbmsim's."""

from __future__ import annotations

import csv
import json
import io
import math

from pbmsim.errors import CommandError, Position
from pbmsim.log.frames import (
    Layouts,
    Particles,
    find_time,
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
from pbmsim.log.reader import Log, StateFrame
from pbmsim.log.untrusted import plain, short


def truncation_note(log: Log) -> str | None:
    """``<path>: truncated after t = … s; …`` for a log of a killed run, else None."""
    if not log.truncated:
        return None
    return f"{plain(log.path)}: {_truncated(log)} ({_why_cut(log)}); showing the frames it has"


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
    reason = short((log.run_end or {}).get("reason", ""))
    status = short(log.status, 40)
    return f"{status}: {reason}" if reason else status


def summary(log: Log) -> list[tuple[str, str]]:
    """(label, value) lines describing a log: scene, versions, solver, frames, particles (at the
    end, and how many were created), status."""
    run = {key: short(value) for key, value in log.run.items()}
    layouts = layouts_of(log)
    particles = layouts.at_end
    times = [f.t for f in log.frames]
    fixed = f", {len(particles.fixed)} nailed" if particles.fixed else ""
    at_end = " at the end" if layouts.end else ""
    lines = [
        ("log", plain(log.path)),
        ("scene", f"{run.get('scene_name', '?')} ({short(log.scene_name)})"),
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
        lines.append(("groups", _groups(particles.groups)))
    status = status_text(log)
    if log.truncated:
        status += f" (the file ends early: {_why_cut(log)})"
    lines.append(("status", status))
    if log.run_end is not None:
        end = {key: short(value, 40) for key, value in log.run_end.items()}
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


def _groups(groups: dict, limit: int = 20) -> str:
    """``rope 4, cloth 10×10``: each group with its shape (a list of whole numbers) when the
    log gives one; whatever else the log holds there, just the name."""
    shown = [_group(name, g) for name, g in list(groups.items())[:limit]]
    more = len(groups) - limit
    return ", ".join(shown) + (f" and {more} more" if more > 0 else "")


def _group(name: str, group) -> str:
    shape = group.get("shape") if isinstance(group, dict) else None
    sizes = shape if isinstance(shape, list) and len(shape) <= 3 else []
    if not sizes or not all(isinstance(n, int) and not isinstance(n, bool) and 0 <= n < 10**12 for n in sizes):
        return short(name, 64)
    return f"{short(name, 64)} {'×'.join(str(n) for n in sizes)}"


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
        return f"no frame at t = {format_time(t)} s: {plain(log.path)} has no frames"
    near = " and ".join(format_time(n) for n in nearest_times(frame_times, t))
    message = f"no frame at t = {format_time(t)} s; the nearest frame times are {near} s"
    if len(nearest_times(frame_times, t)) == 1:
        message = f"no frame at t = {format_time(t)} s; the nearest frame time is {near} s"
    if log.truncated and t > frame_times[-1]:
        message += f" (the log is truncated after t = {format_time(frame_times[-1])} s)"
    return message + "; replay shows logged frames only, it does not interpolate between them"


def particle_row(particles: Particles | Layouts, name: str) -> int:
    """The row of particle ``name`` (the same in every layout that has it); CommandError (at
    --particle) with a did-you-mean if no layout has it."""
    from pbmsim.errors import did_you_mean

    table = particles.last if isinstance(particles, Layouts) else particles
    row = table.index(name)
    if row is None:
        listing = ", ".join(short(n, 64) for n in table.names[:12]) + (", …" if table.count > 12 else "")
        raise CommandError.at(
            Position("--particle"),
            f"no particle '{short(name, 64)}' in the log{plain(did_you_mean(name, table.names))}; it has: {listing}",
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
        return _csv(["t", *header], [[format_value(f.t), plain(n), *_values(x, v)] for f, body in blocks for n, x, v in body])
    return "\n".join(
        f"t = {format_time(f.t)} s ({_frame_label(f, len(body))})\n"
        + _table(header, [[plain(n), *_values(x, v)] for n, x, v in body])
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
            f"particle '{short(name, 64)}' does not exist at t = {format_time(missing.t)} s; {_exists_from(layouts, name)}",
        )
    if not present:
        raise CommandError.at(Position("--particle"), f"particle '{short(name, 64)}' is in none of the frames; {_exists_from(layouts, name)}")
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
    return f"particle '{plain(name)}', {count}{since}\n" + _table(header, body)


def trajectories(log: Log, frames: list[StateFrame], selector: str, fmt: str) -> str:
    """The trajectories of the particles ``selector`` picks (a name or a scene selector such as
    ``cloth[-1,*]``): one as ``trajectory`` gives it; several as tables one after another, one
    CSV with a ``particle`` column first, or a JSON list."""
    from pbmsim.tools.selection import select_particles

    layouts = layouts_of(log)
    names = select_particles(layouts.all_names(), layouts.tables[-1].groups, [selector])
    if len(names) == 1:
        return trajectory(log, frames, names[0], fmt)
    parts = [trajectory(log, frames, name, fmt) for name in names]
    if fmt == "table":
        return "\n".join(parts)
    if fmt == "json":
        return pretty_json([json.loads(part) for part in parts])
    lines = [f"particle,{parts[0].splitlines()[0]}"]
    for name, part in zip(names, parts):
        lines += [f"{_csv_field(name)},{line}" for line in part.splitlines()[1:]]
    return "\n".join(lines) + "\n"


def _csv_field(text: str) -> str:
    out = io.StringIO()
    csv.writer(out, lineterminator="").writerow([text])
    return out.getvalue()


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
