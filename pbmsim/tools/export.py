"""A whole run out of its log, for other tools: one row per (frame, particle), as CSV (the
standard library's, always there) or Parquet (pandas and pyarrow: ``pip install
"pbmsim[export]"``). Values are written exactly: CSV numbers are Python's shortest repr, which
reads back to the same float64."""

from __future__ import annotations

import csv
import io

import numpy as np

from pbmsim.log.dataframes import AXES, particle_coords

#: The formats ``pbmsim export --to`` writes, with their file suffixes.
FORMATS = {"csv": ".csv", "parquet": ".parquet"}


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
    try:
        import pyarrow  # noqa: F401  (pandas writes Parquet through it)
    except ImportError:
        raise ModuleNotFoundError('export --to parquet needs pyarrow, which is not installed: pip install "pbmsim[export]"') from None
    out = io.BytesIO()
    data.to_pandas()[columns(data)].to_parquet(out, index=False)
    return out.getvalue()


def export(data, fmt: str) -> bytes:
    """``data`` in format ``fmt`` (a key of FORMATS)."""
    return {"csv": to_csv, "parquet": to_parquet}[fmt](data)
