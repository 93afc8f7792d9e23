"""Golden-log checks: every example scene against its committed log, and how check and --update
behave on changes, missing and damaged goldens."""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import pytest

from helpers import nudge_gravity

from pbmsim import fingerprint
from pbmsim.errors import LogError
from pbmsim.log import read_log
from pbmsim.tools.golden import check_scene, default_scenes, format_check, golden_path, summary_line
from pbmsim.tools.verify import verify

REPO = Path(__file__).resolve().parents[2]
SCENES = default_scenes(REPO)
GOLDEN = REPO / "scenes" / "golden"


def one_ulp_heavier_gravity(monkeypatch) -> None:
    """A deliberate one-ulp change in a force law (the weight m·g nudged towards +inf)."""
    nudge_gravity(monkeypatch)


@pytest.fixture
def projectile(tmp_path) -> Path:
    """A copy of an example scene with gravity, in a directory of its own."""
    scene = tmp_path / "projectile_drag.yaml"
    shutil.copy(REPO / "scenes" / "projectile_drag.yaml", scene)
    return scene


@pytest.mark.parametrize("scene", SCENES, ids=[s.stem for s in SCENES])
def test_every_example_scene_matches_its_golden_log(scene):
    result = check_scene(scene)
    assert result.outcome == "match", format_check(result)


@pytest.mark.parametrize("scene", SCENES, ids=[s.stem for s in SCENES])
def test_replay_verify_passes_on_every_golden_log(scene):
    result = verify(read_log(golden_path(scene)))
    assert result.ok and result.compared > 0, result.mismatch


def test_every_example_scene_has_a_small_golden_log_and_there_are_no_others():
    assert len(SCENES) >= 9
    assert sorted(p.name for p in GOLDEN.glob("*.mcap")) == sorted(f"{s.stem}.mcap" for s in SCENES)
    assert not [p for p in GOLDEN.iterdir() if p.suffix != ".mcap"]  # no temporary files left behind
    for path in GOLDEN.glob("*.mcap"):
        assert path.stat().st_size < 1_000_000, path


def test_a_one_ulp_change_in_gravity_fails_the_check_with_a_first_divergence_report(monkeypatch):
    one_ulp_heavier_gravity(monkeypatch)
    result = check_scene(REPO / "scenes" / "projectile_drag.yaml")
    assert result.outcome == "differ"
    report = format_check(result)
    assert re.search(r"first divergence: t = [0-9.]+ s, particle 'ball', [xv]\[[01]\]: run = \S+, golden = \S+", report)
    assert "worst position error: " in report and "worst velocity error: " in report


def test_update_creates_a_missing_golden_then_leaves_an_unchanged_one_untouched(projectile):
    golden = golden_path(projectile)
    assert check_scene(projectile).outcome == "missing"
    assert check_scene(projectile, update=True).outcome == "created"
    before = (golden.read_bytes(), golden.stat().st_ino, golden.stat().st_mtime_ns)
    assert check_scene(projectile, update=True).outcome == "unchanged"
    assert (golden.read_bytes(), golden.stat().st_ino, golden.stat().st_mtime_ns) == before
    assert check_scene(projectile).outcome == "match"


def test_update_rewrites_a_changed_golden_atomically(projectile, monkeypatch):
    check_scene(projectile, update=True)
    golden = golden_path(projectile)
    inode = golden.stat().st_ino
    one_ulp_heavier_gravity(monkeypatch)
    assert check_scene(projectile, update=True).outcome == "changed"
    assert golden.stat().st_ino != inode  # replaced by rename, not rewritten in place
    assert os.listdir(golden.parent) == [golden.name]  # the temporary file was renamed away
    assert check_scene(projectile).outcome == "match"


def test_the_fresh_run_is_written_to_a_temporary_directory_never_next_to_the_golden(projectile):
    check_scene(projectile, update=True)
    check_scene(projectile)
    assert sorted(os.listdir(projectile.parent)) == ["golden", "projectile_drag.yaml"]
    assert os.listdir(projectile.parent / "golden") == ["projectile_drag.mcap"]


def test_a_golden_directory_can_be_given(projectile, tmp_path):
    elsewhere = tmp_path / "elsewhere"
    result = check_scene(projectile, golden_dir=elsewhere, update=True)
    assert (result.outcome, result.golden) == ("created", elsewhere / "projectile_drag.mcap")
    assert check_scene(projectile, golden_dir=elsewhere).outcome == "match"


