"""Symplectic Euler's in-place kick and drift give the bits of the formula v⁺ = v + h a,
x⁺ = x + h v⁺ evaluated on whole arrays."""

import numpy as np
import pytest

from pbmsim.solvers.symplectic import SymplecticEuler

from helpers import GivenAccelerations


@pytest.mark.parametrize("entries", [2, 32765, 98311])
def test_the_kick_and_drift_give_the_bits_of_whole_array_arithmetic(entries):
    rng = np.random.default_rng(entries)
    x, v, a = (rng.normal(size=entries) * 10.0 ** rng.integers(-6, 6, size=entries) for _ in range(3))
    h = 3.7e-4
    y_new = SymplecticEuler(GivenAccelerations(a)).step(0.0, np.concatenate([x, v]), h)
    v_new = a * h + v
    x_new = v_new * h + x
    assert np.array_equal(y_new.view(np.uint64), np.concatenate([x_new, v_new]).view(np.uint64))
