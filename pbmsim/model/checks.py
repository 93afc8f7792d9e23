"""The whole-scene checks of building a model: every problem at its position in the scene file."""

from __future__ import annotations

import numpy as np

from pbmsim.errors import Position, Problem, SceneError, SimulationFailure
from pbmsim.limits import how_to_raise
from pbmsim.scene.scene_file import Scene
from pbmsim.scene.selectors import Names, SelectorError, resolve, resolve_one


class SceneChecks:
    """The checks that need the whole scene, each problem recorded at its position in the file
    (or, while a run applies the timeline, a failure of the run): vectors against ``dim``, unique
    names, selectors that name real particles."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.spec = scene.spec
        self.d = self.spec.dim
        self.problems: list[Problem] = []
        #: The names of the particle rows laid out so far (``layout.SceneLayout`` appends them).
        self.names: list[str] = []
        self.declared: dict[str, tuple] = {}
        #: Bounds that keep a hostile scene from exhausting memory or time (``pbmsim.limits``).
        self.limits = scene.limits
        # Particle indices picked by selectors so far: each `applies_to`, pin and event selection
        # costs time and memory in proportion to what it picks (the limit `selected`).
        self.selected = 0
        #: True while a run applies the timeline (``World.for_run``): the scene was checked whole by
        #: then, so selections are not counted again and a problem is a failure of the run.
        self.running = False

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
