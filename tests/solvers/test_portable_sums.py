"""The portable Runge–Kutta pairs take a step whose every weighted sum of stages is the products
added one by one in tableau order (the fixed order that makes the bits the same on every CPU),
however the solver groups its operations; and their interpolants give the same bits at one time
as at many times at once."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate

from pbmsim.solvers.portable_rk import PortableDOP853, PortableRK45

PAIRS = [(PortableRK45, scipy.integrate.RK45), (PortableDOP853, scipy.integrate.DOP853)]


def fun(t, y):
    """A nonlinear oscillator in three coordinates, with a time-dependent push and a -0.0 entry."""
    x, v = y[:3], y[3:]
    return np.concatenate([v, -x * (1.0 + x * x) + 0.1 * t])


def summed_in_order(K, weights):
    """Σ w·K[i] over the nonzero weights, added one by one in index order."""
    total = None
    for i, w in enumerate(weights):
        if w != 0:
            total = K[i] * float(w) if total is None else total + K[i] * float(w)
    return total


def step_one_by_one(tableau, t, y, h):
    K = [fun(t, y)]
    for s in range(1, tableau.n_stages):
        K.append(fun(t + float(tableau.C[s]) * h, y + summed_in_order(K, tableau.A[s]) * h))
    return y + h * summed_in_order(K, tableau.B)


@pytest.mark.parametrize("portable, tableau", PAIRS, ids=["rk45", "dop853"])
def test_a_step_is_the_stages_summed_term_by_term_in_tableau_order(portable, tableau):
    y0 = np.array([0.3, -1.2, -0.0, 0.5, 2.0, -0.7])
    h = 0.01
    solver = portable(fun, 0.25, y0, 10.0, rtol=1e-6, atol=1e-9, first_step=h)
    solver.step()
    assert solver.t == 0.25 + h  # accepted at the first try
    taken = solver.t - 0.25  # the step is the difference of the times, as scipy's is
    assert solver.y.tobytes() == step_one_by_one(tableau, 0.25, y0, taken).tobytes()


@pytest.mark.parametrize("portable", [PortableRK45, PortableDOP853], ids=["rk45", "dop853"])
def test_an_interpolant_gives_the_same_bits_at_one_time_as_at_many(portable):
    solver = portable(fun, 0.0, np.array([0.3, -1.2, -0.0, 0.5, 2.0, -0.7]), 10.0, rtol=1e-8, atol=1e-10)
    for _ in range(3):
        solver.step()
    interpolant = solver.dense_output()
    times = np.linspace(solver.t_old, solver.t, 11)
    together = interpolant(times)
    one_at_a_time = np.column_stack([interpolant(float(t)) for t in times])
    assert together.tobytes() == one_at_a_time.tobytes()
