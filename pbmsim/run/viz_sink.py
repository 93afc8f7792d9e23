"""Foxglove visualization channels (``pbmsim run --viz``): each frame drawn in Foxglove's own
message types, so that a log opens in Foxglove with particles, springs, walls and mouse springs.

Every channel is JSON (message encoding ``json``) with the official JSON Schema of its type
(schema encoding ``jsonschema``, copied from ``@foxglove/schemas`` into ``foxglove_schemas/``):

=================  =====================  ==================================================
topic              schema                 shows
=================  =====================  ==================================================
/viz/particles     foxglove.PointCloud    every particle's position (float32 x, y, z)
/viz/springs       foxglove.SceneUpdate   every spring in effect, one LINE_LIST
/viz/walls         foxglove.SceneUpdate   a thin cube behind each wall plane
/viz/mouse         foxglove.SceneUpdate   an arrow from each dragged particle to its target
=================  =====================  ==================================================

A 2-D scene is drawn in the plane z = 0. Messages carry the simulated time (as ``log_time`` and
as their ``timestamp``) and the frame ``world``. A channel is registered when it first has
something to show; from then on it is written with every viz frame, so that what goes away (a
detached spring, a drag that ended) disappears. Numbers are rounded to a millionth of the
scene's size: these channels are for looking at, the state channel stays exact.
"""

from __future__ import annotations

import base64
import math
import json
from functools import lru_cache
from importlib import resources

import numpy as np

PARTICLES_TOPIC = "/viz/particles"
SPRINGS_TOPIC = "/viz/springs"
WALLS_TOPIC = "/viz/walls"
MOUSE_TOPIC = "/viz/mouse"
POINT_CLOUD = "foxglove.PointCloud"
SCENE_UPDATE = "foxglove.SceneUpdate"
#: topic -> schema name, in the order channels are drawn.
TOPICS = {PARTICLES_TOPIC: POINT_CLOUD, SPRINGS_TOPIC: SCENE_UPDATE, WALLS_TOPIC: SCENE_UPDATE, MOUSE_TOPIC: SCENE_UPDATE}
FRAME_ID = "world"

