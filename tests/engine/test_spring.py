"""The spring law's block parameters: one float only when that changes no bit."""

from __future__ import annotations

import numpy as np

from pbmsim.engine.backends.spring_law import FEW, one_float_or_array as _uniform_or_array


def test_a_large_blocks_shared_parameter_is_one_float_and_a_mixed_one_stays_an_array():
    same = np.full(FEW + 1, 200.0)
    assert _uniform_or_array(same) == 200.0 and isinstance(_uniform_or_array(same), float)
    mixed = same.copy()
    mixed[-1] = 200.0000001
    assert _uniform_or_array(mixed) is mixed


def test_zeros_of_both_signs_are_not_one_parameter_since_the_sign_can_reach_a_force():
    zeros = np.zeros(FEW + 1)
    zeros[7] = -0.0
    assert _uniform_or_array(zeros) is zeros


def test_a_few_springs_keep_their_array_even_when_equal():
    few = np.full(FEW, 3.0)  # a float operand costs more per call than it saves on a few springs
    assert _uniform_or_array(few) is few
