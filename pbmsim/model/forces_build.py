"""Build the scene's force objects: one per force type present, none for a type not used."""

from __future__ import annotations

import numpy as np

from pbmsim.engine.forces.base import unit_vector, vector_dot
from pbmsim.errors import Position, Problem, shown
from pbmsim.limits import how_to_raise
from pbmsim.scene import spec as S
from pbmsim.scene.selectors import Names

STANDARD_GRAVITY = 9.81  # [m/s²], along −y when a gravity entry gives no g


def _vector_or(b, value, path, default):
    vec = b.vector(value, path)
    return default if vec is None else vec


def build_forces(b, names: Names, x: np.ndarray, mass: np.ndarray, fixed: np.ndarray, *, entries=None, extra=(),
                 generated=True):
    """Return (force objects, spring count); problems are recorded on the builder ``b``.

    ``entries`` are (index in ``forces:``, spec) pairs, all of the scene's by default (the
    timeline passes the forces in effect); ``extra`` are force objects to add (mouse springs);
    ``generated`` adds the generators' springs. ``x`` are the initial positions: default rest
    lengths are taken from them."""
    n, d = x.shape
    weight = None
    drag = None
    fields: dict[str, list] = {}
    spring_sets = list(b.springs) if generated else []
    used_names: dict[str, tuple] = {}
    for i, force in (enumerate(b.spec.forces) if entries is None else entries):
        path = ("forces", i)
        if force.name is not None:
            if force.name in used_names:
                first = b.at(*used_names[force.name])
                b.problem(path + ("name",), f"the force name '{force.name}' is already used (line {first.line}); names must be unique")
            used_names[force.name] = path + ("name",)
        if isinstance(force, S.SpringSpec):
            _spring(b, force, path, names, x, spring_sets)
            continue
        index = b.select(force.applies_to, path + ("applies_to",), names)
        if isinstance(force, S.GravitySpec):
            g = np.zeros(d)
            g[1] = -STANDARD_GRAVITY
            g = _vector_or(b, force.g, path + ("g",), g)
            weight = np.zeros((n, d)) if weight is None else weight
            weight[index] += mass[index, None] * g
        elif isinstance(force, S.DragSpec):
            drag = np.zeros(n) if drag is None else drag
            drag[index] += force.k
        else:
            entry = _field(b, force, path, index, n, mass)
            if entry is not None:
                fields.setdefault(force.kind, []).append(entry)
    objects = []
    if weight is not None:
        from pbmsim.engine.forces.gravity import Gravity

        objects.append(Gravity(weight, ~fixed))
    if drag is not None:
        from pbmsim.engine.forces.drag import Drag

        objects.append(Drag(drag))
    spring_count = sum(len(s[0]) for s in spring_sets)
    if spring_count > b.limits.springs:  # counted before layout by the builder; a last guard
        b.problem(("generators",), f"the scene makes {spring_count:,} springs; the limit is {b.limits.springs:,}: "
                                   f"use fewer springs, or {how_to_raise('springs')}")
    elif spring_count:
        objects.append(_springs(spring_sets, x))
    if fields:
        from pbmsim.engine.forces.fields import Fields

        objects.extend(Fields(kind, field_entries) for kind, field_entries in fields.items())
    objects.extend(extra)
    return objects, spring_count


def _spring(b, force: S.SpringSpec, path, names, x, spring_sets) -> None:
    a = b.one(force.a, path + ("a",), names)
    c = b.one(force.b, path + ("b",), names)
    if a is None or c is None:
        return
    if a == c:
        b.problem(path + ("b",), f"a spring joins '{shown(force.a, 60)}' to itself; give two different particles")
        return
    if force.rest is None and not np.any(x[a] != x[c]):
        b.problem(path, f"the ends '{shown(force.a, 60)}' and '{shown(force.b, 60)}' start at the same point, so the spring has no "
                  "initial length to rest at; give 'rest' (0 makes it a zero-length spring)")
        return
    b.spring_set([a], [c], force.ks, force.kd, force.rest)
    spring_sets.append(b.springs.pop())


