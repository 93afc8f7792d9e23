"""The stability suite (HARD_CASES S8, S10, S12, S13, S4 with adaptive solvers)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import BOUNCING_BALL, adaptive_text, run_recorded, scene_text, simulate_text
import pbmsim
from pbmsim.model.build import build
from pbmsim.run.loop import Recorder, RunSettings, run
from pbmsim.solvers import ADAPTIVE

OMEGA = 100.0  # ks = 1e4, m = 1

STIFF = """
particles:
  - {name: nail, x: [0, 0], fixed: true}
  - {name: bob, x: [1.1, 0], mass: 1}
forces:
  - {type: spring, a: bob, b: nail, ks: 10000, kd: 0, rest: 1.0}
"""

LIMIT = {"rk4": 2 * math.sqrt(2), "symplectic_euler": 2.0, "verlet": 2.0}


def amplitude_ratio(method: str, h_omega: float, steps: int = 200) -> float:
    h = h_omega / OMEGA
    result = simulate_text(STIFF, method=method, dt=h, duration=steps * h, interval=h)
    return float(np.nanmax(np.abs(result.particle("bob")[0][:, 0] - 1.0)) / 0.1)


@pytest.mark.parametrize("method", sorted(LIMIT))
def test_explicit_methods_are_stable_just_below_their_limit_and_blow_up_just_above(method):
    limit = LIMIT[method]
    below = amplitude_ratio(method, 0.99 * limit)
    if method == "rk4":
        assert below <= 1.0 + 1e-9
    else:  # the modified-invariant ellipse: x_max = A / sqrt(1 - (hω/2)²)
        assert below <= 1.0 / math.sqrt(1 - (0.99 * limit / 2) ** 2) * 1.001
    # Just past the limit the growth per step is small for RK4 (|R| ≈ 1.02): 45× in 200 steps.
    assert amplitude_ratio(method, 1.01 * limit) > (10 if method == "rk4" else 100)


@pytest.mark.parametrize("method", ["euler", "midpoint"])
def test_euler_and_midpoint_gain_energy_on_an_undamped_oscillator_at_any_step(method):
    for h_omega in (0.05, 0.2):
        steps = int(round(50 / h_omega))
        assert amplitude_ratio(method, h_omega, steps) > 1.0 + 1e-6


def test_implicit_euler_is_stable_at_any_step():
    for h_omega in (0.5, 10.0, 1000.0):
        assert amplitude_ratio("implicit_euler", h_omega) <= 1.0 + 1e-12


MASS_RATIO = """
particles:
  - {name: heavy, x: [0, 0], mass: 1000000}
  - {name: light, x: [1.1, 0], mass: 1}
forces:
  - {type: spring, a: heavy, b: light, ks: 100, kd: 0, rest: 1.0}
"""


@pytest.mark.parametrize("method", ["symplectic_euler", "rk4"])
def test_a_one_million_to_one_mass_ratio_keeps_period_amplitude_and_centre_of_mass(method):
    result = simulate_text(MASS_RATIO, method=method, dt=1e-4, duration=0.6283182, interval=0.6283182 / 4)
    heavy = result.particle("heavy")[0][:, 0]
    light = result.particle("light")[0][:, 0]
    com = (1e6 * heavy + light) / (1e6 + 1)
    assert np.abs(com - com[0]).max() < 1e-12
    # Exact: x_heavy(t) = m2·1.1/M − (m2/M)·d(t), d(t) = 1 + 0.1 cos ωt with ω = 10.000005 rad/s.
    assert np.abs(heavy).max() == pytest.approx(0.2e-6 / (1 + 1e-6), rel=1e-4)
    separation = light - heavy
    assert separation[-1] == pytest.approx(1.1, abs=2e-4)  # one period T = 0.628318217 s later
    assert separation[2] == pytest.approx(0.9, abs=2e-4)  # half a period: the far turning point


def stiff_pendulum(theta0_deg: float, ks: float) -> str:
    theta = math.radians(theta0_deg)
    length = 1.0 + 9.81 * math.cos(theta) / ks
    return f"""
particles:
  - {{name: nail, x: [0, 0], fixed: true}}
  - {{name: bob, x: [{length * math.sin(theta)!r}, {-length * math.cos(theta)!r}], mass: 1}}
forces:
  - {{type: gravity}}
  - {{type: spring, a: nail, b: bob, ks: {ks}, kd: 0, rest: 1.0}}
"""


@pytest.mark.parametrize("theta0, period", [(5, 2.008016444), (60, 2.155312125)])
def test_a_stiff_spring_pendulum_has_the_tabulated_period(theta0, period):
    text = adaptive_text(stiff_pendulum(theta0, 1e4), "dop853", rtol=1e-12, duration=2.9, interval=1e-3)
    result = pbmsim.simulate(pbmsim.loads(text))
    x = result.particle("bob")[0][:, 0]
    t = result.times
    # Two downward crossings of x = 0 (where x moves fastest, so interpolating between 1 ms frames
    # costs nothing at 1e-6) are one period apart.
    crossings = [t[k] - x[k] * (t[k + 1] - t[k]) / (x[k + 1] - x[k]) for k in range(len(x) - 1) if x[k] > 0 >= x[k + 1]]
    assert len(crossings) >= 2
    assert crossings[1] - crossings[0] == pytest.approx(period, rel=1e-6)


def test_implicit_euler_on_an_orbit_is_the_wrong_tool_but_never_produces_nan():
    body = """
particles:
  - {name: planet, x: [1, 0], v: [0, 1]}
forces:
  - {type: field, kind: radial, center: [0, 0], strength: -1.0, mass_scaled: true}
"""
    result = simulate_text(body, method="implicit_euler", dt=2 * math.pi / 100, duration=20 * math.pi, interval=2 * math.pi)
    assert np.isfinite(result.x).all() and np.isfinite(result.v).all()


@pytest.mark.parametrize("method", ADAPTIVE)
def test_every_adaptive_solver_finds_the_first_bounce_times_to_1e9(method):
    recorder = run_recorded(adaptive_text(BOUNCING_BALL, method, duration=2.3, interval=0.05))
    t0, kr = math.sqrt(2 / 9.81), 0.8
    hits = [e["t"] for e in recorder.events if e["kind"] == "collision"][:4]
    expected = [t0 * (1 + 2 * kr * (1 - kr**n) / (1 - kr)) for n in range(4)]
    np.testing.assert_allclose(hits, expected, atol=1e-9)
