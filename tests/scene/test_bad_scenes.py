"""The bad-input catalogue: one small file per error class, with the exact message expected.

Each ``bad/NAME.yaml`` has its expected output in ``bad/NAME.expected`` (``{file}`` stands for
the path as given on the command line)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from pbmsim.cli import app

BAD = Path(__file__).parent / "bad"
CASES = sorted(BAD.glob("*.yaml"))


@pytest.mark.parametrize("scene", CASES, ids=[c.stem for c in CASES])
def test_each_bad_scene_gives_its_exact_message_at_its_position_and_exit_code_2(scene: Path):
    result = CliRunner().invoke(app, ["validate", str(scene)])
    expected = (scene.with_suffix(".expected")).read_text(encoding="utf-8").replace("{file}", str(scene))
    assert result.exit_code == 2
    assert result.output == expected


def test_the_catalogue_covers_every_error_class_the_format_promises():
    names = {c.stem for c in CASES}
    assert {
        "yaml_syntax", "unknown_field", "wrong_type", "out_of_range", "missing_field", "unknown_choice",
        "unknown_name", "duplicate_name", "vector_length", "fixed_with_velocity", "spring_to_itself",
        "expression_attribute", "wall_zero_normal", "wall_behind", "duplicate_key", "python_tag",
    } <= names


def test_every_bad_scene_fails_through_the_real_command_without_a_traceback():
    result = subprocess.run(
        [sys.executable, "-m", "pbmsim", "validate", *map(str, CASES)],
        capture_output=True, text=True, timeout=60,
    )
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    lines = result.stderr.splitlines()
    assert all(line.count(":") >= 3 for line in lines), lines  # file:line:col: message
    assert len(lines) >= len(CASES)


def test_a_directory_or_a_missing_file_is_a_clear_error(tmp_path: Path):
    runner = CliRunner()
    result = runner.invoke(app, ["validate", str(tmp_path)])
    assert result.exit_code == 2
    assert result.output == f"{tmp_path}: this is a directory, not a scene file; give a .yaml file\n"
    result = runner.invoke(app, ["validate", str(tmp_path / "nope.yaml")])
    assert result.exit_code == 2
    assert result.output == f"{tmp_path / 'nope.yaml'}: no such file; check the path\n"
