"""The scene's timeline: the notes' interactive operations as events at exact times.

Events are discontinuities. The run loop lands exactly on each event time, applies the events due
then (in the order the file lists them), and restarts the solver. An event changes the *world* —
which particles are nailed, which springs and forces exist with which parameters, which mouse
springs pull — and the world is rebuilt into a fresh ``ParticleSystem`` that carries the state
over. Rebuilding is vectorized and events are rare, so this costs little and keeps every force
object as simple as it is without events.

``Timeline.checked`` replays the timeline once at build time, without integrating, so that every
reference (a spring detached before it is attached, a particle released that is not nailed, a
force that does not exist) is reported with its position before anything runs.

Walls and events: a `create` behind a wall, and a `set` of a wall or a `release` that leaves a
particle behind one, are refused at build time whenever the dry run knows where the particle is
(at time 0, for a particle created then, and for a particle nailed in place since such a time).
Where only the run can know (a free particle that a `set` at t > 0 moves a wall past), the
particle is put back onto the wall's plane when the event is applied, its velocity into the wall
removed, and the event's log record lists it under ``projected``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydantic import ValidationError

from pbmsim.errors import shown
from pbmsim.scene import spec as S
from pbmsim.errors import did_you_mean
from pbmsim.scene.selectors import Names, SelectorError, resolve, resolve_one


@dataclass
class World:
    """What events may change, and everything needed to rebuild the system from it."""

    builder: object  # pbmsim.engine.build._Builder after the particles were laid out
    names: Names
    x0: np.ndarray  # initial positions [m]: default rest lengths come from them
    mass: np.ndarray
    fixed: np.ndarray
    #: The forces in effect, as (index in `forces:`, spec); attached springs get index -1.
    forces: list = field(default_factory=list)
    disabled: set = field(default_factory=set)
    walls: list = field(default_factory=list)
    drags: list = field(default_factory=list)  # DragEvent specs now active

    def __post_init__(self):
        spec = self.builder.spec
        if not self.forces:
            self.forces = list(enumerate(spec.forces))
        if not self.walls:
            self.walls = list(spec.walls)

    def force_names(self) -> set[str]:
        return {f.name for _, f in self.forces if f.name}

    def spring_names(self) -> set[str]:
        return {f.name for _, f in self.forces if f.name and isinstance(f, S.SpringSpec)}

    def create(self, event, order: int, x: np.ndarray, v: np.ndarray):
        """Add the event's particle or group to the state (x, v); return the grown state and the
        new rows."""
        b = self.builder
        if (event.particle is None) == (event.generator is None):
            raise _TimelineError("a create event needs exactly one of 'particle' or 'generator'")
        first, blocks = len(b.names), len(b.x)
        path = ("events", order)
        if event.particle is not None:
            b.add_particle(event.particle, path + ("particle",))
        else:
            b.add_generator(event.generator, path + ("generator",))
        # Only the blocks just added: joining all of them at every create would be quadratic.
        new_x = np.concatenate(b.x[blocks:])
        new_v = np.concatenate(b.v[blocks:])
        self.x0 = np.concatenate([self.x0, new_x])
        self.mass = np.concatenate([self.mass, *b.mass[blocks:]])
        self.fixed = np.concatenate([self.fixed, *b.fixed[blocks:]])
        if event.generator is not None:
            b.pin_group(event.generator, path + ("generator",), self.names, self.fixed)
        rows = np.arange(first, len(b.names))
        return np.concatenate([x, new_x]), np.concatenate([v, new_v]), rows

    def system(self, x: np.ndarray, v: np.ndarray, previous=None):
        """A ParticleSystem of this world with state (x, v) at ``previous.time`` (the system it
        replaces; time 0 without one); resting contacts carry over."""
        from pbmsim.engine.walls_build import build_walls
        from pbmsim.engine.forces.mouse import MouseSprings
        from pbmsim.engine.forces_build import build_forces
        from pbmsim.engine.system import ParticleSystem

        b = self.builder
        extra = []
        if self.drags:
            extra.append(MouseSprings(
                [resolve_one(d.particle, self.names) for d in self.drags],
                [d.ks for d in self.drags],
                [d.kd for d in self.drags],
                [(np.array([k.t for k in d.path]), np.array([k.x for k in d.path], float)) for d in self.drags],
                since=previous.time if previous is not None else 0.0,
            ))
        entries = [(i, f) for i, f in self.forces if not (f.name and f.name in self.disabled)]
        # Every problem the world can have was reported by the dry run at build time; one left on
        # the builder now would only make later rebuilds drop the walls (see `build_walls`).
        known = len(b.problems)
        forces, _ = build_forces(b, self.names, self.x0, self.mass, self.fixed, entries=entries, extra=extra)
        walls = build_walls(b, self.names, x, self.fixed, specs=self.walls, sides=False)
        del b.problems[known:]
        if walls is not None and previous is not None and previous.walls is not None:
            kept = previous.walls.contact.shape[1]  # layouts only append: old rows keep their place
            walls.contact[:, :kept] = previous.walls.contact & ~self.fixed[None, :kept]
        return ParticleSystem(
            names=b.names, x=x, v=v, mass=self.mass, fixed=self.fixed.copy(), forces=forces, walls=walls
        )


@dataclass(frozen=True)
class Change:
    """One thing that happens at a time: an event of the file, or a drag starting or ending."""

    t: float
    order: int
    event: object
    what: str  # the event's kind, or "drag start" / "drag end"


class Timeline:
    def __init__(self, world: World, changes: list[Change]):
        self.world = world
        self.changes = sorted(changes, key=lambda c: (c.t, c.order))
        self._due: dict[float, list[Change]] = {}
        for change in self.changes:
            self._due.setdefault(change.t, []).append(change)
        # ṗ jumps at a drag's path keys: the run lands on them too (nothing is due, the system is
        # rebuilt), so that no step straddles one.
        self._keys = {k.t for c in self.changes if c.what == "drag start" for k in c.event.path
                      if c.event.start < k.t < c.event.until}

    @property
    def times(self) -> list[float]:
        """Every time the run lands on and rebuilds the system at [s]."""
        return sorted(self._keys.union(self._due))

    def due(self, t: float) -> list[Change]:
        return list(self._due.get(t, ()))

    @classmethod
    def checked(cls, world: World) -> "Timeline":
        """The timeline of the world's scene; problems go to the builder with positions."""
        b = world.builder
        spec = b.spec
        changes = []
        for i, event in enumerate(spec.events):
            path = ("events", i)
            if isinstance(event, S.DragEvent):
                if event.until <= event.start:
                    b.problem(path + ("until",), f"'until' ({event.until:g} s) must come after 'from' ({event.start:g} s)")
                keys = [k.t for k in event.path]
                if any(t1 <= t0 for t0, t1 in zip(keys, keys[1:])):
                    b.problem(path + ("path",), "the path keys' times must increase")
                for k, key in enumerate(event.path):
                    b.vector(key.x, path + ("path", k, "x"))
                changes += [Change(event.start, i, event, "drag start"), Change(event.until, i, event, "drag end")]
                times = [("from", event.start), ("until", event.until)]
            else:
                changes.append(Change(event.at, i, event, event.kind))
                times = [("at", event.at)]
            for key, t in times:
                if t > spec.duration:
                    b.problem(path + (key,), f"the event is at {t:g} s, after the run ends (duration {spec.duration:g} s); move it or remove it")
        timeline = cls(world, changes)
        timeline._dry_run()
        return timeline

    def _dry_run(self) -> None:
        """Apply every change to a copy of the world, recording problems instead of failing."""
        from copy import deepcopy

        original = self.world.builder
        b = deepcopy(original)  # a create adds particles to the builder: keep the real one as it is
        known = len(b.problems)
        try:
            self._replay(b)
        finally:
            original.problems.extend(b.problems[known:])

    def _replay(self, b) -> None:
        world = World(builder=b, names=Names(index=b.index, groups=b.groups), x0=self.world.x0,
                      mass=self.world.mass, fixed=self.world.fixed.copy())
        x = world.x0.copy()
        v = np.zeros_like(x)
        self.created_at = self._check_creations(b)
        dragging: dict[int, float] = {}
        known = np.ones(len(x), bool)  # rows whose position the dry run knows: all at t = 0
        now = 0.0
        for change in self.changes:
            path = ("events", change.order)
            if change.t > now:  # time passes: only nailed particles are still where they were
                known &= world.fixed
                now = change.t
            try:
                if change.what == "drag start":
                    i = resolve_one(change.event.particle, world.names)
                    if i in dragging:
                        b.problem(path + ("particle",), f"'{shown(change.event.particle, 60)}' is already dragged until {dragging[i]:g} s; drags of one particle must not overlap")
                    dragging[i] = change.event.until
                elif change.what == "drag end":
                    dragging.pop(resolve_one(change.event.particle, world.names), None)
                _, x, v = self.apply(change, world, x, v, check=True)
                known = np.concatenate([known, np.ones(len(x) - len(known), bool)])  # created rows
                if change.what == "nail" and change.event.point is not None:
                    known[_select(change.event.particle, world.names)] = True
                if change.what == "set":
                    self._check_set(b, world, change)
                if change.what in ("create", "set", "release"):
                    self._check_free_side(b, world, x, known, change)
            except (SelectorError, _TimelineError) as exc:
                key = exc.key if isinstance(exc, _TimelineError) and exc.key else _selector_key(change.event)
                where = path + (key if isinstance(key, tuple) else (key,))
                b.problem(where, str(exc) + self._created_later(str(exc), change.t))

    def _check_set(self, b, world: World, change: Change) -> None:
        """Build the entry a `set` changed as the run will (the checks that need the scene: vector
        lengths against dim, selectors, spring ends, expressions, a wall's normal), and report what
        is wrong at the event's values."""
        from pbmsim.engine.walls_build import build_walls
        from pbmsim.engine.forces_build import build_forces

        event = change.event
        known = len(b.problems)
        forces = [(i, f) for i, f in world.forces if f.name == event.target]
        walls = [w for w in world.walls if w.name == event.target]
        if forces:
            build_forces(b, world.names, world.x0, world.mass, world.fixed, entries=forces, generated=False)
        elif walls:
            build_walls(b, world.names, world.x0, world.fixed, specs=walls, sides=False)
        found = list(dict.fromkeys(p.message for p in b.problems[known:]))
        del b.problems[known:]
        what = "force" if forces else "wall"
        for message in found:
            # At the value that made it wrong when the message names it, else at `values`.
            keys = [k for k in event.values if f"'{k}'" in message or f"in '{k}'" in message]
            where = ("events", change.order, "values") + ((keys[0],) if keys else ())
            b.problem(where, f"with these values the {what} '{event.target}' is not valid: {message}"
                             + self._created_later(message, change.t))

    def _check_free_side(self, b, world: World, x: np.ndarray, known: np.ndarray, change: Change) -> None:
        """After a create, a `set` or a release: every particle whose position is ``known`` must
        be on the free side of every wall that stops it."""
        if not world.walls:
            return
        walls, behind = _behind_walls(world, x)
        what = {"create": "would be created", "set": "would be left", "release": "would be released"}[change.what]
        todo = {"create": "move it to the free side",
                "set": "move the wall so that the particle stays on its free side",
                "release": "nail it on the free side first (a nail with `point`), or move the wall"}[change.what]
        key = {"create": (), "set": ("values",), "release": ("particle",)}[change.what]
        for w, i, d in behind:
            if known[i]:
                b.problem(("events", change.order) + key,
                          f"'{b.names[i]}' {what} behind wall '{walls.names[w]}' ({d:.6g} m) at {change.t:g} s; {todo}")

    def _check_creations(self, b) -> dict[str, float]:
        """name -> creation time of every create with exactly one of particle or generator (the
        replay reports the others)."""
        return {(c.event.particle or c.event.generator).name: c.t for c in self.changes
                if c.what == "create" and (c.event.particle is None) != (c.event.generator is None)}

    def _created_later(self, message: str, t: float) -> str:
        for name, when in getattr(self, "created_at", {}).items():
            if f"'{name}'" in message and when > t:
                return f"; '{name}' is created only at {when:g} s"
        return ""

    def apply(self, change: Change, world: World, x: np.ndarray, v: np.ndarray, *, check: bool = False):
        """Apply one change to ``world`` and the state (x, v); return (log record, x, v) — new
        arrays when particles were created, else the same arrays changed in place."""
        event = change.event
        names = world.names
        kind = change.what
        record: dict = {"kind": kind.replace(" ", "_")}
        if kind == "create":
            x, v, rows = world.create(event, change.order, x, v)
            record.update(particles=names_of(world.builder.names, rows), rows=[int(r) for r in rows])
            return record, x, v
        if kind == "attach":
            if event.spring in world.force_names():
                raise _TimelineError(f"a force or spring named '{event.spring}' already exists", "spring")
            a, c = resolve_one(event.a, names), resolve_one(event.b, names)
            if a == c:
                raise _TimelineError(f"a spring joins '{shown(event.a, 60)}' to itself; give two different particles", "b")
            rest = event.rest if event.rest is not None else math.sqrt(np.add.reduce((x[a] - x[c]) ** 2))
            spring = S.SpringSpec(type="spring", name=event.spring, a=event.a, b=event.b, ks=event.ks, kd=event.kd, rest=rest)
            world.forces.append((-1, spring))
            labels = world.builder.names
            record.update(spring=event.spring, a=labels[a], b=labels[c], rows=[a, c], rest=rest)
        elif kind == "detach":
            if event.spring not in world.spring_names():
                known = sorted(world.spring_names())
                raise _TimelineError(
                    f"no spring named '{event.spring}' exists at {event.at:g} s{did_you_mean(event.spring, known)}"
                    f"; springs then: {', '.join(known) or 'none'}", "spring")
            world.forces = [(i, f) for i, f in world.forces if f.name != event.spring]
            record.update(spring=event.spring)
        elif kind in ("nail", "release"):
            rows = _select(event.particle, names)
            if kind == "nail":
                if event.point is not None:
                    if len(rows) != 1:
                        raise _TimelineError("'point' needs exactly one particle to nail", "point")
                    x[rows[0]] = world.builder.vector(event.point, ("events", change.order, "point"))
                v[rows] = 0.0
                world.fixed[rows] = True
            else:
                loose = [int(r) for r in rows if not world.fixed[r]]
                if loose and check:
                    raise _TimelineError(f"'{world.builder.names[loose[0]]}' is not nailed at {event.at:g} s; only nailed particles can be released", "particle")
                world.fixed[rows] = False
                if event.v is not None:
                    v[rows] = world.builder.vector(event.v, ("events", change.order, "v"))
            record.update(particles=names_of(world.builder.names, rows), rows=[int(r) for r in rows])
        elif kind in ("enable", "disable"):
            if event.force not in world.force_names():
                known = sorted(world.force_names())
                raise _TimelineError(f"no force named '{event.force}'{did_you_mean(event.force, known)}; named forces: {', '.join(known) or 'none'}", "force")
            (world.disabled.discard if kind == "enable" else world.disabled.add)(event.force)
            record.update(force=event.force)
        elif kind == "set":
            _set(world, event, change.order)
            record.update(target=event.target, values={k: _plain(v_) for k, v_ in event.values.items()})
        elif kind == "drag start":
            world.drags.append(event)
            record.update(particle=event.particle, rows=[resolve_one(event.particle, names)])
        elif kind == "drag end":
            world.drags = [d for d in world.drags if d is not event]
            record.update(particle=event.particle)
        if kind in ("set", "release") and world.walls and not check:
            projected = _project_onto_walls(world, x, v)
            if projected:
                record.update(projected=names_of(world.builder.names, projected))
        return record, x, v


