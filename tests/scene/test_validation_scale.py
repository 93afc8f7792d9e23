"""Validation at scale: a scene with thousands of mistakes reports the first `problems` of them
and counts the rest, at a cost that grows with the scene, not with mistakes × names; a slice of
a long chain costs what it selects."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from typer.testing import CliRunner

from pbmsim.cli import app

HEAD = "version: 1\nname: many\nduration: 1\nsolver: {method: euler, dt: 0.01}\n"


def springs_to_unknown_particles(n: int) -> str:
    """n particles p0 … and n springs whose first end is a misspelt pNx."""
    particles = "".join(f"  - {{name: p{i}, x: [{i}, 0, 0]}}\n" for i in range(n))
    springs = "".join(f"  - {{type: spring, a: p{i}x, b: p{(i + 1) % n}}}\n" for i in range(n))
    return f"{HEAD}particles:\n{particles}forces:\n{springs}"


def validate(*paths: Path, env: dict | None = None):
    return CliRunner().invoke(app, ["validate", *map(str, paths)], env=env)


def test_hundreds_of_unknown_spring_ends_are_reported_up_to_the_limit_then_counted(tmp_path: Path):
    scene = tmp_path / "many.yaml"
    scene.write_text(springs_to_unknown_particles(600), encoding="utf-8")
    result = validate(scene)
    lines = result.output.splitlines()
    assert result.exit_code == 2
    assert len(lines) == 201
    assert "unknown particle or group 'p5x' (did you mean 'p5'?)" in lines[5]
    assert lines[-1] == (f"{scene}: … and 400 more problems not shown (the limit problems is 200); fix these "
                         "first, or raise it with --limit problems=N or PBMSIM_MAX_PROBLEMS=N")


def test_the_problems_limit_from_the_environment_sets_how_many_are_shown(tmp_path: Path):
    scene = tmp_path / "many.yaml"
    scene.write_text(springs_to_unknown_particles(50), encoding="utf-8")
    lines = validate(scene, env={"PBMSIM_MAX_PROBLEMS": "3"}).output.splitlines()
    assert len(lines) == 4
    assert lines[-1].startswith(f"{scene}: … and 47 more problems not shown (the limit problems is 3)")


def test_the_problems_of_several_scenes_are_capped_together_with_one_count(tmp_path: Path):
    first, second = tmp_path / "a.yaml", tmp_path / "b.yaml"
    first.write_text(springs_to_unknown_particles(3), encoding="utf-8")
    second.write_text(springs_to_unknown_particles(3), encoding="utf-8")
    lines = validate(first, second, env={"PBMSIM_MAX_PROBLEMS": "4"}).output.splitlines()
    assert [line.split(":")[0] for line in lines[:4]] == [str(first)] * 3 + [str(second)]
    assert len(lines) == 5 and "… and 2 more problems not shown" in lines[-1]


def test_three_thousand_unknown_spring_ends_validate_well_within_a_generous_bound(tmp_path: Path):
    scene = tmp_path / "many.yaml"
    scene.write_text(springs_to_unknown_particles(3000), encoding="utf-8")
    result = subprocess.run([sys.executable, "-m", "pbmsim", "validate", str(scene)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stderr.splitlines()[-1].startswith(f"{scene}: … and 2,800 more problems not shown")


def test_a_thousand_slices_of_a_two_million_particle_chain_validate_within_a_generous_bound(tmp_path: Path):
    pins = "".join(f"      - 'rope[{i * 1000}:{i * 1000 + 5}]'\n" for i in range(1000))
    scene = tmp_path / "slices.yaml"
    scene.write_text(f"{HEAD}generators:\n  - type: chain\n    name: rope\n    n: 2000000\n"
                     f"    start: [0, 0, 0]\n    end: [1, 0, 0]\n    pin:\n{pins}", encoding="utf-8")
    result = subprocess.run([sys.executable, "-m", "pbmsim", "validate", str(scene)],
                            capture_output=True, text=True, timeout=90)
    assert (result.returncode, result.stdout) == (0, "1 scene valid\n"), result.stderr


def test_a_slice_picks_exactly_its_members_and_an_empty_one_is_refused(tmp_path: Path):
    import pbmsim
    from pbmsim.model.build import build

    scene = (f"{HEAD}generators:\n  - {{type: chain, name: rope, n: 10, start: [0, 0, 0], end: [1, 0, 0],"
             " pin: ['rope[2:5]', 'rope[-2:]', 'rope[7]']}\n")
    built = build(pbmsim.loads(scene))
    assert list(built.system.particle_fixed.nonzero()[0]) == [2, 3, 4, 7, 8, 9]
    empty = tmp_path / "empty.yaml"
    empty.write_text(scene.replace("rope[2:5]", "rope[5:2]"), encoding="utf-8")
    assert "the slice '5:2' in 'rope[5:2]' selects no particle" in validate(empty).output
