"""Tableau invariants and long-run energy behaviour (HARD_CASES S7)."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from helpers import simulate_text
from pbmsim.solvers.explicit_rk import EULER, MIDPOINT, RK4, Tableau


@pytest.mark.parametrize("tableau", [EULER, MIDPOINT, RK4], ids=["euler", "midpoint", "rk4"])
def test_tableau_weights_sum_to_one_and_rows_sum_to_the_nodes(tableau: Tableau):
    assert sum(tableau.b) == pytest.approx(1.0, abs=1e-15)
    for row, c in zip(tableau.a, tableau.c):
        assert sum(row) == pytest.approx(c, abs=1e-15)
        assert len(row) < tableau.stages  # explicit: strictly lower triangular


def test_rk4_tableau_satisfies_all_eight_order_conditions_up_to_order_four():
    b = [Fraction(x).limit_denominator(100) for x in RK4.b]
    c = [Fraction(x).limit_denominator(100) for x in RK4.c]
    A = [[Fraction(x).limit_denominator(100) for x in row] + [Fraction(0)] * (4 - len(row)) for row in RK4.a]
    s = range(4)
    Ac = [sum(A[i][j] * c[j] for j in s) for i in s]
    AAc = [sum(A[i][j] * Ac[j] for j in s) for i in s]
    Ac2 = [sum(A[i][j] * c[j] ** 2 for j in s) for i in s]
    assert sum(b) == 1
    assert sum(b[i] * c[i] for i in s) == Fraction(1, 2)
    assert sum(b[i] * c[i] ** 2 for i in s) == Fraction(1, 3)
    assert sum(b[i] * Ac[i] for i in s) == Fraction(1, 6)
    assert sum(b[i] * c[i] ** 3 for i in s) == Fraction(1, 4)
    assert sum(b[i] * c[i] * Ac[i] for i in s) == Fraction(1, 8)
    assert sum(b[i] * Ac2[i] for i in s) == Fraction(1, 12)
    assert sum(b[i] * AAc[i] for i in s) == Fraction(1, 24)


# --- S7: long undamped spring chain between two nails --------------------------------------

N, KS = 20, 100.0
OMEGA = 2 * math.sqrt(KS) * np.sin(np.arange(1, N + 1) * math.pi / (2 * (N + 1)))
MODES = np.sqrt(2 / (N + 1)) * np.sin(np.outer(np.arange(1, N + 1), np.arange(1, N + 1)) * math.pi / (N + 1))
AMPLITUDE = np.zeros(N)
AMPLITUDE[0], AMPLITUDE[-1] = 0.3, 0.05


def chain_scene() -> str:
    u = MODES.T @ AMPLITUDE  # displacement of mass i = Σ_k a_k φ_k(i)
    lines = ["particles:", "  - {name: left, x: [0, 0], fixed: true}"]
    for i in range(N):
        lines.append(f"  - {{name: m{i}, x: [{float(i + 1 + u[i])!r}, 0], mass: 1}}")
    lines.append("  - {name: right, x: [21, 0], fixed: true}")
    lines.append("forces:")
    names = ["left"] + [f"m{i}" for i in range(N)] + ["right"]
    for a, b in zip(names[:-1], names[1:]):
        lines.append(f"  - {{type: spring, a: {a}, b: {b}, ks: {KS}, kd: 0, rest: 1.0}}")
    return "\n".join(lines) + "\n"


def test_the_chains_initial_energy_is_the_modal_sum():
    result = simulate_text(chain_scene(), duration=0.01, method="rk4", dt=0.01, interval=0.01)
    e0 = float(np.sum(0.5 * OMEGA**2 * AMPLITUDE**2))
    assert e0 == pytest.approx(0.59773027, abs=1e-8)
    assert result.diagnostics[0]["total"] == pytest.approx(e0, rel=1e-12)


@pytest.mark.parametrize("solver, bound", [("symplectic_euler", 0.12), ("verlet", 0.012)])
def test_symplectic_pair_keeps_the_energy_of_an_undamped_chain_bounded_without_drift(solver, bound):
    result = simulate_text(chain_scene(), duration=100.0, method=solver, dt=0.01, interval=0.1)
    energy = np.array([d["total"] for d in result.diagnostics])
    drift = energy / energy[0] - 1
    assert np.abs(drift).max() < bound
    tenth = len(drift) // 10
    # No secular trend: the last tenth of the run oscillates like the first.
    assert abs(np.mean(drift[-tenth:]) - np.mean(drift[:tenth])) < bound / 4


def test_rk4_energy_decays_exactly_as_its_amplification_factor_predicts():
    h, steps = 0.01, 10_000
    result = simulate_text(chain_scene(), duration=100.0, method="rk4", dt=h, interval=10.0)
    z = 1j * OMEGA * h
    R = 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24
    e_modes = 0.5 * OMEGA**2 * AMPLITUDE**2
    predicted = np.sum(e_modes * np.abs(R) ** (2 * steps)) / np.sum(e_modes) - 1
    measured = result.diagnostics[-1]["total"] / result.diagnostics[0]["total"] - 1
    assert predicted == pytest.approx(-7.203e-3, rel=1e-3)
    assert measured == pytest.approx(predicted, rel=1e-4)
