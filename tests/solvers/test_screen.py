"""What the run loop's finiteness screen may skip: a solver names the part of its step's result
that is finite only if all of it is (``screened``)."""

import numpy as np
import pytest

from pbmsim.solvers import make_solver
from pbmsim.solvers.symplectic import SymplecticEuler

from helpers import GivenAccelerations


@pytest.mark.parametrize("h", [1e-9, 1e-3, 1.0, 1e3])
def test_a_symplectic_euler_step_is_finite_exactly_when_its_positions_are(h):
    rng = np.random.default_rng(7)
    specials = np.array([np.inf, -np.inf, np.nan, 1e308, -1e308, 1e300, 5e-324])
    for _ in range(500):
        n = 3 * rng.integers(1, 5)
        y = rng.normal(size=2 * n) * 10.0 ** rng.integers(-300, 300, size=2 * n)
        a = rng.normal(size=n)
        picked = rng.random(n) < 0.3
        a[picked] = rng.choice(specials, size=picked.sum())
        solver = SymplecticEuler(GivenAccelerations(a))
        with np.errstate(all="ignore"):  # overflow is the point (the run loop ignores it too)
            y_new = solver.step(0.0, y, h)
        assert np.isfinite(solver.screened(y_new)).all() == np.isfinite(y_new).all()


def test_other_methods_screen_their_whole_result():
    y_new = np.arange(6.0)
    for method in ("euler", "midpoint", "rk4", "verlet"):
        assert make_solver(method, GivenAccelerations(np.zeros(3))).screened(y_new) is y_new
