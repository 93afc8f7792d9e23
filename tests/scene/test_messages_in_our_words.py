"""Messages in the project's words, never a library's: a number's leading zeros, a relative
tolerance below what float64 can meet, and nesting past the YAML reader's own bound."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

import pbmsim
from pbmsim.cli import app
from pbmsim.errors import SceneError

SCENE = ("version: 1\nname: words\nduration: 0.1\nsolver: {method: rk45}\noutput: {interval: 0.05}\n"
         "particles:\n  - {name: p, x: [0, 0, 0], v: [1, 0, 0]}\n")


def refused(text: str) -> str:
    with pytest.raises(SceneError) as caught:
        pbmsim.loads(text, file="s.yaml")
    return str(caught.value)


def test_an_integer_with_thousands_of_leading_zeros_is_read_as_its_value():
    scene = pbmsim.loads(SCENE.replace("duration: 0.1", "duration: " + "0" * 5000 + "2"))
    assert scene.spec.duration == 2


def test_an_integer_of_too_many_digits_after_its_zeros_is_out_of_range_in_our_words():
    message = refused(SCENE.replace("duration: 0.1", "duration: -" + "0" * 5000 + "1" * 5000))
    assert message.startswith("s.yaml:3:11: the number -0000")
    assert "is out of range: scene numbers are float64" in message
    assert "sys." not in message


def test_a_relative_tolerance_below_the_float64_floor_is_refused_where_it_is_written():
    message = refused(SCENE.replace("{method: rk45}", "{method: rk45, rtol: 1.0e-20}"))
    assert message == ("s.yaml:4:30: 'rtol' must be at least 2.2204e-14, the smallest tolerance float64 "
                       "arithmetic can meet (100 round-offs); got 1e-20")


@pytest.mark.parametrize("method", ["rk45", "radau"])
def test_a_tiny_rtol_on_the_command_line_runs_without_a_library_warning(tmp_path: Path, method: str):
    scene = tmp_path / "s.yaml"
    scene.write_text(SCENE, encoding="utf-8")
    result = subprocess.run([sys.executable, "-m", "pbmsim", "run", str(scene), "-o", str(tmp_path / "s.mcap"),
                             "-q", "--solver", method, "--rtol", "1e-20"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "Warning" not in result.stderr and ".py" not in result.stderr


def test_flow_nesting_past_the_yaml_readers_bound_is_said_as_nesting_without_a_selector_hint(tmp_path: Path):
    scene = tmp_path / "deep.yaml"
    padding = ("#" + "x" * 99 + "\n") * 700  # long enough that only the fast reader reads it
    scene.write_text(SCENE + padding + "description: " + "[" * 1100 + "]" * 1100 + "\n", encoding="utf-8")
    result = CliRunner().invoke(app, ["validate", str(scene)])
    assert result.exit_code == 2
    assert result.output == (f"{scene}:708:1013: the YAML is nested more than 100 levels deep here; a scene needs "
                             "about 6: flatten it, or raise it with --limit yaml_depth=N or PBMSIM_MAX_YAML_DEPTH=N\n")
    raised = CliRunner().invoke(app, ["validate", str(scene), "--limit", "yaml_depth=5000"])
    assert "(in [ ] and { }, YAML is read at most 1000 levels deep)" in raised.output
    assert "selector" not in result.output + raised.output
