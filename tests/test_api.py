"""The Python API: the CLI's pipeline as functions returning arrays and raising the CLI's errors."""

from __future__ import annotations

import numpy as np
import pytest

import pbmsim
from pbmsim.errors import SceneError

SCENE = """version: 1
name: api
dim: 2
duration: 1.0
solver: {method: rk4, dt: 0.01}
output: {interval: 0.5}
particles:
  - {name: ball, x: [0, 0], v: [1, 2]}
"""


def test_simulate_returns_frames_as_arrays_per_particle():
    result = pbmsim.simulate(pbmsim.loads(SCENE))
    np.testing.assert_array_equal(result.times, [0.0, 0.5, 1.0])
    x, v = result.particle("ball")
    np.testing.assert_allclose(x[-1], [1.0, 2.0], atol=1e-15)
    assert result.x.shape == (3, 1, 2) and result.run.status == "ok"


def test_loads_raises_the_clis_error_with_positions():
    with pytest.raises(SceneError) as caught:
        pbmsim.loads(SCENE.replace("rk4", "rk5"), file="s.yaml")
    assert str(caught.value).startswith("s.yaml:5:18: 'method' must be one of")


def test_a_lone_surrogate_in_text_is_a_scene_error_with_its_position():
    with pytest.raises(SceneError, match="s.yaml:2:9: the text holds a lone surrogate"):
        pbmsim.loads("version: 1\nname: ab\udfffc\n", file="s.yaml")
