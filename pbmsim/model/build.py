"""Build a validated scene into a ``Model``: only what the scene uses, checked as a whole.

The pydantic spec checks each value on its own; here the checks that need the whole scene are
made, each reported at its position: vector lengths against ``dim``, unique names, selectors that
name real particles ("did you mean"), springs between distinct particles, nails without
velocity, expressions. All problems are collected and raised together.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from pbmsim.model.walls_build import build_walls
from pbmsim.engine.time_grid import frames_problem, scene_steps_problem

from pbmsim.errors import Position, Problem, SceneError, SimulationFailure, shown
from pbmsim.limits import capped, count_text, how_to_raise
from pbmsim.scene.scene_file import Scene
from pbmsim.scene.selectors import Group, Names, SelectorError, resolve, resolve_one
from pbmsim.scene import spec as S

if TYPE_CHECKING:  # imported lazily at run time: building must not pay for what it does not use
    from pbmsim.engine.system import ParticleSystem
    from pbmsim.model.timeline import Timeline


def generator_size(g) -> int:
    return g.n if isinstance(g, S.ChainSpec) else g.nx * g.ny


def generator_springs(g) -> int:
    """How many springs a generator makes (known before anything is laid out)."""
    if isinstance(g, S.ChainSpec):
        return g.n - 1
    nx, ny = g.nx, g.ny
    count = 0
    if g.structural is not False:
        count += (nx - 1) * ny + nx * (ny - 1)
    if g.shear is not False:
        count += 2 * (nx - 1) * (ny - 1)
    if g.bend is not False:
        count += max(nx - 2, 0) * ny + nx * max(ny - 2, 0)
    return count


@dataclass(frozen=True)
class Model:
    """A scene ready to run: the system plus the names that map rows to particles, and the
    timeline (None when the scene has no events). A run never changes it: it steps a copy of the
    system (``ParticleSystem.for_run``) and of the timeline's world (``World.for_run``)."""

    scene: Scene
    system: "ParticleSystem"
    names: Names
    spring_count: int
    timeline: "Timeline | None" = None