def _springs(spring_sets, x):
    from pbmsim.engine.forces.spring import Springs

    a = np.concatenate([s[0] for s in spring_sets])
    c = np.concatenate([s[1] for s in spring_sets])
    ks = np.concatenate([s[2] for s in spring_sets])
    kd = np.concatenate([s[3] for s in spring_sets])
    # A spring without a rest length rests at its initial length.
    rest = np.concatenate([_distances(x, s[0], s[1]) if s[4] is None else s[4] for s in spring_sets])
    span = x.max(axis=0) - x.min(axis=0) if len(x) else np.zeros(1)
    extent = float(np.sqrt(vector_dot(span, span)))
    return Springs(a, c, ks, kd, rest, length_epsilon=1e-12 * (extent or 1.0))


def _distances(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|x[a] − x[b]| [m] with one (m, d) temporary (the build's peak memory on a large cloth)."""
    dx = np.take(x, a, axis=0)
    dx -= np.take(x, b, axis=0)
    np.multiply(dx, dx, out=dx)
    return np.sqrt(dx.sum(axis=1))


def _field(b, force, path, index, n, mass):
    from pbmsim.engine.forces import fields as F  # the field laws (and pbmsim.portable): for scenes with fields

    everyone = len(index) == n
    sel = None if everyone else index
    m = mass if everyone else mass[index]
    vec = lambda key: b.vector(getattr(force, key), path + (key,))  # noqa: E731
    velocity = False
    if isinstance(force, S.UniformFieldSpec):
        law = F.uniform(vec("force"))
    elif isinstance(force, S.RadialFieldSpec):
        law = F.radial(vec("center"), force.strength, force.falloff, force.core)
    elif isinstance(force, S.VortexFieldSpec):
        axis = np.array([0.0, 0.0, 1.0])
        if force.axis is not None:
            if b.d == 2:
                b.problem(path + ("axis",), "'axis' is not allowed in 2-D: a 2-D vortex always turns about +z; remove it")
            else:
                given = vec("axis")
                axis = unit_vector(given) if np.all(np.isfinite(given)) else None
                if axis is None:
                    if np.all(np.isfinite(given)):  # NaN: a wrong length, reported already
                        b.problem(path + ("axis",), "the vortex axis is zero; give a direction such as [0, 0, 1]")
                    return None
        law = F.vortex(vec("center"), axis, force.strength, force.falloff, force.core)
    elif isinstance(force, S.WindFieldSpec):
        law = F.wind(vec("amplitude"), force.omega, force.phase)
    else:
        components, velocity = _expressions(b, force, path)
        if components is None:
            return None
        law = F.expression(components, b.d)
    return F.FieldEntry(law=law, index=sel, mass=m, mass_scaled=force.mass_scaled, velocity_dependent=velocity)


def _expressions(b, force: S.ExpressionFieldSpec, path):
    from pbmsim.expressions import ExpressionError, compile_expression

    axes = "xyz"[: b.d]
    variables = [*axes, *("v" + a for a in axes), "t", "m"]
    if b.d == 2 and force.fz is not None:
        b.problem(path + ("fz",), "'fz' is not allowed in a 2-D scene; remove it or set dim: 3")
        return None, False
    sources = [("fx", force.fx), ("fy", force.fy)] + ([("fz", force.fz or "0")] if b.d == 3 else [])
    compiled, ok = [], True
    for key, source in sources:
        try:
            compiled.append(compile_expression(source, variables=variables, params=force.params,
                                               max_length=b.limits.expression_chars))
        except ExpressionError as exc:
            ok = False
            where = b.at(*path, key) if (*path, key) in b.scene.document.values else b.at(*path)
            if (*path, key) in b.scene.document.values:
                offset = b.scene.document.quoted.get((*path, key), 0) + exc.offset
                where = Position(where.file, where.line, where.col + offset)
            b.problems.append(Problem(where, f"in '{key}': {exc.message}"))
    if not ok:
        return None, False
    return compiled, any(c.depends_on_velocity for c in compiled)


