"""A log as arrays, in the shape ``pbmsim.simulate`` returns a run: ``pbmsim.read_log(path)``.

The frames of a log follow particle layouts (see :mod:`pbmsim.log.frames`); layouts only
append, so here every frame fills the first rows of one (frames, n, d) array over every particle
the log names, and a particle's rows are NaN in the frames before it was created.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pbmsim.log.frames import layouts_of
from pbmsim.log.reader import read_log as read_mcap


def stack_frames(flat: list[np.ndarray], n: int, d: int) -> np.ndarray:
    """(frames, n, d) from flat row-major per-frame arrays of n_k ≤ n rows each; NaN after
    each frame's own rows."""
    out = np.full((len(flat), n, d), np.nan)
    for k, values in enumerate(flat):
        rows = values.size // d
        out[k, :rows] = values.reshape(rows, d)
    return out


def frames_summary(kind: str, names, times, x, status: str) -> str:
    """A short repr of frames of a run: what, how many, over which times, not the arrays."""
    span = f"t = {times[0]:g} … {times[-1]:g} s" if len(times) else "no frames"
    d = x.shape[-1] if x.ndim == 3 else 0
    return f"<{kind}: {len(names)} particles in {d}-D, {len(times)} frames, {span}, status {status}>"


@dataclass(repr=False)
class LogData:
    """Everything in a pbmsim log, as arrays.

    Attributes: ``names`` (every particle the log names, in row order), ``times`` (frames,) [s],
    ``x`` (frames, n, d) positions [m], ``v`` (frames, n, d) velocities [m/s], ``steps`` (frames,)
    the solver's step counter at each frame, ``diagnostics`` (one dict per frame, each with its
    ``t`` [s]; energies [J], momentum [kg·m/s], solver counts), ``events`` (dicts with ``t`` [s]
    and ``kind``, in the order written), ``run`` and ``run_end`` (the ``pbmsim.run`` and
    ``pbmsim.run_end`` metadata, strings), ``status`` (ok, failed, interrupted or truncated),
    ``scene_name`` and ``scene_text`` (the attached scene file), ``groups``. ``to_xarray()`` and
    ``to_pandas()`` give the frames as a Dataset or a long DataFrame (the ``notebook`` extra)."""

    path: Path
    names: list[str]
    times: np.ndarray
    x: np.ndarray
    v: np.ndarray
    steps: np.ndarray
    diagnostics: list[dict] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)
    run: dict[str, str] = field(default_factory=dict)
    run_end: dict[str, str] | None = None
    status: str = "ok"
    scene_name: str = ""
    scene_text: str = ""
    #: The generators' groups of the last layout: name -> {"start": row, "shape": [nx] or [nx, ny]}.
    groups: dict[str, dict] = field(default_factory=dict)

    @property
    def dim(self) -> int:
        """Number of spatial dimensions (2 or 3)."""
        return self.x.shape[2]

    def __repr__(self) -> str:
        return frames_summary(f"LogData {self.path.name}", self.names, self.times, self.x, self.status)

    def particle(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(x [m], v [m/s]) of one particle over every frame, shape (frames, d) each; NaN
        before it exists. ValueError (naming the particles the log has) for an unknown name."""
        if name not in self.names:
            from pbmsim.errors import did_you_mean

            listing = ", ".join(self.names[:12]) + (", …" if len(self.names) > 12 else "")
            raise ValueError(f"no particle '{name}' in the log{did_you_mean(name, self.names)}; it has: {listing}")
        i = self.names.index(name)
        return self.x[:, i], self.v[:, i]

    def to_xarray(self):
        """The frames as an ``xarray.Dataset`` (dims time, particle, axis; ``pbmsim[notebook]``)."""
        from pbmsim.log.dataframes import to_xarray

        return to_xarray(self)

    def to_pandas(self):
        """The frames as a long ``pandas.DataFrame``, a row per (frame, particle) (``pbmsim[notebook]``)."""
        from pbmsim.log.dataframes import to_pandas

        return to_pandas(self)

    def diagnostic(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        """(times [s], values) of one diagnostics entry, e.g. ``"total"`` [J] or ``"nfev"``; NaN
        where a frame has no finite value (JSON holds non-finite numbers as null)."""
        times = np.array([d.get("t", math.nan) for d in self.diagnostics], float)
        values = np.array([_number(d.get(key)) for d in self.diagnostics], float)
        return times, values


def _number(value) -> float:
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan


def read_log(path: str | Path) -> LogData:
    """Read a log written by ``pbmsim run`` (or the ``.partial`` of a killed run) into arrays.
    Raises ``pbmsim.errors.LogError`` (with the file in its message) if it is not a readable
    pbmsim log."""
    log = read_mcap(path)
    layouts = layouts_of(log)
    names = list(layouts.all_names())
    n, d = len(names), layouts.dim
    return LogData(
        path=log.path,
        names=names,
        times=np.array([f.t for f in log.frames], float),
        x=stack_frames([f.x for f in log.frames], n, d),
        v=stack_frames([f.v for f in log.frames], n, d),
        steps=np.array([f.step for f in log.frames], np.int64),
        diagnostics=log.diagnostics,
        events=log.events,
        run=log.run,
        run_end=log.run_end,
        status=log.status,
        scene_name=log.scene_name,
        scene_text=log.scene_bytes.decode("utf-8", errors="replace"),
        groups=dict(layouts.tables[-1].groups),
    )
