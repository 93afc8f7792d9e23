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

from pbmsim.errors import SceneError
from pbmsim.limits import capped
from pbmsim.model.layout import SceneLayout
from pbmsim.scene.scene_file import Scene
from pbmsim.scene.selectors import Names

if TYPE_CHECKING:  # imported lazily at run time: building must not pay for what it does not use
    from pbmsim.engine.system import ParticleSystem
    from pbmsim.model.timeline import Timeline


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

    def __repr__(self) -> str:
        events = 0 if self.timeline is None else len(self.timeline.changes)
        return (f"<Model {self.scene.spec.name!r}: {self.system.n_particles} particles in {self.system.space_dim}-D, "
                f"{self.spring_count} springs, {len(self.system.forces)} force types, {events} timeline changes>")


def build(scene: Scene) -> Model:
    """Build ``scene`` into a system ready for a solver; raise SceneError with every problem."""
    # Valid but absurd numbers (a mass of 1e308 under gravity) overflow here; as in the run loop,
    # a non-finite value is reported by the first step with a name, not by numpy warnings.
    with np.errstate(all="ignore"):
        return _build(scene)


def _build(scene: Scene) -> Model:
    from pbmsim.model.forces_build import build_forces
    from pbmsim.engine.system import ParticleSystem

    b = SceneLayout(scene)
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


def _check_solver(b: SceneLayout) -> None:
    from pbmsim.solvers import ADAPTIVE

    solver = b.spec.solver
    if solver.method in ADAPTIVE:
        if solver.dt is not None:
            b.problem(("solver", "dt"), f"'{solver.method}' is adaptive and takes rtol and atol, not dt; remove 'dt'")
    elif solver.dt is None:
        b.problem(("solver",), f"'{solver.method}' is a fixed-step method and needs 'dt' [s]; add e.g. dt: 0.001")
