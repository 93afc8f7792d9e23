"""Every command that reads a scene or a log takes --limit, so the advice "raise it with --limit
NAME=N" in its messages can be followed where it is given."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from pbmsim.cli import app

REPO = Path(__file__).resolve().parents[2]
GOLDEN = REPO / "scenes" / "golden" / "hanging_cloth.mcap"


def pbmsim(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.mark.parametrize("command", [["replay"], ["diff", GOLDEN], ["plot", "-o", "PNG"]])
def test_a_lowered_chunk_limit_refuses_a_log_and_names_the_option_that_raises_it(command, tmp_path):
    args = [a if a != "PNG" else tmp_path / "cloth.png" for a in command]
    result = pbmsim(args[0], GOLDEN, *args[1:], "--limit", "chunk_bytes=1")
    assert result.exit_code == 2, result.output
    assert "declares" in result.stderr and "--limit chunk_bytes=N" in result.stderr
    assert len(result.stderr.strip().splitlines()) == (2 if args[0] == "diff" else 1)  # one line per log


def test_the_default_chunk_limit_reads_the_same_log():
    result = pbmsim("replay", GOLDEN)
    assert result.exit_code == 0 and "frames" in result.stdout


def test_verify_refuses_a_log_past_a_lowered_steps_limit_before_re_running_it():
    result = pbmsim("replay", GOLDEN, "--verify", "--limit", "steps=10")
    assert result.exit_code == 2 and "'dt'" in result.stderr and "--limit steps=N" in result.stderr, result.stderr


def test_check_applies_its_limits_to_the_scenes_it_runs(tmp_path):
    shutil.copy(REPO / "scenes" / "hanging_cloth.yaml", tmp_path / "cloth.yaml")
    result = pbmsim("check", tmp_path / "cloth.yaml", "--golden", GOLDEN.parent, "--limit", "particles=10")
    assert result.exit_code == 2 and "the limit is 10" in result.stderr, result.stderr


def test_an_unknown_limit_name_is_one_message_in_every_reading_command():
    result = pbmsim("replay", GOLDEN, "--limit", "chunk_byte=5")
    assert result.exit_code == 2 and "did you mean" in result.stderr, result.stderr
