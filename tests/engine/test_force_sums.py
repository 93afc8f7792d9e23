"""The sums of products the forces and energies use give the same bits whichever way they run."""

import numpy as np
import pytest

from pbmsim.engine.forces.base import FEW_ROWS, row_dot, squared_norms


@pytest.mark.parametrize("rows", [1, 2, 9, FEW_ROWS - 1, FEW_ROWS, FEW_ROWS + 1, 5000])
@pytest.mark.parametrize("d", [1, 2, 3])
def test_squared_norms_are_row_dot_of_a_row_with_itself_to_the_bit(rows, d):
    rng = np.random.default_rng(rows * 10 + d)
    a = rng.standard_normal((rows, d)) * 10.0 ** rng.integers(-12, 12, (rows, d))
    a[rng.random((rows, d)) < 0.05] = -0.0
    assert squared_norms(a).tobytes() == row_dot(a, a).tobytes()