def test_the_scene_tolerances_let_a_small_change_pass(projectile, monkeypatch):
    text = projectile.read_text()
    projectile.write_text(text + "check: {atol: 1.0e-12, rtol: 1.0e-12}\n")
    check_scene(projectile, update=True)
    one_ulp_heavier_gravity(monkeypatch)
    result = check_scene(projectile)
    assert result.outcome == "match"
    report = format_check(result)
    assert "match (41 frames, within atol = 1e-12, rtol = 1e-12; the bits differ)" in report
    assert "  the platforms are the same" in report


def test_a_bitwise_match_says_bit_identical_even_when_the_scene_declares_tolerances(projectile):
    projectile.write_text(projectile.read_text() + "check: {atol: 1.0e-12, rtol: 1.0e-12}\n")
    check_scene(projectile, update=True)
    result = check_scene(projectile)
    assert format_check(result) == f"{projectile}: match (41 frames, bit-identical)\n"


def test_when_bits_differ_the_report_names_how_the_golden_platform_differs(projectile, monkeypatch):
    here = fingerprint.fingerprint()
    other = {**here, "cpu": "Intel(R) Xeon(R) Platinum 8375C CPU @ 2.90GHz", "simd": here["simd"] + " X86_V4"}
    with monkeypatch.context() as patch:
        patch.setattr(fingerprint, "fingerprint", lambda: other)
        check_scene(projectile, update=True)
    one_ulp_heavier_gravity(monkeypatch)
    report = format_check(check_scene(projectile))
    assert "differ from" in report
    assert f"  the platforms differ: CPU: {other['cpu']!r} (golden) vs {here['cpu']!r} (run); " in report
    assert f"numpy SIMD targets: {other['simd']!r} (golden) vs {here['simd']!r} (run)" in report


def test_every_log_records_its_platform_fingerprint_and_portability(projectile):
    check_scene(projectile, update=True)
    run = read_log(golden_path(projectile)).run
    assert fingerprint.parse(run["fingerprint"]) == fingerprint.fingerprint()
    assert set(fingerprint.parse(run["fingerprint"])) == set(fingerprint.FIELDS)
    assert run["portable"] == "yes"


def test_a_radau_run_is_recorded_as_not_bit_portable_and_check_says_so(projectile, monkeypatch):
    projectile.write_text(projectile.read_text().replace("{method: rk4, dt: 0.01}", "{method: radau, rtol: 1.0e-8}"))
    check_scene(projectile, update=True)
    assert read_log(golden_path(projectile)).run["portable"].startswith("no: radau solves its Newton systems")
    one_ulp_heavier_gravity(monkeypatch)
    assert "  the golden is not bit-portable: radau solves its Newton systems" in format_check(check_scene(projectile))


def test_a_missing_golden_says_how_to_create_it(projectile):
    result = check_scene(projectile)
    assert format_check(result) == (
        f"{projectile}: no golden log at {golden_path(projectile)}; "
        f"run `pbmsim check --update {projectile}` to create it\n"
    )
    assert not result.ok


def test_other_frame_times_make_the_check_differ_even_where_frames_agree(projectile):
    check_scene(projectile, update=True)
    projectile.write_text(projectile.read_text().replace("duration: 2.0", "duration: 3.0"))
    result = check_scene(projectile)
    assert result.outcome == "differ" and result.comparison.equal  # equal where both have frames
    assert "the frame times differ: run t = 0 … 3 s (61 frames), golden t = 0 … 2 s (41 frames)" in format_check(result)


def test_an_unreadable_golden_is_a_log_error_and_update_replaces_it(projectile):
    golden = golden_path(projectile)
    golden.parent.mkdir()
    golden.write_bytes(b"not a log")
    with pytest.raises(LogError, match="not an MCAP file"):
        check_scene(projectile)
    assert check_scene(projectile, update=True).outcome == "changed"
    assert check_scene(projectile).outcome == "match"


def test_the_summary_line_counts_matches_differences_and_missing_goldens(projectile):
    missing = check_scene(projectile)
    assert summary_line([missing], update=False) == "1 scene: 0 match, 0 differ, 1 missing"
    created = check_scene(projectile, update=True)
    assert summary_line([created], update=True) == "1 scene: 1 created, 0 changed, 0 unchanged"
    assert summary_line([check_scene(projectile)] * 2, update=False) == "2 scenes: 2 match, 0 differ"
