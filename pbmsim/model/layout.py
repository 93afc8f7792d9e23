"""The particles of a scene laid out as arrays: its particles and generators (chains, grids) with
their springs and pins, in file order; the timeline's `create` events append to them."""

from __future__ import annotations

import numpy as np

from pbmsim.limits import count_text, how_to_raise
from pbmsim.errors import SceneError, shown
from pbmsim.model.checks import SceneChecks
from pbmsim.scene import spec as S
from pbmsim.scene.scene_file import Scene
from pbmsim.scene.selectors import Group, Names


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


class SceneLayout(SceneChecks):
    """The scene's particle rows as they are laid out (names, positions, velocities, masses,
    nails, groups) and its generated springs, checked as they go."""

    def __init__(self, scene: Scene):
        super().__init__(scene)
        self.index: dict[str, int] = {}
        self.groups: dict[str, Group] = {}
        self.x: list[np.ndarray] = []
        self.v: list[np.ndarray] = []
        self.mass: list[np.ndarray] = []
        self.fixed: list[np.ndarray] = []
        self.springs: list[tuple] = []  # (a, b, ks, kd, rest or None) arrays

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
