"""What each event of the timeline does to the world and the state (x, v).

``apply`` takes one ``Change`` (an event of the file, or a drag starting or ending) and hands it
to the function for its kind; each returns what the event's log record adds. At run time a `set`
or a `release` that leaves a free particle behind a wall puts it back onto the wall's plane
(``project_onto_walls``); at build time the dry run (pbmsim/model/timeline.py) refuses that
instead wherever it knows the particle's position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydantic import ValidationError

from pbmsim.errors import did_you_mean, shown
from pbmsim.scene import spec as S
from pbmsim.scene.selectors import Names, resolve, resolve_one
from pbmsim.model.world import TimelineError, World



@dataclass(frozen=True)
class Change:
    """One thing that happens at a time: an event of the file, or a drag starting or ending."""

    t: float
    order: int
    event: object
    what: str  # the event's kind, or "drag start" / "drag end"



def apply(change: Change, world: World, x: np.ndarray, v: np.ndarray, *, check: bool = False):
    """Apply one change to ``world`` and the state (x, v); return (log record, x, v) — new
    arrays when particles were created, else the same arrays changed in place. ``check`` is the
    build-time dry run: a release of a particle that is not nailed is an error, and nothing is
    projected onto walls."""
    kind = change.what
    record: dict = {"kind": kind.replace(" ", "_")}
    if kind == "create":
        x, v, rows = world.create(change.event, change.order, x, v)
        record.update(particles=names_of(world.builder.names, rows), rows=[int(r) for r in rows])
        return record, x, v
    handler = _BY_KIND.get(kind)
    if handler is not None:
        record.update(handler(change, world, x, v, check))
    if kind in ("set", "release") and world.walls and not check:
        projected = project_onto_walls(world, x, v)
        if projected:
            record.update(projected=names_of(world.builder.names, projected))
    return record, x, v


def _attach(change: Change, world: World, x: np.ndarray, v: np.ndarray, check: bool) -> dict:
    event, names = change.event, world.names
    if event.spring in world.force_names():
        raise TimelineError(f"a force or spring named '{event.spring}' already exists", "spring")
    a, c = resolve_one(event.a, names), resolve_one(event.b, names)
    if a == c:
        raise TimelineError(f"a spring joins '{shown(event.a, 60)}' to itself; give two different particles", "b")
    rest = event.rest if event.rest is not None else math.sqrt(np.add.reduce((x[a] - x[c]) ** 2))
    spring = S.SpringSpec(type="spring", name=event.spring, a=event.a, b=event.b, ks=event.ks, kd=event.kd, rest=rest)
    world.forces.append((-1, spring))
    labels = world.builder.names
    return dict(spring=event.spring, a=labels[a], b=labels[c], rows=[a, c], rest=rest)


def _detach(change: Change, world: World, x: np.ndarray, v: np.ndarray, check: bool) -> dict:
    event = change.event
    if event.spring not in world.spring_names():
        known = sorted(world.spring_names())
        raise TimelineError(
            f"no spring named '{event.spring}' exists at {event.at:g} s{did_you_mean(event.spring, known)}"
            f"; springs then: {', '.join(known) or 'none'}", "spring")
    world.forces = [(i, f) for i, f in world.forces if f.name != event.spring]
    return dict(spring=event.spring)


def _nail(change: Change, world: World, x: np.ndarray, v: np.ndarray, check: bool) -> dict:
    event = change.event
    rows = select_rows(event.particle, world.names)
    if event.point is not None:
        if len(rows) != 1:
            raise TimelineError("'point' needs exactly one particle to nail", "point")
        x[rows[0]] = world.builder.vector(event.point, ("events", change.order, "point"))
    v[rows] = 0.0
    world.fixed[rows] = True
    return dict(particles=names_of(world.builder.names, rows), rows=[int(r) for r in rows])


def _release(change: Change, world: World, x: np.ndarray, v: np.ndarray, check: bool) -> dict:
    event = change.event
    rows = select_rows(event.particle, world.names)
    loose = [int(r) for r in rows if not world.fixed[r]]
    if loose and check:
        raise TimelineError(f"'{world.builder.names[loose[0]]}' is not nailed at {event.at:g} s; only nailed particles can be released", "particle")
    world.fixed[rows] = False
    if event.v is not None:
        v[rows] = world.builder.vector(event.v, ("events", change.order, "v"))
    return dict(particles=names_of(world.builder.names, rows), rows=[int(r) for r in rows])


def _enable_or_disable(change: Change, world: World, x: np.ndarray, v: np.ndarray, check: bool) -> dict:
    event = change.event
    if event.force not in world.force_names():
        known = sorted(world.force_names())
        raise TimelineError(f"no force named '{event.force}'{did_you_mean(event.force, known)}; named forces: {', '.join(known) or 'none'}", "force")
    (world.disabled.discard if change.what == "enable" else world.disabled.add)(event.force)
    return dict(force=event.force)


def _set_values(change: Change, world: World, x: np.ndarray, v: np.ndarray, check: bool) -> dict:
    event = change.event
    _set(world, event, change.order)
    return dict(target=event.target, values={k: _plain(v_) for k, v_ in event.values.items()})


def _drag_start(change: Change, world: World, x: np.ndarray, v: np.ndarray, check: bool) -> dict:
    event = change.event
    world.drags.append(event)
    return dict(particle=event.particle, rows=[resolve_one(event.particle, world.names)])


def _drag_end(change: Change, world: World, x: np.ndarray, v: np.ndarray, check: bool) -> dict:
    event = change.event
    world.drags = [d for d in world.drags if d is not event]
    return dict(particle=event.particle)


#: The function applying each kind of change but `create` (which grows the state).
_BY_KIND = {
    "attach": _attach,
    "detach": _detach,
    "nail": _nail,
    "release": _release,
    "enable": _enable_or_disable,
    "disable": _enable_or_disable,
    "set": _set_values,
    "drag start": _drag_start,
    "drag end": _drag_end,
}


def behind_walls(world: World, x: np.ndarray):
    """The world's walls as built, and (wall, row, distance [m]) for every particle behind one
    that stops it, by more than the wall's ε."""
    from pbmsim.model.walls_build import build_walls

    b = world.builder
    # `build_walls` gives up when the builder holds any problem: hide those it has, and drop the ones
    # it finds (a wall in error is reported where the walls are checked). The walls' selectors
    # were counted against the limit `selected` when they were first checked: not again.
    saved, selected, b.problems = b.problems, b.selected, []
    try:
        walls = build_walls(b, world.names, x, world.fixed, specs=world.walls, sides=False)
    finally:
        b.problems, b.selected = saved, selected
    if walls is None:
        return None, []
    d = walls.distances(x)
    found = np.nonzero(walls.applies & (d < -walls.epsilon[:, None]))
    return walls, [(int(w), int(i), float(d[w, i])) for w, i in zip(*found)]


