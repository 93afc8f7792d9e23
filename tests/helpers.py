"""Helpers for tests: scenes written as YAML text inside the test itself."""

from __future__ import annotations

import textwrap

import pbmsim
from pbmsim.engine.build import build

FIXED_STEP_SOLVERS = ["euler", "midpoint", "rk4", "symplectic_euler", "verlet"]


def scene_text(body: str, *, dim: int = 2, duration: float = 1.0, method: str = "rk4",
               dt: float = 0.01, interval: float = 0.125, name: str = "test") -> str:
    """A complete scene around ``body`` (particles, forces …)."""
    head = (
        f"version: 1\nname: {name}\ndim: {dim}\nduration: {duration!r}\n"
        f"solver: {{method: {method}, dt: {dt!r}}}\noutput: {{interval: {interval!r}}}\n"
    )
    return head + textwrap.dedent(body)


def simulate_text(body: str, *, solver: str | None = None, dt: float | None = None, **head):
    return pbmsim.simulate(build(pbmsim.loads(scene_text(body, **head))), solver=solver, dt=dt)


def build_text(body: str, **head):
    return build(pbmsim.loads(scene_text(body, **head)))