_FLOAT32 = 7  # foxglove.NumericType.FLOAT32
_LINE_LIST = 2  # foxglove.LineType.LINE_LIST
_IDENTITY = {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
_SPRING_COLOR = {"r": 0.35, "g": 0.55, "b": 0.85, "a": 1.0}
_WALL_COLOR = {"r": 0.6, "g": 0.6, "b": 0.6, "a": 0.5}
_MOUSE_COLOR = {"r": 1.0, "g": 0.55, "b": 0.1, "a": 1.0}
_ENTITY_LISTS = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")


@lru_cache(maxsize=None)
def schema_bytes(name: str) -> bytes:
    """The JSON Schema of a Foxglove type, exactly as published (``foxglove.PointCloud`` …)."""
    return resources.files("pbmsim.run").joinpath("foxglove_schemas", f"{name}.json").read_bytes()


class VizChannels:
    """Writes the viz channels of every ``every``-th frame of a run into a ``LogWriter``."""

    def __init__(self, writer, built, *, every: int = 1):
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every!r}")
        self.writer = writer
        self.every = every
        self.current = built.system  # the run's system, handed over by ``system`` as it changes
        self.dim = built.system.space_dim
        self._frames = 0
        self._open: set[str] = set()
        self._scale: float | None = None
        self._box: tuple[np.ndarray, np.ndarray] | None = None
        self._decimals = 6

    def system(self, system) -> None:
        """The system the run steps from now on: its springs, walls and mouse springs are drawn."""
        self.current = system

    def frame(self, t: float, x: np.ndarray, v: np.ndarray) -> None:
        """Draw the frame at ``t`` [s] with positions ``x`` [m] (n, d) (and velocities ``v``)."""
        k, self._frames = self._frames, self._frames + 1
        system = self.current
        if k % self.every:
            return
        points = _in_3d(np.asarray(x, np.float64))
        if self._scale is None:
            self._measure(points, system)
        stamp = _timestamp(t)
        self._write(PARTICLES_TOPIC, t, _point_cloud(stamp, points))
        rounded = np.round(points, self._decimals)
        for topic, entity in (
            (SPRINGS_TOPIC, _springs(system, rounded)),
            (WALLS_TOPIC, self._walls(system)),
            (MOUSE_TOPIC, self._mouse(system, t, rounded)),
        ):
            if entity or topic in self._open:
                self._write(topic, t, _scene_update(stamp, topic.rsplit("/", 1)[1], entity or {}))

    # -- scene size -----------------------------------------------------------------------------

    def _measure(self, points: np.ndarray, system) -> None:
        """The scene's box (first frame's particles and wall points) sets wall sizes, arrow
        thickness and the rounding of coordinates."""
        corners = points
        if system.walls is not None:
            corners = np.concatenate([points, _in_3d(system.walls.point)])
        low, high = corners.min(axis=0), corners.max(axis=0)
        size = _norm(high - low)
        self._scale = size if 0.0 < size < np.inf else 1.0
        self._box = (low, high)
        self._decimals = int(6 - np.floor(np.log10(self._scale)))

    def _round(self, value: float) -> float:
        return round(float(value), self._decimals)

    # -- primitives -----------------------------------------------------------------------------

    def _walls(self, system) -> dict | None:
        """A cube of thickness 1 % of the scene behind each wall, spanning the scene's box."""
        walls = system.walls
        if walls is None or not walls.count:
            return None
        low, high = self._box
        centre, extent = (low + high) / 2, high - low
        thickness = 0.01 * self._scale
        cubes = []
        for point, normal in zip(_in_3d(walls.point), _in_3d(walls.normal)):
            t1, t2 = _tangents(normal, self.dim)
            on_plane = centre - _dot(centre - point, normal) * normal
            sides = [max(_dot(np.abs(t), extent), 0.5 * self._scale) for t in (t1, t2)]
            if self.dim == 2:
                sides[1] = thickness  # the plane z = 0 shows a wall as a line
            cubes.append({
                "pose": self._pose(on_plane - 0.5 * thickness * normal, np.column_stack([t1, t2, normal])),
                "size": self._vector([sides[0], sides[1], thickness]),
                "color": _WALL_COLOR,
            })
        return {"cubes": cubes}

    def _mouse(self, system, t: float, points: np.ndarray) -> dict | None:
        """An arrow from each dragged particle to where its mouse spring pulls it."""
        mouse = next((f for f in system.forces if f.kind == "mouse"), None)
        if mouse is None:
            return None
        targets, _ = mouse.target(t)
        arrows = []
        for row, target in zip(mouse.index, _in_3d(targets)):
            tail = points[row]
            d = target - tail
            length = _norm(d)
            arrows.append({
                "pose": self._pose(tail, _rotation_from_x(d / length if length > 0 else np.array([1.0, 0, 0]))),
                "shaft_length": self._round(0.8 * length),
                "shaft_diameter": self._round(0.005 * self._scale),
                "head_length": self._round(0.2 * length),
                "head_diameter": self._round(0.015 * self._scale),
                "color": _MOUSE_COLOR,
            })
        return {"arrows": arrows}

    def _pose(self, position: np.ndarray, rotation: np.ndarray) -> dict:
        q = _quaternion(rotation)
        return {"position": self._vector(position), "orientation": dict(zip("xyzw", (round(float(c), 9) for c in q)))}

    def _vector(self, values) -> dict:
        return {axis: self._round(c) for axis, c in zip("xyz", values)}

    # -- writing --------------------------------------------------------------------------------

    def _write(self, topic: str, t: float, message: dict) -> None:
        if topic not in self._open:
            self.writer.add_json_channel(topic, TOPICS[topic], schema_bytes(TOPICS[topic]))
            self._open.add(topic)
        self.writer.write_json(topic, t, json.dumps(message, separators=(",", ":"), allow_nan=False).encode())


