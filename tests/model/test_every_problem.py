"""pbmsim validate says every mistake in one round: the format's own and those only the whole
scene shows (vector lengths, names, wall normals), at the file's positions, without echoes."""

from __future__ import annotations

from pbmsim.limits import current
from pbmsim.model.every_problem import every_problem

BAD = """version: 1
name: bad
dim: 2
duration: 1.0
solver: {method: rk4, dt: 0.01}
particles:
  - {name: a, x: [0, 0, 0]}
  - {name: b, x: [1, 0], mass: -1}
  - {name: c, x: [2, 0]}
forces:
  - {type: gravity}
  - {type: spring, a: a, b: cc, ks: 10}
  - {type: spring, a: a, b: c, ks: -5}
  - {type: spring, a: b, b: c, ks: 10}
walls:
  - {name: floor, point: [0, 0], normal: [0, 0]}
"""


def test_the_formats_mistakes_and_the_whole_scenes_come_in_one_round_in_file_order(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(BAD)
    shown = [str(p) for p in every_problem(path, current())]
    assert shown == [
        f"{path}:7:18: 'x' must have 2 components (the scene's dim); got 3",
        f"{path}:8:32: 'mass' must be greater than 0; got -1",
        f"{path}:12:29: unknown particle or group 'cc' (did you mean 'c'?)",
        f"{path}:13:36: 'ks' must be at least 0; got -5",
        f"{path}:16:42: the wall normal is zero; give a direction such as [0, 1]",
    ]  # and nothing of the spring to 'b', whose own mistake is its mass


def test_a_valid_scene_has_no_problems_and_a_scene_wrong_only_in_its_format_has_just_those(tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text(BAD.split("particles:")[0] + "particles:\n  - {name: a, x: [0, 0]}\n")
    assert every_problem(good, current()) == []
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text(BAD.split("particles:")[0].replace("dt: 0.01", "dt: -1") + "particles:\n  - {name: a, x: [0, 0]}\n")
    assert [p.message for p in every_problem(wrong, current())] == ["'dt' must be greater than 0; got -1"]
