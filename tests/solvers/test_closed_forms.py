"""Every fixed-step solver against closed-form answers (HARD_CASES S1, S2, S3, S14)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import FIXED_STEP_SOLVERS, oscillator_body, simulate_text

G = 9.81

# --- S1: projectile with linear drag -----------------------------------------------------------

PROJECTILE = """
particles:
  - {name: ball, x: [0, 0], v: [10, 10], mass: 1}
forces:
  - {type: gravity}
  - {type: drag, k: 0.5}
"""


def projectile_exact(t):
    tau = 2.0
    v0 = np.array([10.0, 10.0])
    v_inf = np.array([0.0, -G * tau])
    return v_inf * t + tau * (v0 - v_inf) * (1 - math.exp(-t / tau))


def test_projectile_with_drag_matches_the_closed_form_at_t1_and_t2():
    result = simulate_text(PROJECTILE, duration=2.0, method="rk4", dt=0.01, interval=1.0)
    x, _ = result.particle("ball")
    np.testing.assert_allclose(x[1], [7.869386806, 3.689123719], atol=1e-8)
    np.testing.assert_allclose(x[2], [12.642411177, -1.793178095], atol=1e-8)
    np.testing.assert_allclose(x[2], projectile_exact(2.0), atol=1e-9)


@pytest.mark.parametrize(
    "solver, bound",
    [("euler", 6e-2), ("symplectic_euler", 1.4e-1), ("midpoint", 1e-4), ("verlet", 1.5e-4), ("rk4", 2e-10)],
)
def test_projectile_error_at_dt_1e2_is_what_each_method_promises(solver, bound):
    result = simulate_text(PROJECTILE, duration=2.0, method=solver, dt=0.01, interval=1.0)
    error = np.abs(result.particle("ball")[0][-1] - projectile_exact(2.0)).max()
    assert error < bound
    assert error > bound / 20  # the table's value, not an accidentally different method


# --- S2: damped oscillator, all four regimes --------------------------------------------------




def oscillator_exact(t, kd, *, ks=100.0, m=1.0, r=1.0, x0=1.5, v0=0.0):
    w = math.sqrt(ks / m)
    zeta = kd / (2 * math.sqrt(ks * m))
    A = x0 - r
    if zeta < 1:
        wd = w * math.sqrt(1 - zeta**2)
        return r + np.exp(-zeta * w * t) * (A * np.cos(wd * t) + (v0 + zeta * w * A) / wd * np.sin(wd * t))
    if zeta == 1:
        return r + (A + (v0 + w * A) * t) * np.exp(-w * t)
    s1 = -zeta * w + w * math.sqrt(zeta**2 - 1)
    s2 = -zeta * w - w * math.sqrt(zeta**2 - 1)
    c1 = (v0 - s2 * A) / (s1 - s2)
    return r + c1 * np.exp(s1 * t) + (A - c1) * np.exp(s2 * t)


@pytest.mark.parametrize(
    "kd, table",
    [
        (0, (1.270151153, 1.141831093, 0.580464235)),
        (2, (1.284485945, 1.049275334, 0.831574160)),
        (20, (1.367879441, 1.020213841, 1.000249700)),
        (50, (1.424108069, 1.184119565, 1.064846607)),
    ],
    ids=["undamped", "underdamped", "critical", "overdamped"],
)
def test_damped_oscillator_matches_the_closed_form_in_every_damping_regime(kd, table):
    result = simulate_text(oscillator_body(kd), duration=1.0, method="rk4", dt=1e-4, interval=0.1)
    x = result.particle("bob")[0][:, 0]
    for t, expected in zip((0.1, 0.5, 1.0), table):
        k = int(round(t / 0.1))
        assert result.times[k] == pytest.approx(t, abs=1e-15)
        assert x[k] == pytest.approx(expected, abs=2e-9)
        assert x[k] == pytest.approx(oscillator_exact(t, kd), abs=1e-10)


NOMINAL_ORDER = {"euler": 1, "midpoint": 2, "rk4": 4, "symplectic_euler": 1, "verlet": 2}


def observed_order(errors: list[float]) -> float:
    """Slope of log2(error) over the finest halvings of dt."""
    slopes = [math.log2(a / b) for a, b in zip(errors[:-1], errors[1:])]
    return float(np.mean(slopes[-2:]))


@pytest.mark.parametrize("solver", FIXED_STEP_SOLVERS)
def test_observed_order_on_the_underdamped_oscillator_is_nominal_within_0_15(solver):
    # Error measured over all frames (not only the final one, which can hide order).
    ks = range(8, 12) if solver != "rk4" else range(5, 9)
    errors = []
    for k in ks:
        result = simulate_text(oscillator_body(2), duration=1.0, method=solver, dt=2.0**-k, interval=0.125)
        x = result.particle("bob")[0][:, 0]
        errors.append(np.abs(x - oscillator_exact(result.times, 2)).max())
    assert observed_order(errors) == pytest.approx(NOMINAL_ORDER[solver], abs=0.15)


# --- S3: two bodies on one spring -------------------------------------------------------------

TWO_BODY = """
particles:
  - {name: a, x: [0, 0], v: [0.2, 0.1], mass: 1}
  - {name: b, x: [1.5, 0], v: [0.2, 0.1], mass: 3}