class _Builder:
    def __init__(self, scene: Scene):
        self.scene = scene
        self.spec = scene.spec
        self.d = self.spec.dim
        self.problems: list[Problem] = []
        self.names: list[str] = []
        self.index: dict[str, int] = {}
        self.groups: dict[str, Group] = {}
        self.declared: dict[str, tuple] = {}
        self.x: list[np.ndarray] = []
        self.v: list[np.ndarray] = []
        self.mass: list[np.ndarray] = []
        self.fixed: list[np.ndarray] = []
        self.springs: list[tuple] = []  # (a, b, ks, kd, rest or None) arrays
        #: Bounds that keep a hostile scene from exhausting memory or time (``pbmsim.limits``).
        self.limits = scene.limits
        # Particle indices picked by selectors so far: each `applies_to`, pin and event selection
        # costs time and memory in proportion to what it picks (the limit `selected`).
        self.selected = 0
        #: True while a run applies the timeline (``World.for_run``): the scene was checked whole by
        #: then, so selections are not counted again and a problem is a failure of the run.
        self.running = False

    # -- helpers -------------------------------------------------------------------------------

    def at(self, *path) -> Position:
        return self.scene.position(*path)

    def problem(self, path: tuple, message: str) -> None:
        if self.running:  # the timeline's check at build time reports everything a change can meet
            raise SimulationFailure(reason=f"{self.at(*path)}: {message} (found only while running: please report "
                                           "this scene as a bug)")
        self.problems.append(Problem(self.at(*path), message))

    def vector(self, value, path: tuple) -> np.ndarray | None:
        if value is None:
            return None
        if len(value) != self.d:
            self.problem(path, f"'{path[-1]}' must have {self.d} components (the scene's dim); got {len(value)}")
            return np.full(self.d, np.nan)  # reported once: NaN passes no further check
        return np.array(value, dtype=np.float64)

    def declare(self, name: str, path: tuple) -> bool:
        if name in self.declared:
            first = self.at(*self.declared[name])
            self.problem(path, f"the name '{name}' is already used (line {first.line}); names must be unique")
            return False
        self.declared[name] = path
        return True

    def select(self, selection, path: tuple, names: Names) -> np.ndarray:
        items = [selection] if isinstance(selection, str) else list(selection)
        # A mask, not a sort: many overlapping selectors stay cheap. One entry per row (a name
        # given twice, already reported, leaves fewer names than rows).
        mask = np.zeros(max(len(self.names), names.count), bool)
        for k, text in enumerate(items):
            where = path if isinstance(selection, str) else path + (k,)
            try:
                picked = resolve(text, names)
            except SelectorError as exc:
                self.problem(where, str(exc))
                continue
            self.selected += 0 if self.running else len(picked)
            if self.selected > self.limits.selected:
                raise SceneError([*self.problems, Problem(self.at(*where), (
                    f"the scene's selectors pick more than {self.limits.selected:,} particles in all; select "
                    "each group once (e.g. `rope` or `*`) instead of many overlapping selectors, "
                    f"or {how_to_raise('selected')}"))])
            mask[picked] = True
        return np.flatnonzero(mask)

    def one(self, text: str, path: tuple, names: Names) -> int | None:
        try:
            return resolve_one(text, names)
        except SelectorError as exc:
            self.problem(path, str(exc))
            return None

    # -- particles and generators --------------------------------------------------------------

    def check_size(self) -> None:
        """Refuse a scene beyond the particle or spring limit before laying anything out, counting
        what its generators and `create` events will make."""
        spec = self.spec
        made = [(("particles",), len(spec.particles), 0)]
        made += [(("generators", i), generator_size(g), generator_springs(g)) for i, g in enumerate(spec.generators)]
        made += [(("forces",), 0, sum(isinstance(f, S.SpringSpec) for f in spec.forces))]
        for i, event in enumerate(spec.events):
            if isinstance(event, S.CreateEvent) and event.generator is not None:
                g = event.generator
                made.append((("events", i, "generator"), generator_size(g), generator_springs(g)))
            elif isinstance(event, S.CreateEvent):
                made.append((("events", i, "particle"), 1, 0))
            elif isinstance(event, S.AttachEvent):
                made.append((("events", i), 0, 1))
        for which, column in (("particles", 1), ("springs", 2)):
            limit = getattr(self.limits, which)
            total = sum(entry[column] for entry in made)
            if total <= limit:
                continue
            path, *counts = max(made, key=lambda entry: entry[column])
            biggest = counts[column - 1]
            if path[0] in ("generators", "events") and biggest > limit:
                g = spec.generators[path[1]] if path[0] == "generators" else spec.events[path[1]].generator
                key = "n" if isinstance(g, S.ChainSpec) else ("nx" if g.nx >= g.ny else "ny")
                raise SceneError.at(self.at(*path, key), (
                    f"the {g.type} '{g.name}' makes {count_text(biggest)} {which}; the limit is {limit:,} "
                    f"per scene: make '{key}' smaller, or {how_to_raise(which)}"))
            raise SceneError.at(self.at(*path), (
                f"the scene makes {count_text(total)} {which} in all (with those its events create); the limit "
                f"is {limit:,}: use fewer or smaller generators, or {how_to_raise(which)}"))

    def add_particles(self) -> None:
        self.check_size()
        for i, p in enumerate(self.spec.particles):
            self.add_particle(p, ("particles", i))
        for i, g in enumerate(self.spec.generators):
            self.add_generator(g, ("generators", i))

    def add_particle(self, p: S.ParticleSpec, path: tuple) -> None:
        """Append one particle (also used by the timeline's `create`)."""
        default_mass = self.spec.defaults.mass
        self.declare(p.name, path + ("name",))
        x = self.vector(p.x, path + ("x",))
        v = self.vector(p.v, path + ("v",))
        if v is None:
            v = np.zeros(self.d)
        if p.fixed and np.any(v != 0):
            self.problem(path + ("v",), f"'{p.name}' is fixed (a nail) and cannot have a velocity; remove 'v' or 'fixed'")
        self.index[p.name] = len(self.names)
        self.names.append(p.name)
        self.x.append(x[None, :])
        self.v.append(v[None, :])
        self.mass.append(np.array([p.mass or default_mass]))
        self.fixed.append(np.array([p.fixed]))

    def add_generator(self, g, path: tuple) -> None:
        """Append a generator's group and its springs (also used by the timeline's `create`)."""
        self.declare(g.name, path + ("name",))
        start = len(self.names)
        if isinstance(g, S.ChainSpec):
            self.add_chain(g, path, start)
        else:
            self.add_grid(g, path, start)

    def _group(self, name: str, shape: tuple[int, ...], x: np.ndarray, mass: float, labels) -> None:
        start = len(self.names)
        self.groups[name] = Group(start, shape)
        for offset, label in enumerate(labels):
            self.index[label] = start + offset
        self.names.extend(labels)
        count = x.shape[0]
        self.x.append(x)
        self.v.append(np.zeros_like(x))
        self.mass.append(np.full(count, mass))
        self.fixed.append(np.zeros(count, bool))

    def add_chain(self, g: S.ChainSpec, path: tuple, start: int) -> None:
        a = self.vector(g.start, path + ("start",))
        b = self.vector(g.end, path + ("end",))
        s = np.linspace(0.0, 1.0, g.n)[:, None]
        x = a + s * (b - a)
        self._group(g.name, (g.n,), x, g.mass or self.spec.defaults.mass, [f"{g.name}[{i}]" for i in range(g.n)])
        idx = np.arange(start, start + g.n)
        self.spring_set(idx[:-1], idx[1:], g.ks, g.kd, g.rest)

    def add_grid(self, g: S.GridSpec, path: tuple, start: int) -> None:
        o = self.vector(g.origin, path + ("origin",))
        ui = self.vector(g.along_i, path + ("along_i",))
        uj = self.vector(g.along_j, path + ("along_j",))
        si = np.linspace(0.0, 1.0, g.nx)[:, None, None]
        sj = np.linspace(0.0, 1.0, g.ny)[None, :, None]
        x = (o + si * ui + sj * uj).reshape(-1, self.d)
        labels = [f"{g.name}[{i},{j}]" for i in range(g.nx) for j in range(g.ny)]
        self._group(g.name, (g.nx, g.ny), x, g.mass or self.spec.defaults.mass, labels)
        grid = start + np.arange(g.nx * g.ny).reshape(g.nx, g.ny)
        pairs = {
            "structural": [(grid[:-1, :], grid[1:, :]), (grid[:, :-1], grid[:, 1:])],
            "shear": [(grid[:-1, :-1], grid[1:, 1:]), (grid[1:, :-1], grid[:-1, 1:])],
            "bend": [(grid[:-2, :], grid[2:, :]), (grid[:, :-2], grid[:, 2:])],
        }
        for family, choice in (("structural", g.structural), ("shear", g.shear), ("bend", g.bend)):
            if choice is False:
                continue
            params = choice if isinstance(choice, S.SpringParamsSpec) else S.SpringParamsSpec()
            a = np.concatenate([p[0].ravel() for p in pairs[family]])
            b = np.concatenate([p[1].ravel() for p in pairs[family]])
            self.spring_set(a, b, params.ks, params.kd, None)

    def spring_set(self, a, b, ks, kd, rest) -> None:
        defaults = self.spec.defaults.spring
        count = len(a)
        self.springs.append((
            np.asarray(a, np.int64),
            np.asarray(b, np.int64),
            np.full(count, defaults.ks if ks is None else ks),
            np.full(count, defaults.kd if kd is None else kd),
            None if rest is None else np.full(count, rest),
        ))

    def apply_pins(self, names: Names, fixed: np.ndarray) -> None:
        for i, g in enumerate(self.spec.generators):
            self.pin_group(g, ("generators", i), names, fixed)

    def pin_group(self, g, path: tuple, names: Names, fixed: np.ndarray) -> None:
        """Nail the members a generator's `pin` lists."""
        first, size = self.groups[g.name].start, self.groups[g.name].size
        for k, text in enumerate(g.pin):
            picked = self.select(text, path + ("pin", k), names)
            if np.any((picked < first) | (picked >= first + size)):  # members are rows first … first+size-1
                self.problem(path + ("pin", k), f"'{shown(text, 60)}' is not a member of '{g.name}'; pin its own particles, e.g. {g.name}[0]")
            fixed[picked] = True


