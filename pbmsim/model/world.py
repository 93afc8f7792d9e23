"""The world of a scene with a timeline: what events may change (the particles' masses and
nails, the forces in effect, the walls, the active drags), and the ``ParticleSystem`` rebuilt
from it after every event, carrying the state over."""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from pbmsim.scene import spec as S
from pbmsim.scene.selectors import Names, resolve_one



class TimelineError(ValueError):
    """An event that cannot be applied; ``key`` names the event's field at fault, if any."""

    def __init__(self, message: str, key: str | None = None):
        super().__init__(message)
        self.key = key

@dataclass
class World:
    """What events may change, and everything needed to rebuild the system from it."""

    builder: object  # the scene's SceneLayout (pbmsim/model/layout.py) after the particles were laid out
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

    def for_run(self) -> "World":
        """A copy for one run to change (events change the world as the run applies them), whose
        builder is in run mode: the scene was checked whole, so nothing is counted or collected."""
        world = copy.deepcopy(self)
        world.builder.running = True
        return world

    def force_names(self) -> set[str]:
        return {f.name for _, f in self.forces if f.name}

    def spring_names(self) -> set[str]:
        return {f.name for _, f in self.forces if f.name and isinstance(f, S.SpringSpec)}

    def create(self, event, order: int, x: np.ndarray, v: np.ndarray):
        """Add the event's particle or group to the state (x, v); return the grown state and the
        new rows."""
        b = self.builder
        if (event.particle is None) == (event.generator is None):
            raise TimelineError("a create event needs exactly one of 'particle' or 'generator'")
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
        from pbmsim.model.walls_build import build_walls
        from pbmsim.engine.forces.mouse import MouseSprings
        from pbmsim.model.forces_build import build_forces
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
        forces, _ = build_forces(b, self.names, self.x0, self.mass, self.fixed, entries=entries, extra=extra)
        walls = build_walls(b, self.names, x, self.fixed, specs=self.walls, sides=False)
        if walls is not None and previous is not None and previous.walls is not None:
            kept = previous.walls.contact.shape[1]  # layouts only append: old rows keep their place
            walls.contact[:, :kept] = previous.walls.contact & ~self.fixed[None, :kept]
        return ParticleSystem(
            names=b.names, x=x, v=v, mass=self.mass, fixed=self.fixed.copy(), forces=forces, walls=walls
        )
