"""Fixtures shared by the whole suite."""

import pytest

from helpers import FIXED_STEP_SOLVERS


@pytest.fixture(params=FIXED_STEP_SOLVERS)
def fixed_step_solver(request) -> str:
    return request.param