# -- messages ---------------------------------------------------------------------------------------


def _timestamp(t: float) -> dict:
    ns = round(float(t) * 1e9)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _in_3d(a: np.ndarray) -> np.ndarray:
    """(n, 2) or (n, 3) → (n, 3), z = 0 for 2-D."""
    a = np.asarray(a, np.float64)
    if a.shape[-1] == 3:
        return a
    return np.concatenate([a, np.zeros(a.shape[:-1] + (3 - a.shape[-1],))], axis=-1)


def _point_cloud(stamp: dict, points: np.ndarray) -> dict:
    data = np.ascontiguousarray(points, dtype="<f4").tobytes()
    return {
        "timestamp": stamp,
        "frame_id": FRAME_ID,
        "pose": _IDENTITY,
        "point_stride": 12,
        "fields": [{"name": axis, "offset": 4 * k, "type": _FLOAT32} for k, axis in enumerate("xyz")],
        "data": base64.b64encode(data).decode("ascii"),
    }


def _scene_update(stamp: dict, entity_id: str, primitives: dict) -> dict:
    entity = {
        "timestamp": stamp,
        "frame_id": FRAME_ID,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},  # until replaced by the next frame's entity
        "frame_locked": False,
        "metadata": [],
        **{key: primitives.get(key, []) for key in _ENTITY_LISTS},
    }
    return {"deletions": [], "entities": [entity]}


def _springs(system, points: np.ndarray) -> dict | None:
    """One LINE_LIST over the particles' positions, two indices per spring."""
    pairs = [
        (a, b)
        for force in system.forces if force.kind == "spring"
        for a, b in ((force.spring_a, force.spring_b), (force.linear_a, force.linear_b))
    ]
    if not any(len(a) for a, _ in pairs):
        return None
    indices = np.concatenate([np.column_stack([a, b]).ravel() for a, b in pairs])
    line = {
        "type": _LINE_LIST,
        "pose": _IDENTITY,
        "thickness": 2.0,
        "scale_invariant": True,  # pixels on screen, whatever the zoom
        "points": [{"x": x, "y": y, "z": z} for x, y, z in points.tolist()],
        "color": _SPRING_COLOR,
        "colors": [],
        "indices": indices.tolist(),
    }
    return {"lines": [line]}


# -- geometry ---------------------------------------------------------------------------------------


def _tangents(normal: np.ndarray, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit t1, t2 with (t1, t2, normal) right-handed; in 2-D t2 is the z axis."""
    axis = np.zeros(3)
    axis[2 if dim == 2 else int(np.argmin(np.abs(normal)))] = 1.0
    t1 = np.cross(axis, normal)
    t1 /= _norm(t1)
    return t1, np.cross(normal, t1)


def _rotation_from_x(direction: np.ndarray) -> np.ndarray:
    """A rotation matrix turning +x (an arrow's identity direction) into the unit ``direction``."""
    x = np.array([1.0, 0.0, 0.0])
    axis = np.cross(x, direction)
    s, c = _norm(axis), _dot(x, direction)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([-1.0, -1.0, 1.0])  # half a turn about z
    k = axis / s
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * cross + (1 - c) * _matmul3(cross, cross)  # Rodrigues


def _quaternion(r: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a rotation matrix (Shepperd's method: the largest diagonal term first)."""
    trace = np.trace(r)
    if trace > 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = [0.0, 0.0, 0.0, (r[k, j] - r[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (r[j, i] + r[i, j]) / s
        q[k] = (r[k, i] + r[i, k]) / s
    q = np.array(q)
    return q / _norm(q)


# Plain sums of products in a fixed order, so that what is drawn is the same on every CPU (BLAS
# and numpy's SIMD-dispatched reductions may round differently).
def _dot(a, b) -> float:
    return sum((float(p) * float(q) for p, q in zip(a, b)), 0.0)


def _norm(v) -> float:
    return math.sqrt(_dot(v, v))


def _matmul3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array([[_dot(a[i], b[:, j]) for j in range(3)] for i in range(3)])