forces:
  - {type: spring, a: a, b: b, ks: 30, kd: 0, rest: 1.0}
"""


def test_two_bodies_on_a_spring_follow_the_relative_coordinate_solution():
    result = simulate_text(TWO_BODY, duration=2.0, method="rk4", dt=1e-3, interval=0.5)
    np.testing.assert_allclose(result.particle("a")[0][-1], [0.401282876, 0.2], atol=1e-8)
    np.testing.assert_allclose(result.particle("b")[0][-1], [1.899572375, 0.2], atol=1e-8)
    w = math.sqrt(30 / 0.75)
    separation = np.linalg.norm(result.x[:, 1] - result.x[:, 0], axis=1)
    np.testing.assert_allclose(separation, 1 + 0.5 * np.cos(w * result.times), atol=1e-8)


@pytest.mark.parametrize("solver", FIXED_STEP_SOLVERS)
def test_internal_forces_conserve_linear_momentum_to_round_off(solver):
    result = simulate_text(TWO_BODY, duration=2.0, method=solver, dt=0.01, interval=0.1)
    momentum = np.array([d["momentum"] for d in result.diagnostics])
    np.testing.assert_allclose(momentum, np.tile([0.8, 0.4], (len(momentum), 1)), atol=1e-13)


DUMBBELL = """
particles:
  - {name: a, x: [0, 0], v: [0, -0.75], mass: 1}
  - {name: b, x: [1.2, 0], v: [0, 0.25], mass: 3}
forces:
  - {type: spring, a: a, b: b, ks: 30, kd: 0, rest: 1.0}
"""


def angular_momentum(result) -> np.ndarray:
    m = np.array([1.0, 3.0])
    x, v = result.x, result.v
    return np.sum(m * (x[..., 0] * v[..., 1] - x[..., 1] * v[..., 0]), axis=1)


@pytest.mark.parametrize("solver", ["symplectic_euler", "verlet"])
def test_symplectic_methods_keep_angular_momentum_of_a_spinning_dumbbell_to_round_off(solver):
    result = simulate_text(DUMBBELL, duration=20.0, method=solver, dt=0.01, interval=1.0)
    L = angular_momentum(result)
    assert np.abs(L / L[0] - 1).max() < 1e-13


def test_explicit_euler_does_not_keep_angular_momentum_which_shows_the_test_can_fail():
    result = simulate_text(DUMBBELL, duration=20.0, method="euler", dt=0.01, interval=1.0)
    L = angular_momentum(result)
    assert np.abs(L / L[0] - 1).max() > 0.1


# --- S14: sinusoidal wind with drag (catches stage-time bugs) ----------------------------------

WIND = """
particles:
  - {name: leaf, x: [0, 0], mass: 1}
forces:
  - {type: field, kind: wind, amplitude: [2, 0], omega: 3.0}
  - {type: drag, k: 0.5}
"""


def wind_exact(t, a=0.5, F0=2.0, W=3.0):
    c = F0 / (a * a + W * W)
    x = c * ((a / W) * (1 - np.cos(W * t)) - np.sin(W * t) + (W / a) * (1 - np.exp(-a * t)))
    v = c * (a * np.sin(W * t) - W * np.cos(W * t) + W * np.exp(-a * t))
    return x, v


def test_sinusoidal_wind_matches_the_closed_form():
    result = simulate_text(WIND, duration=10.0, method="rk4", dt=1e-3, interval=1.0)
    x, v = result.particle("leaf")
    assert x[1, 0] == pytest.approx(0.551645719, abs=1e-9)
    assert v[1, 0] == pytest.approx(1.050838805, abs=1e-9)
    assert x[5, 0] == pytest.approx(1.113618051, abs=1e-9)
    assert x[10, 0] == pytest.approx(1.532662061, abs=1e-9)
    assert v[10, 0] == pytest.approx(-0.202498664, abs=1e-9)


@pytest.mark.parametrize("solver", FIXED_STEP_SOLVERS)
def test_time_dependent_forces_are_evaluated_at_stage_times_so_order_is_kept(solver):
    ks = range(3, 7) if solver == "rk4" else range(6, 10)
    errors = []
    for k in ks:
        result = simulate_text(WIND, duration=10.0, method=solver, dt=2.0**-k, interval=0.5)
        x = result.particle("leaf")[0][:, 0]
        errors.append(np.abs(x - wind_exact(result.times)[0]).max())
    assert observed_order(errors) == pytest.approx(NOMINAL_ORDER[solver], abs=0.15)
