"""The walls of a scene (``walls:``) as one ``WallSet``: normals scaled before they are normalized,
names unique, particles on the free side. Used when a scene is built and again by the timeline
when its particles change."""

from __future__ import annotations

import numpy as np

from pbmsim.engine.forces.base import vector_dot
from pbmsim.scene.selectors import Names


def build_walls(b, names: Names, x: np.ndarray, fixed: np.ndarray, *, specs=None, sides=True):
    """The scene's walls (or ``specs``) as one ``WallSet``, or None, their problems added to the
    builder ``b`` (:mod:`pbmsim.model.build`); particles at ``x`` [m] must start on the free side
    (checked when ``sides``)."""
    scene = b.scene
    specs = scene.spec.walls if specs is None else specs
    if not specs:
        return None
    from pbmsim.engine.walls import WallSet  # for a scene with walls only
    points, normals, applies, wall_labels = [], [], [], []
    wall_names: dict[str, tuple] = {}
    for i, wall in enumerate(specs):
        if wall.name is not None:
            if wall.name in wall_names:
                first = b.at(*wall_names[wall.name])
                b.problem(("walls", i, "name"), f"the wall name '{wall.name}' is already used (line {first.line}); names must be unique")
            wall_names[wall.name] = ("walls", i, "name")
        normal = b.vector(wall.normal, ("walls", i, "normal"))
        if normal is not None and not np.any(normal):
            b.problem(("walls", i, "normal"), f"the wall normal is zero; give a direction such as {[0, 1, 0][: b.d]}")
        mask = np.zeros(len(x), bool)
        mask[b.select(wall.applies_to, ("walls", i, "applies_to"), names)] = True
        mask &= ~fixed  # a nail is never moved by a wall
        points.append(b.vector(wall.point, ("walls", i, "point")))
        # Scale by the largest component first, so 1e-200 or 1e200 normalize without under/overflow.
        largest = float(np.max(np.abs(normal))) if normal is not None and np.all(np.isfinite(normal)) else 0.0
        scaled = normal / largest if largest > 0 else np.full(b.d, np.nan)
        normals.append(scaled / np.sqrt(vector_dot(scaled, scaled)))
        applies.append(mask)
        wall_labels.append(wall.name or f"walls[{i}]")
    if b.problems:
        return None
    point, normal = np.array(points), np.array(normals)
    corners = np.concatenate([x, point]) if len(x) else point
    extent = corners.max(axis=0) - corners.min(axis=0)
    size = float(np.sqrt(vector_dot(extent, extent)))
    size = size if 0.0 < size < np.inf else 1.0  # an extent that overflows keeps a finite tolerance
    epsilon = np.array([w.epsilon if w.epsilon is not None else 1e-9 * size for w in specs])
    walls = WallSet(
        names=wall_labels,
        point=point,
        normal=normal,
        restitution=np.array([w.restitution for w in specs]),
        mu_kinetic=np.array([w.friction for w in specs]),
        mu_static=np.array([w.friction if w.static_friction is None else w.static_friction for w in specs]),
        epsilon=epsilon,
        rest_speed=np.array([np.nan if w.rest_speed is None else w.rest_speed for w in specs]),
        applies=np.array(applies),
        contact=np.zeros((len(specs), len(x)), bool),
    )
    if not sides:
        return walls
    d = walls.distances(x)
    for w, i in zip(*np.nonzero(walls.applies & (d < -epsilon[:, None]))):
        b.problem(
            ("walls", int(w)),
            f"particle '{b.names[i]}' starts behind wall '{wall_labels[w]}' ({d[w, i]:.6g} m); "
            "move it to the free side or flip the normal",
        )
    return walls