def build(scene: Scene) -> Model:
    """Build ``scene`` into a system ready for a solver; raise SceneError with every problem."""
    # Valid but absurd numbers (a mass of 1e308 under gravity) overflow here; as in the run loop,
    # a non-finite value is reported by the first step with a name, not by numpy warnings.
    with np.errstate(all="ignore"):
        return _build(scene)


def _build(scene: Scene) -> Model:
    from pbmsim.model.forces_build import build_forces
    from pbmsim.engine.system import ParticleSystem

    b = _Builder(scene)
    if not scene.spec.particles and not scene.spec.generators:
        raise SceneError.at(scene.position(), "the scene has no particles; add `particles:` or `generators:`")
    b.add_particles()
    names = Names(index=b.index, groups=b.groups)
    x = np.concatenate(b.x) if b.x else np.zeros((0, b.d))
    v = np.concatenate(b.v)
    mass = np.concatenate(b.mass)
    fixed = np.concatenate(b.fixed)
    b.apply_pins(names, fixed)
    forces, spring_count = build_forces(b, names, x, mass, fixed)
    walls = build_walls(b, names, x, fixed)
    _check_solver(b)
    too_many = frames_problem(scene.spec.duration, scene.spec.output.interval, b.limits)
    if too_many:
        b.problem(("output", "interval"), too_many)
    too_long = scene_steps_problem(scene.spec, b.limits)
    if too_long:
        b.problem(("solver", "dt"), too_long)
    timeline = None
    if scene.spec.events and not b.problems:
        from pbmsim.model.timeline import Timeline, World

        world = World(builder=b, names=names, x0=x, mass=mass, fixed=fixed.copy())
        timeline = Timeline.checked(world)
    if b.problems:
        raise SceneError(capped(list(dict.fromkeys(b.problems)), b.limits.problems))  # one message per mistake
    system = ParticleSystem(names=b.names, x=x, v=v, mass=mass, fixed=fixed, forces=forces, walls=walls)
    return Model(scene=scene, system=system, names=names, spring_count=spring_count, timeline=timeline)


def _check_solver(b: _Builder) -> None:
    from pbmsim.solvers import ADAPTIVE

    solver = b.spec.solver
    if solver.method in ADAPTIVE:
        if solver.dt is not None:
            b.problem(("solver", "dt"), f"'{solver.method}' is adaptive and takes rtol and atol, not dt; remove 'dt'")
    elif solver.dt is None:
        b.problem(("solver",), f"'{solver.method}' is a fixed-step method and needs 'dt' [s]; add e.g. dt: 0.001")
