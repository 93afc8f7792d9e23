"""A run as one self-contained HTML page (no network: its script and style are inline): play and
pause, a time slider, the speed, rotation (drag) and zoom (wheel), the energy plot beside the
picture, and a particle's name and state under the pointer. Frames are decimated to the chosen
pictures per second of simulated time, and the page says so; positions and velocities are
float32 (about 7 digits), packed as base64, so the page stays small."""

from __future__ import annotations

import base64
import html
import json
from importlib import resources

import numpy as np

from pbmsim.tools.render import pictures as P


def _rounded(values: np.ndarray, decimals: int) -> list:
    return np.round(np.asarray(values, float), decimals).tolist()


def _packed(values: np.ndarray) -> str:
    """An (n, d) array as base64 of little-endian float32, row after row: about half the bytes of
    decimal text, and plenty for drawing (the page decodes it once)."""
    return base64.b64encode(np.ascontiguousarray(values, "<f4").tobytes()).decode("ascii")


def _energies(log, times: list[float]) -> dict[str, list]:
    """The total and kinetic energy [J] at every logged frame (null where missing)."""
    out: dict[str, list] = {"t": times}
    by_time = {d.get("t"): d for d in log.diagnostics}
    for key in ("total", "kinetic"):
        out[key] = [by_time.get(t, {}).get(key) for t in times]
    return out


def page_data(log, settings) -> dict:
    """What the page draws: decimated frames, the topology each frame follows, energies."""
    times = [f.t for f in log.frames]
    chosen = P.frames_at_fps(times, settings.fps)
    drawn = list(P.pictures(log, chosen))
    size = max(float(np.ptp(np.concatenate([p.x for p in drawn]), axis=0).max()), 1e-9)
    decimals = int(6 - np.floor(np.log10(size)))
    topologies, keys, frames = [], {}, []
    for k, picture in zip(chosen, drawn):
        key = (picture.a.tobytes(), picture.b.tobytes(), repr([(tuple(p), tuple(n)) for p, n in picture.walls]))
        if key not in keys:
            keys[key] = len(topologies)
            topologies.append({"a": picture.a.tolist(), "b": picture.b.tolist(), "rest": _rounded(picture.rest, decimals + 2),
                               "walls": [[_rounded(p, decimals), _rounded(n, 9)] for p, n in picture.walls]})
        x, v = P.frame_state(log, k)
        frames.append({"t": log.frames[k].t, "x": _packed(x), "v": _packed(v),
                       "topology": keys[key], "mouse": [[row, _rounded(target, decimals)] for row, target in picture.mouse]})
    return {"scene": log.run.get("scene_name", log.scene_name), "dim": int(log.run["dim"]),
            "names": _all_names(log), "frames": frames, "topologies": topologies, "fps": settings.fps,
            "logged_frames": len(times), "energy": _energies(log, times)}


def _all_names(log) -> list[str]:
    from pbmsim.log.frames import layouts_of

    return list(layouts_of(log).all_names())


def player(log, settings) -> bytes:
    """The page's bytes."""
    data = page_data(log, settings)
    folder = resources.files("pbmsim.tools.render")
    script = folder.joinpath("player.js").read_text(encoding="utf-8")
    style = folder.joinpath("player.css").read_text(encoding="utf-8")
    title = html.escape(data["scene"])
    note = (f"{len(data['frames'])} of the log's {data['logged_frames']} frames, decimated to {settings.fps:g} "
            "per second of simulated time; positions and velocities to float32 precision.")
    payload = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title} — pbmsim</title><style>{style}</style></head>
<body><h1>{title}</h1>
<div id="stage"><canvas id="view" width="{settings.width}" height="{settings.height}"></canvas>
<canvas id="energy" width="360" height="{settings.height}"></canvas></div>
<div id="controls"><button id="play">Play</button>
<input id="slider" type="range" min="0" max="{len(data['frames']) - 1}" value="0" step="1">
<span id="clock"></span> <label>speed <select id="speed"><option>0.25</option><option>0.5</option>
<option selected>1</option><option>2</option><option>4</option></select></label></div>
<div id="hover"></div><p class="note">{html.escape(note)} Drag to rotate (3-D), wheel to zoom.</p>
<script id="data" type="application/json">{payload}</script>
<script>{script}</script></body></html>
""".encode("utf-8")
