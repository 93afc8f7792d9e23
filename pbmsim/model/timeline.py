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

What each event does is in pbmsim/model/events.py; the world it changes, and the system rebuilt
from it, in pbmsim/model/world.py.
"""

from __future__ import annotations

import numpy as np

from pbmsim.model import events
from pbmsim.model.events import Change, behind_walls, select_rows
from pbmsim.model.world import TimelineError
from pbmsim.model.world import World
from pbmsim.errors import shown
from pbmsim.scene import spec as S
from pbmsim.scene.selectors import Names, SelectorError, resolve_one

__all__ = ["Change", "Timeline", "World"]


class Timeline:
    """The scene's changes in the order the run applies them (by time, then file order), the
    times it must land on, and the world they change."""

    def __init__(self, world: World, changes: list[Change]):
        self.world = world
        self.changes = sorted(changes, key=lambda c: (c.t, c.order))
        self._due: dict[float, list[Change]] = {}
        #: name -> creation time of what `create` events make (known after the dry run).
        self.created_at: dict[str, float] = {}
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
        """The changes due at exactly ``t``, in the order they are applied."""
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
                    known[select_rows(change.event.particle, world.names)] = True
                if change.what == "set":
                    self._check_set(b, world, change)
                if change.what in ("create", "set", "release"):
                    self._check_free_side(b, world, x, known, change)
            except (SelectorError, TimelineError) as exc:
                key = exc.key if isinstance(exc, TimelineError) and exc.key else _selector_key(change.event)
                where = path + (key if isinstance(key, tuple) else (key,))
                b.problem(where, str(exc) + self._created_later(str(exc), change.t))

    def _check_set(self, b, world: World, change: Change) -> None:
        """Build the entry a `set` changed as the run will (the checks that need the scene: vector
        lengths against dim, selectors, spring ends, expressions, a wall's normal), and report what
        is wrong at the event's values."""
        from pbmsim.model.walls_build import build_walls
        from pbmsim.model.forces_build import build_forces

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
        walls, behind = behind_walls(world, x)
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
        for name, when in self.created_at.items():
            if f"'{name}'" in message and when > t:
                return f"; '{name}' is created only at {when:g} s"
        return ""

    def apply_due(self, t: float, world: World, previous, x: np.ndarray, v: np.ndarray):
        """Apply every change due at ``t`` [s] to ``world`` and the state (x, v) [m, m/s] of the
        system ``previous``; return (their log records, the system rebuilt from the world, at t)."""
        records = []
        for change in self.due(t):
            record, x, v = self.apply(change, world, x, v)
            records.append(record)
        system = world.system(x, v, previous)
        system.time = t
        return records, system

    def apply(self, change: Change, world: World, x: np.ndarray, v: np.ndarray, *, check: bool = False):
        """Apply one change to ``world`` and the state (x, v); return (log record, x, v) — new
        arrays when particles were created, else the same arrays changed in place."""
        return events.apply(change, world, x, v, check=check)


def _selector_key(event) -> tuple:
    return next(((key,) for key in ("particle", "a", "b") if hasattr(event, key)), ())