def project_onto_walls(world: World, x: np.ndarray, v: np.ndarray) -> list[int]:
    """Put every particle an event left behind a wall onto its plane, without velocity into it
    (in place); return the rows moved. A particle behind two walls (a corner) is put back onto
    each in turn."""
    moved: list[int] = []
    for _ in range(len(world.walls)):
        walls, behind = behind_walls(world, x)
        if not behind:
            break
        for w, i, d in behind:
            n = walls.normal[w]
            x[i] -= d * n
            inward = float(np.add.reduce(v[i] * n))  # not BLAS: the same bits on every CPU
            if inward < 0.0:
                v[i] -= inward * n
            moved.append(i)
    return sorted(set(moved))


def select_rows(selection, names: Names) -> np.ndarray:
    """The sorted rows an event's ``particle`` (one selector or a list of them) picks."""
    items = [selection] if isinstance(selection, str) else selection
    if not items:
        raise TimelineError("'particle' is an empty list; give at least one particle", "particle")
    return np.unique(np.concatenate([resolve(text, names) for text in items]))


def names_of(labels: list[str], rows) -> list[str]:
    """The names of particle rows (``labels`` are the builder's, one per row)."""
    return [labels[int(r)] for r in rows]


def _plain(value):
    return value if isinstance(value, (int, float, str, bool, list, type(None))) else str(value)


_FIXED_FIELDS = {"type", "kind", "name"}


def _set(world: World, event: S.SetEvent, order: int) -> None:
    """Replace the target force's or wall's spec by one with the new values, validated."""
    for key in event.values:
        if key in _FIXED_FIELDS:
            raise TimelineError(f"'{key}' cannot be changed by `set`; change parameters only", "values")
    for k, (i, force) in enumerate(world.forces):
        if force.name == event.target:
            world.forces[k] = (i, _revalidated(force, event.values))
            return
    for k, wall in enumerate(world.walls):
        if wall.name == event.target:
            new = _revalidated(wall, event.values)
            if not any(new.normal):
                raise TimelineError("the wall normal would be zero; give a direction", "values")
            world.walls[k] = new
            return
    known = sorted(world.force_names() | {w.name for w in world.walls if w.name})
    raise TimelineError(f"no force or wall named '{event.target}'{did_you_mean(event.target, known)}; named: {', '.join(known) or 'none'}", "target")


def _revalidated(model, values: dict):
    from pbmsim.scene.messages import first_mistake

    data = {**model.model_dump(by_alias=True, exclude_defaults=False), **values}
    try:
        return type(model).model_validate(data)
    except ValidationError as exc:
        loc, message = first_mistake(exc, type(model), data)
        where = ".".join(shown(p, 64) for p in loc)
        key = ("values", loc[0]) if loc and loc[0] in values else "values"
        raise TimelineError(f"the new value of '{where}' is not valid: {message}", key) from None
