"""`pbmsim replay`, `diff` and `check` through the command line: outputs, exit codes, and logs
that are truncated (a killed run, a cut file), damaged or not logs at all."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from helpers import nudge_gravity, SWING as SWING_SCENE
from pbmsim.cli import app
from pbmsim.errors import LogError
from pbmsim.log import read_log

REPO = Path(__file__).resolve().parents[2]
GOLDEN = REPO / "scenes" / "golden"
PENDULUM = GOLDEN / "spring_pendulum.mcap"
PROJECTILE = GOLDEN / "projectile_drag.mcap"

SWING = SWING_SCENE.replace("interval: 0.1", "interval: 0.01")


def pbmsim(*args: str | Path, env: dict | None = None):
    """Run a command in-process; stdout and stderr stay apart."""
    result = CliRunner().invoke(app, [str(a) for a in args], env=env)
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception  # a traceback is a bug: let the test show it
    return result


def pbmsim_process(*args: str | Path, cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pbmsim", *map(str, args)],
        cwd=cwd, capture_output=True, text=True, timeout=60, env={**os.environ, **(env or {})},
    )


@pytest.fixture
def swing_log(tmp_path) -> Path:
    """A log of 101 frames, flushed after every message: one chunk per message."""
    scene = tmp_path / "swing.yaml"
    scene.write_text(SWING)
    result = pbmsim("run", scene, "-o", tmp_path / "swing.mcap", "-q", env={"PBMSIM_FLUSH_SECONDS": "0"})
    assert result.exit_code == 0, result.output
    return tmp_path / "swing.mcap"


# -- replay ------------------------------------------------------------------------------------


def test_replay_prints_a_summary_of_the_log():
    result = pbmsim("replay", PENDULUM)
    assert result.exit_code == 0, result.output
    for label in ("scene         spring_pendulum", "scene sha256  ", "solver        verlet, dt = 0.001 s",
                  "output        every 0.02 s for 4.0 s", "frames        201 (t = 0 … 4 s)",
                  "particles     2 in 3-D, 1 nailed", "status        ok", "wall time     "):
        assert label in result.stdout


def test_replay_at_prints_the_state_at_each_requested_frame_time():
    result = pbmsim("replay", PENDULUM, "--at", "0.5", "--at", "1")
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("t = 0.5 s (step 500)\nparticle")
    assert "\nt = 1 s (step 1000)\n" in result.stdout and result.stdout.count("\nbob ") == 2


def test_replay_particle_prints_a_trajectory_as_json():
    result = pbmsim("replay", PENDULUM, "--particle", "bob", "--format", "json")
    doc = json.loads(result.stdout)
    assert doc["particle"] == "bob" and len(doc["frames"]) == 201
    assert doc["frames"][0] == {"t": 0.0, "step": 0, "x": [0.5, -0.8660254037844386, 0.0], "v": [0.0, 0.0, 0.0]}


def test_replay_at_a_time_that_is_not_a_frame_time_lists_the_nearest_frame_times():
    result = pbmsim("replay", PENDULUM, "--at", "0.51")
    assert result.exit_code == 2
    assert result.stderr == ("--at: no frame at t = 0.51 s; the nearest frame times are 0.5 and 0.52 s; replay shows "
                             "logged frames only, it does not interpolate between them\n")


def test_replay_of_an_unknown_particle_suggests_the_nearest_name():
    result = pbmsim("replay", PENDULUM, "--particle", "bbo")
    assert result.exit_code == 2
    assert result.stderr == "--particle: unknown particle or group 'bbo' (did you mean 'bob'?); it has: nail, bob\n"


def test_replay_verify_re_runs_the_scene_and_reports_bit_identical_frames():
    result = pbmsim("replay", PENDULUM, "--verify")
    assert (result.exit_code, result.stdout) == (0, "verified 201 frames bit-identical\n")


def test_replay_verify_exits_1_with_the_first_differing_frame(monkeypatch):
    nudge_gravity(monkeypatch)
    result = pbmsim("replay", PROJECTILE, "--verify")
    assert result.exit_code == 1
    assert "verification failed after" in result.stdout
    assert "differs: particle 'ball', " in result.stdout and ": logged " in result.stdout


def test_replay_verify_cannot_be_combined_with_at():
    result = pbmsim("replay", PENDULUM, "--verify", "--at", "1")
    assert result.exit_code == 2 and result.stderr.startswith("--verify: ")


# -- diff --------------------------------------------------------------------------------------


def test_diff_of_a_log_with_itself_is_equal_and_exits_0():
    result = pbmsim("diff", PENDULUM, PENDULUM)
    assert result.exit_code == 0, result.output
    assert "equal at 201 common frame times" in result.stdout


def test_diff_exits_1_and_names_the_first_divergence(tmp_path, monkeypatch):
    from pbmsim.model.build import build
    from pbmsim.tools.golden import run_to_log
    from pbmsim.scene.scene_file import load_scene

    nudge_gravity(monkeypatch)
    changed = run_to_log(build(load_scene(REPO / "scenes" / "projectile_drag.yaml")), tmp_path / "p.mcap", command=["t"])
    result = pbmsim("diff", changed, PROJECTILE)
    assert result.exit_code == 1
    assert "first divergence: t = " in result.stdout and "particle 'ball'" in result.stdout
    doc = json.loads(pbmsim("diff", changed, PROJECTILE, "--format", "json").stdout)
    assert doc["outcome"] == "differ" and doc["first_divergence"]["particle"] == "ball"
    assert json.loads(pbmsim("diff", changed, PROJECTILE, "--json").stdout) == doc  # the older spelling
    assert pbmsim("diff", changed, PROJECTILE, "--atol", "1e-9").exit_code == 0


def test_diff_of_logs_with_other_particles_exits_1_and_names_them():
    result = pbmsim("diff", PENDULUM, PROJECTILE)
    assert result.exit_code == 1
    assert "the particle sets differ: a is 3-D, b is 2-D; only in a: nail, bob; only in b: ball" in result.stdout


def test_diff_with_a_negative_tolerance_is_bad_input():
    result = pbmsim("diff", PENDULUM, PENDULUM, "--rtol", "-1")
    assert result.exit_code == 2 and result.stderr == "--rtol: --rtol must be a finite number >= 0; got -1.0\n"


def test_diff_reports_both_unreadable_logs_at_once(tmp_path):
    result = pbmsim("diff", tmp_path / "a.mcap", tmp_path / "b.mcap")
    assert result.exit_code == 2
    assert result.stderr.count("no such file") == 2


# -- check -------------------------------------------------------------------------------------


def test_check_without_arguments_checks_every_scene_in_scenes(tmp_path, monkeypatch):
    # Three of the example scenes with their goldens (tests/log/test_golden.py checks them all).
    (tmp_path / "scenes" / "golden").mkdir(parents=True)
    for stem in ("kepler_orbit", "projectile_drag", "resting_ball"):
        shutil.copy(REPO / "scenes" / f"{stem}.yaml", tmp_path / "scenes")
        shutil.copy(REPO / "scenes" / "golden" / f"{stem}.mcap", tmp_path / "scenes" / "golden")
    monkeypatch.chdir(tmp_path)
    result = pbmsim("check")
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines()[-1] == "3 scenes: 3 match, 0 differ"
    assert "scenes/kepler_orbit.yaml: match (127 frames, bit-identical)" in result.stdout


def test_check_of_a_changed_physics_exits_1_with_a_first_divergence_report(monkeypatch):
    nudge_gravity(monkeypatch)
    result = pbmsim("check", REPO / "scenes" / "projectile_drag.yaml", REPO / "scenes" / "kepler_orbit.yaml")
    assert result.exit_code == 1
    assert "projectile_drag.yaml: differ from " in result.stdout
    assert "  first divergence: t = " in result.stdout and "run = " in result.stdout and "golden = " in result.stdout
    assert result.stdout.splitlines()[-1] == "2 scenes: 1 match, 1 differ"


def test_check_update_says_created_then_unchanged(tmp_path):
    scene = tmp_path / "swing.yaml"
    scene.write_text(SWING)
    first = pbmsim("check", "--update", scene)
    assert first.exit_code == 0 and f"{scene}: created {tmp_path / 'golden' / 'swing.mcap'}" in first.stdout
    again = pbmsim("check", "--update", scene)
    assert again.stdout.splitlines()[-1] == "1 scene: 0 created, 0 changed, 1 unchanged"


def test_check_of_a_scene_without_golden_exits_1_and_says_how_to_create_it(tmp_path):
    scene = tmp_path / "swing.yaml"
    scene.write_text(SWING)
    result = pbmsim("check", scene)
    assert result.exit_code == 1
    assert f"run `pbmsim check --update {scene}` to create it" in result.stdout


def test_check_of_a_bad_scene_is_bad_input_with_its_position(tmp_path):
    scene = tmp_path / "bad.yaml"
    scene.write_text(SWING.replace("duration: 1.0", "duration: -1"))
    result = pbmsim("check", scene)
    assert result.exit_code == 2
    assert result.stderr.startswith(f"{scene}:4:11: ")


def test_check_with_no_scenes_here_is_bad_input(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = pbmsim("check")
    assert result.exit_code == 2 and "no scenes given and no scenes/*.yaml here" in result.stderr


# -- truncated, damaged and foreign files -----------------------------------------------------


def frames_flushed(partial: Path) -> int:
    """How many frames a running ``pbmsim run`` has flushed to its partial log so far."""
    if not partial.exists() or partial.stat().st_size < 10_000:
        return 0
    try:
        return len(read_log(partial).frames)
    except LogError:  # caught between the header and the scene attachment
        return 0


def test_a_run_killed_with_sigkill_is_readable_by_replay_and_diff_and_replaced_only_with_force(tmp_path):
    scene = tmp_path / "swing.yaml"
    scene.write_text(SWING.replace("duration: 1.0", "duration: 10000.0"))  # a million frames
    complete = tmp_path / "short.yaml"
    complete.write_text(SWING.replace("duration: 1.0", "duration: 0.5"))
    assert pbmsim("run", complete, "-o", tmp_path / "short.mcap", "-q").exit_code == 0
    partial = tmp_path / "swing.mcap.partial"
    process = subprocess.Popen(
        [sys.executable, "-m", "pbmsim", "run", scene.name, "-q"],
        cwd=tmp_path, env={**os.environ, "PBMSIM_FLUSH_SECONDS": "0.05"},
    )
    try:
        deadline = time.monotonic() + 60  # a bound on the wait, not a timing assertion
        while frames_flushed(partial) <= 60 and time.monotonic() < deadline:  # more than 0.5 s of frames
            time.sleep(0.05)
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait()
    assert process.returncode == -signal.SIGKILL
    summary = pbmsim("replay", partial)
    assert summary.exit_code == 0, summary.output
    assert "status        truncated after t = " in summary.stdout
    diff = pbmsim("diff", partial, tmp_path / "short.mcap")
    assert diff.exit_code == 0, diff.output
    assert "equal at 51 common frame times" in diff.stdout and "a is truncated after t = " in diff.stdout
    verified = pbmsim("replay", partial, "--verify")
    assert verified.exit_code == 0 and "bit-identical (the log is truncated after t = " in verified.stdout
    state = pbmsim("replay", partial, "--at", "0.5", "--format", "csv")
    assert state.exit_code == 0 and "truncated after t = " in state.stderr and state.stdout.startswith("t,particle,")
    # Never mistaken for a finished log: replay says what the .partial file is.
    assert "an unfinished log: the .partial file of a run that was killed or is still running" in summary.stdout
    assert not (tmp_path / "swing.mcap").exists()
    # A new run to the same log refuses while the partial exists, and says what to do ...
    again = pbmsim_process("run", scene.name, "--duration", "0.5", "-q", cwd=tmp_path)
    assert again.returncode == 2 and again.stdout == ""
    assert again.stderr == (f"{tmp_path / 'swing.mcap'}: a partial log from an interrupted run exists at "
                            f"{partial}; pass --force to replace it, or recover it with `pbmsim replay`\n")
    assert partial.exists() and not (tmp_path / "swing.mcap").exists()
    # ... and with --force replaces it: the stale partial is gone, the new log is finished.
    forced = pbmsim_process("run", scene.name, "--duration", "0.5", "-q", "--force", cwd=tmp_path)
    assert forced.returncode == 0, forced.stderr
    assert not partial.exists() and read_log(tmp_path / "swing.mcap").status == "ok"


def test_a_log_cut_at_random_offsets_is_read_up_to_its_last_complete_chunk_or_refused(swing_log, tmp_path):
    data = swing_log.read_bytes()
    cut = tmp_path / "cut.mcap"
    rng = random.Random(3)
    readable = 0
    for offset in sorted(rng.sample(range(len(data)), 25)):
        cut.write_bytes(data[:offset])
        replay = pbmsim("replay", cut)
        diff = pbmsim("diff", cut, swing_log)
        assert replay.exit_code in (0, 2) and diff.exit_code in (0, 1, 2)
        if replay.exit_code == 2:
            assert replay.stderr.startswith(f"{cut}: ") and replay.stderr.count("\n") == 1
            continue
        readable += 1
        assert "status        truncated " in replay.stdout
        assert "truncated" in diff.stdout and diff.exit_code in (0, 1)
        if "truncated after t = " in diff.stdout:
            assert diff.exit_code == 0  # the frames a cut log keeps are exactly the original ones
    assert readable > 10


def test_flipped_bytes_give_a_clear_message_or_the_unchanged_frames(swing_log, tmp_path):
    data = swing_log.read_bytes()
    bad = tmp_path / "bad.mcap"
    rng = random.Random(4)
    errors = 0
    for offset in rng.sample(range(len(data)), 30):
        flipped = bytearray(data)
        flipped[offset] ^= 1 << rng.randrange(8)
        bad.write_bytes(flipped)
        diff = pbmsim("diff", bad, swing_log)
        if diff.exit_code == 2:
            errors += 1
            assert diff.stderr.startswith(f"{bad}: ") and diff.stderr.count("\n") == 1
        else:  # the CRCs are checked: a flip that reads back can only hit bytes without data
            assert diff.exit_code == 0, diff.output
    assert errors > 20


def test_a_file_that_is_not_a_log_gives_one_line_and_exit_2_without_a_traceback(tmp_path):
    (tmp_path / "notes.mcap").write_text("these are notes, not a log\n")
    for args in (["replay", "notes.mcap"], ["diff", "notes.mcap", str(PENDULUM)], ["replay", "notes.mcap", "--verify"]):
        done = pbmsim_process(*args, cwd=tmp_path)
        assert done.returncode == 2, done.stderr
        assert done.stderr == "notes.mcap: not an MCAP file (it starts with b'these ar'); give a log written by `pbmsim run`\n"
        assert done.stdout == ""
