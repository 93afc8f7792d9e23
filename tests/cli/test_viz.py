"""`pbmsim run --viz` through the command line, and replay, diff and check on logs that carry
the Foxglove channels (they read the pbmsim channels and ignore the others)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from pbmsim.cli import app

REPO = Path(__file__).resolve().parents[2]
VIZ_TOPICS = {"/viz/particles", "/viz/springs", "/viz/mouse"}


def pbmsim(*args: str | Path):
    result = CliRunner().invoke(app, [str(a) for a in args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result


def topics(path: Path) -> set[str]:
    with open(path, "rb") as f:
        return {c.topic for c in make_reader(f).get_summary().channels.values()}


@pytest.fixture(scope="module")
def rope(tmp_path_factory) -> tuple[Path, Path, Path]:
    """The dragged rope scene, a run of it with --viz and one without."""
    tmp = tmp_path_factory.mktemp("rope")
    scene = tmp / "dragged_rope.yaml"
    shutil.copy(REPO / "scenes" / "dragged_rope.yaml", scene)
    for name, extra in (("viz.mcap", ["--viz"]), ("plain.mcap", [])):
        result = pbmsim("run", scene, "-o", tmp / name, "-q", *extra)
        assert result.exit_code == 0, result.output
    return scene, tmp / "viz.mcap", tmp / "plain.mcap"


def test_run_with_viz_adds_the_foxglove_channels_and_keeps_the_others(rope):
    _, viz, plain = rope
    assert topics(plain) == {"/pbmsim/state", "/pbmsim/diagnostics", "/pbmsim/events"}
    assert topics(viz) == topics(plain) | VIZ_TOPICS


def test_replay_summarizes_and_verifies_a_log_with_viz_channels(rope):
    _, viz, _ = rope
    summary = pbmsim("replay", viz)
    assert summary.exit_code == 0 and "81 (t = 0 … 4 s)" in summary.stdout
    verified = pbmsim("replay", viz, "--verify")
    assert verified.exit_code == 0 and verified.stdout == "verified 81 frames bit-identical\n"
    trajectory = pbmsim("replay", viz, "--particle", "rope[0]", "--format", "csv")
    assert trajectory.exit_code == 0 and len(trajectory.stdout.splitlines()) == 82


def test_diff_finds_a_log_with_viz_equal_to_the_same_run_without(rope):
    _, viz, plain = rope
    for a, b in ((viz, plain), (plain, viz)):
        result = pbmsim("diff", a, b)
        assert result.exit_code == 0, result.output
        assert "equal at 81 common frame times" in result.stdout


def test_check_matches_a_viz_run_against_a_golden_without_viz_and_back(rope, tmp_path):
    scene, viz, plain = rope
    golden = tmp_path / "golden"
    golden.mkdir()
    shutil.copy(plain, golden / "dragged_rope.mcap")
    with_viz = tmp_path / "dragged_rope.yaml"  # the same scene asking for viz channels itself
    with_viz.write_text(scene.read_text().replace("output: {interval: 0.05}", "output: {interval: 0.05, viz: true}"))
    result = pbmsim("check", with_viz, "--golden", golden)
    assert result.exit_code == 0 and "match (81 frames, bit-identical)" in result.stdout
    shutil.copy(viz, golden / "dragged_rope.mcap")
    result = pbmsim("check", scene, "--golden", golden)
    assert result.exit_code == 0 and "match (81 frames, bit-identical)" in result.stdout


def test_viz_every_below_one_is_one_message_and_exit_2(rope, tmp_path):
    scene, _, _ = rope
    result = pbmsim("run", scene, "-o", tmp_path / "x.mcap", "--viz", "--viz-every", "0")
    assert result.exit_code == 2
    assert result.stderr == "--viz-every: must be a whole number >= 1 (1 draws every frame); got 0\n"
    assert not (tmp_path / "x.mcap").exists()
