"""The built-in work-precision problems: a scene plus the true motion of every particle.

Each problem is a scene written as YAML text (as the tests write them), an end time T, and a
reference ``reference(times) → (x, v)`` of shape (frames, particles, dim) [m], [m/s]:

==================  ====================================================================  ========
name                what (HARD_CASES)                                                      T [s]
==================  ====================================================================  ========
damped_oscillator   S2: bob on a spring to a nail, ks = 100, kd = 2 (ζ = 0.1), closed form       1
drag_projectile     S1: gravity + linear drag k = 0.5, closed form                                2
kepler              S13: e = 0.5 orbit, one period; Kepler's equation solved by Newton           2π
sinusoidal_wind     S14: wind 2 sin(3t) + drag 0.5, closed form (catches stage-time bugs)        10
bouncing_ball       S4: drop from 1 m, kr = 0.8; exact piecewise ballistic motion between       2.5
                    the closed-form impact times t_n (T ends before the 5th impact, t_4)
stiff_chain         §2.4 scaled to 30 masses: no closed form; the reference is DOP853 at           1
                    rtol = atol = 1e-12 on ``system.derivative`` (cached per session)
==================  ====================================================================  ========

For the bouncing ball the measured quantity is the position on the output grid against the
piecewise ballistic solution, so an impact-time error shows up as a position error of about
(impact speed × time error) near each impact.

A user's scene (``scene_problem``) gets the same tight DOP853 reference of its own system, at its
own output frames. Every scene here writes 65 frames (interval T/64) so that all dt = T/2^k land on
the grid exactly, and turns per-frame diagnostics off so they do not enter the timings.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from pbmsim.tools.bench.closed_forms import (
    BALL_T, CHAIN_N, CHAIN_T, ball_exact, ball_text, ballistic_energy, chain_text, kepler_energy,
    kepler_exact, kepler_text, oscillator_energy, oscillator_exact, oscillator_text, projectile_exact,
    projectile_text, wind_exact, wind_text,
)

#: Tolerance of the solve_ivp reference runs (rtol = atol).
REFERENCE_TOL = 1e-12

Exact = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
Energy = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@dataclass
class Problem:
    """One benchmark problem. ``reference`` and ``energy`` take frame times [s]."""

    name: str
    title: str
    duration: float  # T [s]
    make_text: Callable[[], str]
    #: times → (x, v); None only while a reference-based problem is being set up.
    exact: Exact | None = None
    #: Full fixed-step sweep: dt = T/2^k for k in this inclusive range.
    k_range: tuple[int, int] = (6, 13)
    #: First k of the 3-point ``--quick`` sweep, per nominal solver order (other orders use 1's).
    quick_start: dict[int, int] = field(default_factory=lambda: {1: 9, 2: 8, 4: 6})
    #: Errors below this [m] measure round-off or the reference's own error, not truncation;
    #: such points are left out of the observed-order fit.
    error_floor: float = 1e-10
    #: Total energy E(times, x, v) [J], compared against E of the reference, or None.
    energy: Energy | None = None
    #: What the reference is (printed in reports).
    reference_kind: str = "closed form"

    @functools.cached_property
    def text(self) -> str:
        return self.make_text()

    def scene(self):
        import pbmsim

        return pbmsim.loads(self.text, file=f"<bench:{self.name}>")

    def build(self):
        """A fresh built scene (a run changes its system's state, so build one per run)."""
        from pbmsim.model.build import build

        return build(self.scene())

    def reference(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.exact(np.asarray(times, np.float64))

    def grid(self) -> np.ndarray:
        """The output frame times of this problem's scene [s]."""
        from pbmsim.engine.time_grid import frame_times

        spec = self.scene().spec
        return frame_times(spec.duration, spec.output.interval)


def solve_ivp_reference(built, times: np.ndarray, *, tol: float = REFERENCE_TOL):
    """DOP853 at rtol = atol = ``tol`` on ``system.derivative``, sampled at ``times`` → (x, v).

    Smooth systems only: collisions and timeline events are not followed."""
    from scipy.integrate import solve_ivp

    system = built.system
    y0 = system.get_state()
    with np.errstate(all="ignore"):
        sol = solve_ivp(system.derivative, (0.0, float(times[-1])), y0, method="DOP853",
                        rtol=tol, atol=tol, t_eval=np.asarray(times, np.float64))
    if sol.status != 0:
        raise RuntimeError(f"the reference solve failed: {sol.message}")
    shape = (len(times), system.n_particles, system.space_dim)
    half = y0.size // 2
    states = sol.y.T
    return states[:, :half].reshape(shape), states[:, half:].reshape(shape)


def system_energy(problem_or_built) -> Energy:
    """E(t, x, v) from ``system.energies`` (kinetic + gravity + springs) of a freshly built scene."""
    built = problem_or_built.build() if isinstance(problem_or_built, Problem) else problem_or_built
    system = built.system

    def energy(t, x, v) -> np.ndarray:
        y = np.concatenate([x.reshape(len(t), -1), v.reshape(len(t), -1)], axis=1)
        return np.array([system.energies(float(ti), yi)["total"] for ti, yi in zip(t, y)])

    return energy


class _CachedReference:
    """A solve_ivp reference computed once per session per set of frame times."""

    def __init__(self, problem_name: str, build: Callable):
        self.problem_name = problem_name
        self.build = build
        self.cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def __call__(self, times: np.ndarray):
        key = np.asarray(times, np.float64).tobytes()
        if key not in self.cache:
            self.cache[key] = solve_ivp_reference(self.build(), times)
        return self.cache[key]


def _stiff_chain() -> Problem:
    problem = Problem(
        name="stiff_chain",
        title=f"§2.4 stiff hanging chain, {CHAIN_N} masses (ks = 1e4, m = 0.01, kd = 20)",
        duration=CHAIN_T,
        make_text=chain_text,
        k_range=(6, 16),  # explicit methods blow up below k = 12; implicit Euler runs at every k
        quick_start={1: 13, 2: 13, 4: 12},  # stable for every explicit method (|λ|max = 7.4e3 1/s)
        # rk4 converges onto the DOP853 reference down to ~1e-14 m, so the reference is good to
        # well below this floor.
        error_floor=1e-12,
        reference_kind=f"DOP853 rtol = atol = {REFERENCE_TOL:g}",
    )
    problem.exact = _CachedReference(problem.name, problem.build)
    problem.energy = _LazyEnergy(problem)
    return problem


class _LazyEnergy:
    """``system_energy`` of a problem, built on first use (building the chain solves its sag)."""

    def __init__(self, problem: Problem):
        self.problem = problem
        self.energy: Energy | None = None

    def __call__(self, t, x, v):
        if self.energy is None:
            self.energy = system_energy(self.problem)
        return self.energy(t, x, v)


def _problems() -> dict[str, Problem]:
    items = [
        Problem("damped_oscillator", "S2 damped oscillator (ks = 100, kd = 2, ζ = 0.1)", 1.0,
                oscillator_text, oscillator_exact, energy=oscillator_energy),
        Problem("drag_projectile", "S1 projectile with linear drag (k = 0.5)", 2.0,
                projectile_text, projectile_exact, energy=ballistic_energy),
        Problem("kepler", "S13 Kepler orbit e = 0.5, one period", 2 * math.pi,
                kepler_text, kepler_exact, energy=kepler_energy),
        Problem("sinusoidal_wind", "S14 sinusoidal wind 2 sin(3t) with drag 0.5", 10.0,
                wind_text, wind_exact),
        Problem("bouncing_ball", "S4 bouncing ball, h = 1, kr = 0.8, impacts t0…t3", BALL_T,
                ball_text, ball_exact, energy=ballistic_energy,
                reference_kind="closed form (piecewise ballistic)"),
        _stiff_chain(),
    ]
    return {p.name: p for p in items}


#: Every built-in problem by name.
PROBLEMS: dict[str, Problem] = _problems()


def scene_problem(scene, *, label: str) -> Problem:
    """A user's scene as a problem: its own frames, a DOP853 reference, its own duration.

    The scene must be smooth (no walls, no timeline events), since the reference cannot follow
    collisions or jumps. Energy is compared only when every force is gravity, drag or springs
    (the ones ``system.energies`` accounts for)."""
    from pbmsim.model.build import build

    def make_text() -> str:
        raise RuntimeError("a user scene has no text; use build()")

    spec = scene.spec
    problem = Problem(
        name=label,
        title=f"scene {label}",
        duration=spec.duration,
        make_text=make_text,
        error_floor=1e-9,
        reference_kind=f"DOP853 rtol = atol = {REFERENCE_TOL:g}",
    )
    problem.scene = lambda: scene  # type: ignore[method-assign]
    problem.build = lambda: build(scene)  # type: ignore[method-assign]
    problem.exact = _CachedReference(label, problem.build)
    kinds = {force.kind for force in problem.build().system.forces}
    if kinds <= {"gravity", "drag", "spring"}:
        problem.energy = _LazyEnergy(problem)
    return problem
