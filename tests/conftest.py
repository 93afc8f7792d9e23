"""Fixtures shared by the whole suite."""

import pytest

from helpers import FIXED_STEP_SOLVERS


@pytest.fixture(params=FIXED_STEP_SOLVERS)
def fixed_step_solver(request) -> str:
    return request.param


@pytest.fixture
def scene(tmp_path):
    """A small scene file, ``swing.yaml`` (helpers.SWING: a bob on a spring from a nail), in the
    test's own directory."""
    from helpers import SWING

    path = tmp_path / "swing.yaml"
    path.write_text(SWING)
    return path
