"""Valid but extreme physics: direction vectors of any finite size are directions, a zero one
is refused when the scene is validated, and a particle racing between facing walls stops the run
after a few hundred collision sub-steps rather than a thousand."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import pbmsim
from pbmsim.errors import SceneError, SimulationFailure

VORTEX = """version: 1
name: vortex
duration: 0.5
solver: {method: rk4, dt: 0.01}
output: {interval: 0.1}
particles:
  - {name: p, x: [1, 0, 0.5]}
forces:
  - {type: field, kind: vortex, center: [0, 0, 0], axis: AXIS, strength: 2}
"""

#: The example of the scene format's known limitations: 10^7 m/s in a 1 m box with dt = 1 ms.
BOX = """version: 1
name: box
dim: 2
duration: 1
solver: {method: symplectic_euler, dt: 0.001}
particles:
  - {name: p, x: [0.5, 0.5], v: [1.0e7, 0]}
walls:
  - {name: left, point: [0, 0], normal: [1, 0]}
  - {name: right, point: [1, 0], normal: [-1, 0]}
  - {name: floor, point: [0, 0], normal: [0, 1]}
  - {name: ceiling, point: [0, 1], normal: [0, -1]}
"""


def final_position(axis: str) -> np.ndarray:
    return pbmsim.simulate(pbmsim.loads(VORTEX.replace("AXIS", axis))).x[-1][0]


@pytest.mark.parametrize("axis", ["[0, 0, 1.0e200]", "[0, 0, 1.0e-200]", "[0, 0, 5.0e-324]", "[0, 0, 1.7e308]"])
def test_a_vortex_axis_of_any_finite_size_turns_as_the_unit_axis_does(axis: str):
    expected = final_position("[0, 0, 1]")
    assert np.linalg.norm(expected[:2] - [1, 0]) > 0.1  # it did turn
    assert np.array_equal(final_position(axis), expected)


def test_a_zero_vortex_axis_is_refused_when_the_scene_is_validated():
    with pytest.raises(SceneError) as refused:
        pbmsim.simulate(pbmsim.loads(VORTEX.replace("AXIS", "[0, 0, 0]"), file="v.yaml"))
    assert str(refused.value) == "v.yaml:9:58: the vortex axis is zero; give a direction such as [0, 0, 1]"


def test_a_particle_racing_between_facing_walls_is_stopped_once_its_rate_of_sub_steps_is_hopeless():
    with pytest.raises(SimulationFailure) as failure:
        pbmsim.simulate(pbmsim.loads(BOX))
    reason = failure.value.reason
    assert reason.startswith("more than 1000 collision sub-steps within one step from t = 0 s would be needed: "
                             "the first 100 advanced ")
    assert "at that rate it needs about 10,0" in reason
    assert "'p' on 'left'" in reason and "'p' on 'right'" in reason


def test_the_racing_particle_fails_the_command_with_exit_3_within_a_generous_bound(tmp_path: Path):
    scene = tmp_path / "box.yaml"
    scene.write_text(BOX, encoding="utf-8")
    result = subprocess.run([sys.executable, "-m", "pbmsim", "run", str(scene), "-o", str(tmp_path / "box.mcap"), "-q"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 3
    assert "would be needed" in result.stderr and "marked failed" in result.stderr
