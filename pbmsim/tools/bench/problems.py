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
import textwrap
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

G = 9.81  # [m/s²], pbmsim's standard gravity along −y

#: Frames on the common output grid (the interval is T/64).
GRID_INTERVALS = 64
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
        from pbmsim.engine.build import build

        return build(self.scene())

    def reference(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.exact(np.asarray(times, np.float64))

    def grid(self) -> np.ndarray:
        """The output frame times of this problem's scene [s]."""
        from pbmsim.engine.time_grid import frame_times

        spec = self.scene().spec
        return frame_times(spec.duration, spec.output.interval)


def scene_text(name: str, body: str, *, duration: float, dim: int = 2) -> str:
    """A complete scene around ``body``, on the common grid (interval T/64), diagnostics off."""
    head = (
        f"version: 1\nname: {name}\ndim: {dim}\nduration: {duration!r}\n"
        f"solver: {{method: rk4, dt: {duration / GRID_INTERVALS!r}}}\n"
        f"output: {{interval: {duration / GRID_INTERVALS!r}, diagnostics: false}}\n"
    )
    return head + textwrap.dedent(body)


def _stack(*columns: np.ndarray) -> np.ndarray:
    """Per-particle coordinate arrays (frames,) → (frames, 1, dim)."""
    return np.stack(columns, axis=-1)[:, None, :]


# --- S2: damped oscillator ----------------------------------------------------------------------

OSC_KS, OSC_KD, OSC_M, OSC_REST, OSC_X0 = 100.0, 2.0, 1.0, 1.0, 1.5


def _oscillator_text() -> str:
    return scene_text("damped_oscillator", f"""
        particles:
          - {{name: nail, x: [0, 0], fixed: true}}
          - {{name: bob, x: [{OSC_X0!r}, 0], mass: {OSC_M!r}}}
        forces:
          - {{type: spring, a: bob, b: nail, ks: {OSC_KS!r}, kd: {OSC_KD!r}, rest: {OSC_REST!r}}}
        """, duration=1.0)


def oscillator_exact(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Underdamped 1-D solution along x (ζ = 0.1); the nail stays at the origin."""
    w = math.sqrt(OSC_KS / OSC_M)
    zeta = OSC_KD / (2 * math.sqrt(OSC_KS * OSC_M))
    wd = w * math.sqrt(1 - zeta**2)
    a = OSC_X0 - OSC_REST
    b = zeta * w * a / wd  # v0 = 0
    decay = np.exp(-zeta * w * t)
    cos, sin = np.cos(wd * t), np.sin(wd * t)
    u = decay * (a * cos + b * sin)
    du = decay * ((-zeta * w * a + wd * b) * cos + (-zeta * w * b - wd * a) * sin)
    zero = np.zeros_like(t)
    x = np.concatenate([_stack(zero, zero), _stack(OSC_REST + u, zero)], axis=1)
    v = np.concatenate([_stack(zero, zero), _stack(du, zero)], axis=1)
    return x, v


def oscillator_energy(t, x, v) -> np.ndarray:
    """½ m |v|² + ½ ks (|x| − r)² of the bob [J]."""
    stretch = np.linalg.norm(x[:, 1], axis=1) - OSC_REST
    return 0.5 * OSC_M * np.sum(v[:, 1] ** 2, axis=1) + 0.5 * OSC_KS * stretch**2


# --- S1: projectile with linear drag ------------------------------------------------------------

DRAG_K, DRAG_V0 = 0.5, (10.0, 10.0)


def _projectile_text() -> str:
    return scene_text("drag_projectile", f"""
        particles:
          - {{name: ball, x: [0, 0], v: [{DRAG_V0[0]!r}, {DRAG_V0[1]!r}], mass: 1}}
        forces:
          - {{type: gravity}}
          - {{type: drag, k: {DRAG_K!r}}}
        """, duration=2.0)


def projectile_exact(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x = v∞ t + τ (v0 − v∞)(1 − e^(−t/τ)), τ = m/k = 2 s."""
    tau = 1.0 / DRAG_K
    v0 = np.array(DRAG_V0)
    v_inf = np.array([0.0, -G * tau])
    decay = np.exp(-t / tau)[:, None]
    x = v_inf * t[:, None] + tau * (v0 - v_inf) * (1 - decay)
    v = v_inf + (v0 - v_inf) * decay
    return x[:, None, :], v[:, None, :]


def ballistic_energy(t, x, v) -> np.ndarray:
    """½ |v|² + g y for a unit mass [J]."""
    return 0.5 * np.sum(v[:, 0] ** 2, axis=1) + G * x[:, 0, 1]


# --- S13: Kepler orbit, e = 0.5 -----------------------------------------------------------------

KEPLER_E, KEPLER_A, KEPLER_K = 0.5, 1.0, 1.0


def _kepler_text() -> str:
    vp = math.sqrt(KEPLER_K * (1 + KEPLER_E) / (KEPLER_A * (1 - KEPLER_E)))
    rp = KEPLER_A * (1 - KEPLER_E)
    return scene_text("kepler", f"""
        particles:
          - {{name: planet, x: [{rp!r}, 0], v: [0, {vp!r}], mass: 1}}
        forces:
          - {{type: field, kind: radial, center: [0, 0], strength: {-KEPLER_K!r}, falloff: 2, mass_scaled: true}}
        """, duration=2 * math.pi * math.sqrt(KEPLER_A**3 / KEPLER_K))


def eccentric_anomaly(mean_anomaly: np.ndarray, e: float) -> np.ndarray:
    """Solve Kepler's equation M = E − e sin E by Newton's method (vectorized, to round-off)."""
    m = np.asarray(mean_anomaly, np.float64)
    anomaly = m + e * np.sin(m)  # a good start for e ≤ 0.8
    for _ in range(50):
        step = (anomaly - e * np.sin(anomaly) - m) / (1 - e * np.cos(anomaly))
        anomaly = anomaly - step
        if np.all(np.abs(step) < 1e-15 * (1 + np.abs(anomaly))):
            break
    return anomaly


def kepler_exact(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x = a(cos E − e), y = b sin E, starting at pericentre; mean motion n = √(k/a³)."""
    e, a = KEPLER_E, KEPLER_A
    n = math.sqrt(KEPLER_K / a**3)
    b = a * math.sqrt(1 - e**2)
    anomaly = eccentric_anomaly(n * t, e)
    rate = n / (1 - e * np.cos(anomaly))  # dE/dt
    x = _stack(a * (np.cos(anomaly) - e), b * np.sin(anomaly))
    v = _stack(-a * np.sin(anomaly) * rate, b * np.cos(anomaly) * rate)
    return x, v


def kepler_energy(t, x, v) -> np.ndarray:
    """½ |v|² − k/r per unit mass [J]; exactly −k/(2a) = −0.5."""
    return 0.5 * np.sum(v[:, 0] ** 2, axis=1) - KEPLER_K / np.linalg.norm(x[:, 0], axis=1)


# --- S14: sinusoidal wind with drag ------------------------------------------------------------

WIND_K, WIND_F0, WIND_OMEGA = 0.5, 2.0, 3.0


def _wind_text() -> str:
    return scene_text("sinusoidal_wind", f"""
        particles:
          - {{name: leaf, x: [0, 0], mass: 1}}
        forces:
          - {{type: field, kind: wind, amplitude: [{WIND_F0!r}, 0], omega: {WIND_OMEGA!r}}}
          - {{type: drag, k: {WIND_K!r}}}
        """, duration=10.0)


def wind_exact(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x = c[(a/Ω)(1 − cos Ωt) − sin Ωt + (Ω/a)(1 − e^(−at))], c = F0/(a² + Ω²), a = k/m."""
    a, w = WIND_K, WIND_OMEGA
    c = WIND_F0 / (a * a + w * w)
    x = c * ((a / w) * (1 - np.cos(w * t)) - np.sin(w * t) + (w / a) * (1 - np.exp(-a * t)))
    v = c * (a * np.sin(w * t) - w * np.cos(w * t) + w * np.exp(-a * t))
    zero = np.zeros_like(t)
    return _stack(x, zero), _stack(v, zero)


# --- S4: bouncing ball --------------------------------------------------------------------------

BALL_H, BALL_KR, BALL_T = 1.0, 0.8, 2.5


def _ball_text() -> str:
    return scene_text("bouncing_ball", f"""
        particles:
          - {{name: ball, x: [0, {BALL_H!r}], mass: 1}}
        forces:
          - {{type: gravity}}
        walls:
          - {{name: floor, point: [0, 0], normal: [0, 1], restitution: {BALL_KR!r}}}
        """, duration=BALL_T)


def impact_times(count: int) -> np.ndarray:
    """t_n = t0 [1 + 2 kr (1 − kr^n)/(1 − kr)], n = 0 … count−1 [s]."""
    t0 = math.sqrt(2 * BALL_H / G)
    n = np.arange(count)
    return t0 * (1 + 2 * BALL_KR * (1 - BALL_KR**n) / (1 - BALL_KR))


def ball_exact(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Free fall until t_0, then after impact n a ballistic arc launched upward at kr^(n+1) v0."""
    t0 = math.sqrt(2 * BALL_H / G)
    v0 = G * t0
    impacts = impact_times(64)
    y = BALL_H - 0.5 * G * t**2
    vy = -G * t
    # Impact n is the last one at or before t (all are after the drop's t0 = impacts[0]).
    n = np.searchsorted(impacts, t, side="right") - 1
    after = n >= 0
    s = t[after] - impacts[n[after]]
    up = BALL_KR ** (n[after] + 1) * v0
    y[after] = up * s - 0.5 * G * s**2
    vy[after] = up - G * s
    zero = np.zeros_like(t)
    return _stack(zero, y), _stack(zero, vy)


# --- §2.4: stiff hanging chain (30 masses) -------------------------------------------------------

CHAIN_N, CHAIN_M, CHAIN_KS, CHAIN_KD = 30, 0.01, 1.0e4, 20.0
CHAIN_SPAN, CHAIN_LENGTH, CHAIN_KICK, CHAIN_T = 1.0, 1.1, 0.3, 1.0


def _chain_body(x: np.ndarray, v: np.ndarray) -> str:
    """Particles nail_a, c1 … cN, nail_b and the N+1 springs between neighbours."""
    rest = CHAIN_LENGTH / (CHAIN_N + 1)
    lines = ["particles:", f"  - {{name: nail_a, x: [0, 0], fixed: true}}"]
    for i in range(CHAIN_N):
        (x0, x1), (v0, v1) = (float(c) for c in x[i]), (float(c) for c in v[i])
        lines.append(f"  - {{name: c{i + 1}, x: [{x0!r}, {x1!r}], v: [{v0!r}, {v1!r}]}}")
    lines.append(f"  - {{name: nail_b, x: [{CHAIN_SPAN!r}, 0], fixed: true}}")
    names = ["nail_a", *(f"c{i + 1}" for i in range(CHAIN_N)), "nail_b"]
    lines += [f"defaults: {{mass: {CHAIN_M!r}, spring: {{ks: {CHAIN_KS!r}, kd: {CHAIN_KD!r}}}}}", "forces:",
              "  - {type: gravity}"]
    lines += [f"  - {{type: spring, a: {a}, b: {b}, rest: {rest!r}}}" for a, b in zip(names[:-1], names[1:])]
    return "\n".join(lines) + "\n"


@functools.lru_cache(maxsize=1)
def chain_rest_shape() -> np.ndarray:
    """The static sag: free-particle positions where spring forces balance gravity [m].

    Found by a Levenberg–Marquardt root solve of the accelerations at v = 0 (to ~1e-10 m/s²),
    starting from a parabola with the shallow-cable sag; the mid-span sag is 0.2065 m."""
    import pbmsim
    from pbmsim.engine.build import build
    from scipy.optimize import root

    s = np.arange(1, CHAIN_N + 1) / (CHAIN_N + 1)
    sag = math.sqrt(3 * CHAIN_SPAN * (CHAIN_LENGTH - CHAIN_SPAN) / 8)  # shallow-cable estimate
    guess = np.stack([s * CHAIN_SPAN, -4 * sag * s * (1 - s)], axis=1)
    zero = np.zeros_like(guess)
    text = scene_text("chain_rest", _chain_body(guess, zero), duration=CHAIN_T)
    system = build(pbmsim.loads(text)).system
    n_all = CHAIN_N + 2

    def residual(free_x: np.ndarray) -> np.ndarray:
        x = np.zeros((n_all, 2))
        x[1:-1] = free_x.reshape(CHAIN_N, 2)
        x[-1, 0] = CHAIN_SPAN
        y = np.concatenate([x.ravel(), np.zeros(2 * n_all)])
        return system.acceleration(0.0, y).reshape(n_all, 2)[1:-1].ravel()

    solution = root(residual, guess.ravel(), method="lm")  # hybr stalls on this one
    if np.abs(residual(solution.x)).max() > 1e-8:
        raise RuntimeError(f"the chain's rest shape did not converge: {solution.message}")
    return solution.x.reshape(CHAIN_N, 2)


def _chain_text() -> str:
    x = chain_rest_shape()
    s = np.arange(1, CHAIN_N + 1) / (CHAIN_N + 1)
    v = np.zeros_like(x)
    v[:, 1] = CHAIN_KICK * np.sin(np.pi * s)  # the first transverse mode, 0.3 m/s at mid-span
    return scene_text("stiff_chain", _chain_body(x, v), duration=CHAIN_T)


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
        make_text=_chain_text,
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
                _oscillator_text, oscillator_exact, energy=oscillator_energy),
        Problem("drag_projectile", "S1 projectile with linear drag (k = 0.5)", 2.0,
                _projectile_text, projectile_exact, energy=ballistic_energy),
        Problem("kepler", "S13 Kepler orbit e = 0.5, one period", 2 * math.pi,
                _kepler_text, kepler_exact, energy=kepler_energy),
        Problem("sinusoidal_wind", "S14 sinusoidal wind 2 sin(3t) with drag 0.5", 10.0,
                _wind_text, wind_exact),
        Problem("bouncing_ball", "S4 bouncing ball, h = 1, kr = 0.8, impacts t0…t3", BALL_T,
                _ball_text, ball_exact, energy=ballistic_energy,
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
    from pbmsim.engine.build import build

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