class _TimelineError(ValueError):
    def __init__(self, message: str, key: str | None = None):
        super().__init__(message)
        self.key = key


def _behind_walls(world: World, x: np.ndarray):
    """The world's walls as built, and (wall, row, distance [m]) for every particle behind one
    that stops it, by more than the wall's ε."""
    from pbmsim.engine.walls_build import build_walls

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


def _project_onto_walls(world: World, x: np.ndarray, v: np.ndarray) -> list[int]:
    """Put every particle an event left behind a wall onto its plane, without velocity into it
    (in place); return the rows moved. A particle behind two walls (a corner) is put back onto
    each in turn."""
    moved: list[int] = []
    for _ in range(len(world.walls)):
        walls, behind = _behind_walls(world, x)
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


def _select(selection, names: Names) -> np.ndarray:
    items = [selection] if isinstance(selection, str) else selection
    if not items:
        raise _TimelineError("'particle' is an empty list; give at least one particle", "particle")
    return np.unique(np.concatenate([resolve(text, names) for text in items]))


def _selector_key(event) -> tuple:
    return next(((key,) for key in ("particle", "a", "b") if hasattr(event, key)), ())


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
            raise _TimelineError(f"'{key}' cannot be changed by `set`; change parameters only", "values")
    for k, (i, force) in enumerate(world.forces):
        if force.name == event.target:
            world.forces[k] = (i, _revalidated(force, event.values))
            return
    for k, wall in enumerate(world.walls):
        if wall.name == event.target:
            new = _revalidated(wall, event.values)
            if not any(new.normal):
                raise _TimelineError("the wall normal would be zero; give a direction", "values")
            world.walls[k] = new
            return
    known = sorted(world.force_names() | {w.name for w in world.walls if w.name})
    raise _TimelineError(f"no force or wall named '{event.target}'{did_you_mean(event.target, known)}; named: {', '.join(known) or 'none'}", "target")


def _revalidated(model, values: dict):
    from pbmsim.scene.messages import first_mistake

    data = {**model.model_dump(by_alias=True, exclude_defaults=False), **values}
    try:
        return type(model).model_validate(data)
    except ValidationError as exc:
        loc, message = first_mistake(exc, type(model), data)
        where = ".".join(shown(p, 64) for p in loc)
        key = ("values", loc[0]) if loc and loc[0] in values else "values"
        raise _TimelineError(f"the new value of '{where}' is not valid: {message}", key) from None
