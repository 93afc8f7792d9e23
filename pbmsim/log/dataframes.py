"""A log's frames as an ``xarray.Dataset`` or a long ``pandas.DataFrame``, for notebooks. Both
libraries are optional (``pip install "pbmsim[notebook]"``) and imported only here, when asked."""

from __future__ import annotations

import math

import numpy as np

from pbmsim.optional import load

AXES = "xyz"


def particle_coords(names: list[str], groups: dict[str, dict]) -> dict[str, np.ndarray]:
    """Per particle row: its group's name ("" for a particle of its own) and its indices in the
    group's grid (``i`` along a chain or a grid's first axis, ``j`` along its second; -1 where
    there is none)."""
    n = len(names)
    group, i, j = np.full(n, "", object), np.full(n, -1, np.int64), np.full(n, -1, np.int64)
    for name, g in groups.items():
        start, shape = int(g["start"]), [int(s) for s in g["shape"]]
        size = math.prod(shape)
        rows = slice(start, start + size)
        group[rows] = name
        k = np.arange(size)
        if len(shape) == 1:
            i[rows] = k
        else:
            i[rows], j[rows] = np.divmod(k, shape[1])
    return {"group": group.astype(str), "i": i, "j": j}


def _diagnostics(data) -> dict[str, np.ndarray]:
    """The numeric diagnostics that every frame has, by name, one value per frame."""
    if len(data.diagnostics) != len(data.times):
        return {}
    keys = [k for k, v in (data.diagnostics[0].items() if data.diagnostics else ())
            if k not in ("t", "step") and isinstance(v, (int, float)) and not isinstance(v, bool)]
    return {key: data.diagnostic(key)[1] for key in keys}


def to_xarray(data):
    """``data`` (a ``LogData``) as an ``xarray.Dataset``: ``x`` [m] and ``v`` [m/s] over (time,
    particle, axis), the per-frame diagnostics over time, coordinates ``time`` [s], ``particle``
    (names), ``axis``, ``group``, ``i``, ``j`` and ``step``; the units, the scene (its text) and
    the run's metadata as attributes."""
    xr = load("xarray", what="to_xarray()", extra="notebook")
    dims = ("time", "particle", "axis")
    coords = {"time": ("time", data.times, {"units": "s"}), "particle": ("particle", list(data.names)),
              "axis": ("axis", list(AXES[: data.dim])), "step": ("time", data.steps)}
    coords.update({key: ("particle", values) for key, values in particle_coords(data.names, data.groups).items()})
    variables = {"x": (dims, data.x, {"units": "m", "long_name": "position"}),
                 "v": (dims, data.v, {"units": "m/s", "long_name": "velocity"})}
    variables.update({key: ("time", values) for key, values in _diagnostics(data).items()})
    attrs = {"scene_name": data.scene_name, "scene": data.scene_text, "status": data.status,
             **{f"run_{k}": v for k, v in data.run.items()}}
    return xr.Dataset(variables, coords=coords, attrs=attrs)


def to_pandas(data):
    """``data`` (a ``LogData``) as a long ``pandas.DataFrame``: one row per (frame, particle) with
    ``time`` [s], ``step``, ``particle``, ``group``, ``i``, ``j``, the positions ``x``, ``y``
    (, ``z``) [m] and velocities ``vx``, ``vy`` (, ``vz``) [m/s]; rows before a particle is
    created are left out."""
    pd = load("pandas", what="to_pandas()", extra="notebook")
    frames, n, d = data.x.shape
    exists = ~np.isnan(data.x).all(axis=2).reshape(-1)
    columns = {"time": np.repeat(data.times, n), "step": np.repeat(data.steps, n),
               "particle": np.tile(np.array(data.names, object), frames)}
    columns.update({key: np.tile(values, frames) for key, values in particle_coords(data.names, data.groups).items()})
    for c in range(d):
        columns[AXES[c]] = data.x[:, :, c].reshape(-1)
    for c in range(d):
        columns[f"v{AXES[c]}"] = data.v[:, :, c].reshape(-1)
    table = pd.DataFrame({key: values[exists] for key, values in columns.items()})
    table.attrs.update({"units": {"time": "s", **dict.fromkeys(AXES[:d], "m"),
                                  **{f"v{a}": "m/s" for a in AXES[:d]}}, "scene_name": data.scene_name})
    return table.reset_index(drop=True)
