"""A whole run out of its log, for other tools: one row per (frame, particle), as CSV (the
standard library's, always there) or Parquet (pandas and pyarrow: ``pip install
"pbmsim[export]"``), or a Rerun recording (``.rrd``, rerun-sdk: ``pip install "pbmsim[rerun]"``)
of the particles as points and the springs as lines on a ``sim_time`` timeline. Values are
written exactly to CSV and Parquet: CSV numbers are Python's shortest repr, which reads back to
the same float64."""

from __future__ import annotations

import csv
import io
import re
import tempfile
from pathlib import Path

import numpy as np

from pbmsim.log.dataframes import AXES, particle_coords
from pbmsim.optional import load

#: The formats ``pbmsim export --to`` writes, with their file suffixes.
FORMATS = {"csv": ".csv", "parquet": ".parquet", "rerun": ".rrd"}


def columns(data) -> list[str]:
    d = data.dim
    return ["time", "step", "particle", "group", "i", "j", *AXES[:d], *(f"v{a}" for a in AXES[:d])]


def to_csv(data) -> bytes:
    """The frames of ``data`` (a ``LogData``) as CSV: a header, then a row per (frame, particle)
    that exists in that frame (particles created later have no rows before)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(columns(data))
    coords = particle_coords(data.names, data.groups)
    exists = ~np.isnan(data.x).all(axis=2)
    for k, t in enumerate(data.times.tolist()):
        step = int(data.steps[k])
        x, v = data.x[k].tolist(), data.v[k].tolist()
        for p in np.flatnonzero(exists[k]).tolist():
            writer.writerow([repr(t), step, data.names[p], coords["group"][p], int(coords["i"][p]), int(coords["j"][p]),
                             *map(repr, x[p]), *map(repr, v[p])])
    return out.getvalue().encode("utf-8")


def to_parquet(data) -> bytes:
    """The same rows and columns as ``to_csv``, as Parquet (float64 kept as float64)."""
    load("pyarrow", what="export --to parquet", extra="export")  # pandas writes Parquet through it
    out = io.BytesIO()
    data.to_pandas()[columns(data)].to_parquet(out, index=False)
    return out.getvalue()


def to_rerun(data, springs=None) -> bytes:
    """A Rerun recording of ``data``: each frame's particles (``particles``, with their names as
    labels) and, given ``springs`` ((a, b) rows per frame), the springs (``springs``), at the
    frame's simulated time on the timeline ``sim_time``."""
    rr = load("rerun", what="export --to rerun", extra="rerun")
    name = re.sub(r"[^A-Za-z0-9_-]", "_", data.run.get("scene_name") or Path(data.scene_name).stem) or "scene"
    recording = rr.RecordingStream(application_id=f"pbmsim_{name}")
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "run.rrd"
        recording.save(str(path))
        for k, t in enumerate(data.times.tolist()):
            recording.set_time("sim_time", duration=t)
            here = ~np.isnan(data.x[k]).all(axis=1)
            points = np.zeros((int(here.sum()), 3))
            points[:, : data.dim] = data.x[k][here]
            recording.log("particles", rr.Points3D(points, labels=[n for n, h in zip(data.names, here) if h]))
            if springs is not None and len(springs[k][0]):
                a, b = springs[k]
                full = np.zeros((len(data.names), 3))
                full[:, : data.dim] = np.nan_to_num(data.x[k])
                recording.log("springs", rr.LineStrips3D(np.stack([full[a], full[b]], axis=1)))
        recording.flush()
        recording.disconnect()
        return path.read_bytes()


def export(data, fmt: str, springs=None) -> bytes:
    """``data`` in format ``fmt`` (a key of FORMATS); ``springs`` for rerun only."""
    if fmt == "rerun":
        return to_rerun(data, springs)
    return {"csv": to_csv, "parquet": to_parquet}[fmt](data)
