"""The closed-form motions of the built-in work-precision problems (docs/bench.md): each problem's
scene as YAML text and, where one exists, its exact positions [m] and velocities [m/s] and
energy [J]; the stiff chain's scene starts from its solved rest shape."""

from __future__ import annotations

import functools
import math
import textwrap

import numpy as np

G = 9.81  # [m/s²], pbmsim's standard gravity along −y
#: Frames on the common output grid (the interval is T/64).
GRID_INTERVALS = 64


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


def oscillator_text() -> str:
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


def projectile_text() -> str:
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


def kepler_text() -> str:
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


def wind_text() -> str:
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


def ball_text() -> str:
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
    from pbmsim.model.build import build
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


def chain_text() -> str:
    x = chain_rest_shape()
    s = np.arange(1, CHAIN_N + 1) / (CHAIN_N + 1)
    v = np.zeros_like(x)
    v[:, 1] = CHAIN_KICK * np.sin(np.pi * s)  # the first transverse mode, 0.3 m/s at mid-span
    return scene_text("stiff_chain", _chain_body(x, v), duration=CHAIN_T)
