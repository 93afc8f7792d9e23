"""`pbmsim run` through the real command: outputs, exit codes, protection, determinism."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from helpers import SWING, default_sigint, hanging_cloth
from pbmsim.log.reader import read_log

SCENE = SWING

BLOW_UP = SCENE.replace("method: verlet, dt: 0.001", "method: euler, dt: 0.1").replace("duration: 1.0", "duration: 1000.0")
LONG = SCENE.replace("duration: 1.0", "duration: 10000.0").replace("interval: 0.1", "interval: 0.01")


def pbmsim(*args: str, cwd: Path, env: dict | None = None, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pbmsim", *args],
        cwd=cwd, capture_output=True, text=True, timeout=timeout, env={**os.environ, **(env or {})},
    )


def test_run_writes_the_scene_name_dot_mcap_in_the_current_directory(scene: Path):
    result = pbmsim("run", scene.name, cwd=scene.parent)
    assert result.returncode == 0, result.stderr
    assert "wrote" in result.stdout and "11 frames" in result.stdout
    log = read_log(scene.parent / "swing.mcap")
    assert log.status == "ok" and len(log.frames) == 11
    assert log.scene_bytes == scene.read_bytes()
    assert not list(scene.parent.glob("*.partial"))


def test_run_never_overwrites_an_existing_log_without_force(scene: Path):
    existing = scene.parent / "swing.mcap"
    existing.write_bytes(b"precious")
    result = pbmsim("run", scene.name, cwd=scene.parent)
    assert result.returncode == 2
    assert "--force" in result.stderr and "Traceback" not in result.stderr
    assert existing.read_bytes() == b"precious"
    result = pbmsim("run", scene.name, "--force", "-q", cwd=scene.parent)
    assert result.returncode == 0 and result.stdout == ""
    assert read_log(existing).status == "ok"


def test_run_refuses_to_write_its_log_over_the_scene_file(scene: Path):
    result = pbmsim("run", scene.name, "-o", scene.name, "--force", cwd=scene.parent)
    assert result.returncode == 2
    assert "overwrite the scene file itself" in result.stderr
    assert scene.read_text() == SCENE


@pytest.mark.parametrize(
    "args, message",
    [
        (["--solver", "rk5"], "unknown solver 'rk5' (did you mean 'rk45'?)"),
        (["--dt", "-1"], "--dt must be a positive number of seconds"),
        (["--duration", "nan"], "--duration must be a positive number of seconds"),
    ],
)
def test_bad_overrides_are_one_clear_message_and_exit_2(scene: Path, args, message):
    result = pbmsim("run", scene.name, *args, cwd=scene.parent)
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr
    assert not (scene.parent / "swing.mcap").exists()


def test_overrides_change_the_run_and_are_recorded_in_the_log(scene: Path):
    result = pbmsim("run", scene.name, "--solver", "rk4", "--dt", "0.002", "--duration", "0.5", "-o", "o.mcap", cwd=scene.parent)
    assert result.returncode == 0, result.stderr
    log = read_log(scene.parent / "o.mcap")
    assert (log.run["solver"], log.run["dt"], log.run["duration"]) == ("rk4", "0.002", "0.5")
    assert log.frames[-1].t == 0.5 and len(log.frames) == 6


def test_a_blow_up_exits_3_and_keeps_the_log_marked_failed(tmp_path: Path):
    (tmp_path / "boom.yaml").write_text(BLOW_UP)
    result = pbmsim("run", "boom.yaml", "-o", "boom.mcap", cwd=tmp_path)
    assert result.returncode == 3
    assert "non-finite" in result.stderr and "'bob'" in result.stderr and "Traceback" not in result.stderr
    log = read_log(tmp_path / "boom.mcap")
    assert log.status == "failed" and "non-finite" in log.run_end["reason"]
    assert 0 < len(log.frames) < 10001


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_run_finalizes_its_log_marked_interrupted(tmp_path: Path, sig, code):
    (tmp_path / "long.yaml").write_text(LONG)
    process = subprocess.Popen(
        [sys.executable, "-m", "pbmsim", "run", "long.yaml", "-o", "long.mcap", "-q"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PBMSIM_FLUSH_SECONDS": "0.05"}, preexec_fn=default_sigint,
    )
    partial = tmp_path / "long.mcap.partial"
    deadline = time.monotonic() + 30
    try:
        # Wait until frames reach the disk, i.e. the run loop is under way.
        while not (partial.exists() and partial.stat().st_size > 20_000) and time.monotonic() < deadline:
            time.sleep(0.05)
        process.send_signal(sig)
        _, stderr = process.communicate(timeout=30)
    finally:
        process.kill()  # never leave a runaway simulation behind a failed test
    assert process.returncode == code, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    log = read_log(tmp_path / "long.mcap")
    assert log.status == "interrupted" and len(log.frames) > 0
    assert not partial.exists()


def test_the_same_scene_and_solver_give_bit_identical_frames_across_processes(scene: Path):
    for name in ("a.mcap", "b.mcap"):
        assert pbmsim("run", scene.name, "-o", name, "-q", cwd=scene.parent).returncode == 0
    a, b = read_log(scene.parent / "a.mcap"), read_log(scene.parent / "b.mcap")
    assert [(f.t, f.x.tobytes(), f.v.tobytes()) for f in a.frames] == [(f.t, f.x.tobytes(), f.v.tobytes()) for f in b.frames]
    assert a.diagnostics == b.diagnostics


def test_with_source_date_epoch_two_processes_write_byte_identical_logs_that_hold_what_reproduces_them(
        scene: Path, tmp_path: Path):
    import hashlib
    import platform

    import numpy

    env = {"SOURCE_DATE_EPOCH": "0"}
    outputs = []
    for folder in ("first", "second"):
        (tmp_path / folder).mkdir()
        result = pbmsim("run", str(scene), "-o", "log.mcap", "-q", "--solver", "rk4", "--dt", "0.002",
                        cwd=tmp_path / folder, env=env)
        assert result.returncode == 0, result.stderr
        outputs.append((tmp_path / folder / "log.mcap").read_bytes())
    assert outputs[0] == outputs[1]
    # The log holds everything needed to run it again: versions, settings and the scene's bytes.
    log = read_log(tmp_path / "first" / "log.mcap")
    assert log.scene_bytes == scene.read_bytes() and log.scene_name == scene.name
    assert log.run["scene_sha256"] == hashlib.sha256(scene.read_bytes()).hexdigest()
    assert (log.run["python"], log.run["numpy"]) == (platform.python_version(), numpy.__version__)
    assert all(log.run[key] for key in ("pbmsim", "mcap", "platform", "format"))
    assert (log.run["solver"], log.run["dt"], log.run["duration"], log.run["output_interval"]) == ("rk4", "0.002", "1.0", "0.1")
    assert log.run["command"].endswith("--solver rk4 --dt 0.002")
    assert log.run_end["wall_seconds"] == "0.000000"
    verified = pbmsim("replay", "log.mcap", "--verify", cwd=tmp_path / "first")
    assert verified.returncode == 0 and "bit-identical" in verified.stdout, verified.stdout + verified.stderr


def test_a_step_past_the_stability_limit_is_warned_about_before_the_run(scene: Path):
    result = pbmsim("run", scene.name, "--solver", "rk4", "--dt", "0.2", "--duration", "0.4", "-o", "w.mcap", cwd=scene.parent)
    assert "warning:" in result.stderr and "stability limit" in result.stderr
    quiet = pbmsim("run", scene.name, "--solver", "rk4", "--dt", "0.001", "-o", "q.mcap", cwd=scene.parent)
    assert "warning" not in quiet.stderr


def test_an_adaptive_solver_runs_from_the_command_line_with_tolerances(scene: Path):
    result = pbmsim("run", scene.name, "--solver", "dop853", "--rtol", "1e-9", "-o", "a.mcap", cwd=scene.parent)
    assert result.returncode == 0, result.stderr
    log = read_log(scene.parent / "a.mcap")
    assert (log.run["solver"], log.run["dt"], log.run["rtol"]) == ("dop853", "adaptive", "1e-09")
    refused = pbmsim("run", scene.name, "--solver", "dop853", "--dt", "0.01", cwd=scene.parent)
    assert refused.returncode == 2 and "give --rtol/--atol instead of --dt" in refused.stderr


def test_a_bad_flush_interval_in_the_environment_is_one_clear_message(scene: Path):
    result = pbmsim("run", scene.name, cwd=scene.parent, env={"PBMSIM_FLUSH_SECONDS": "soon"})
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.strip() == "PBMSIM_FLUSH_SECONDS: must be a number of seconds >= 0; got 'soon'"


def _file_size_limit(limit: int):
    """For preexec_fn: files the child writes may grow to ``limit`` bytes; a write past it fails
    with EFBIG (SIGXFSZ, which would kill the child, is ignored) — a disk that fills up."""
    import resource

    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


@pytest.mark.skipif(not hasattr(signal, "SIGXFSZ"), reason="no file size limits on this platform")
def test_a_log_that_runs_out_of_room_is_one_clear_message_and_leaves_nothing_behind(tmp_path: Path):
    # 100,000 frames: far more than the 30 kB the log may grow to (LONG's million frames take
    # the run loop a while to lay out before the first step).
    (tmp_path / "long.yaml").write_text(LONG.replace("duration: 10000.0", "duration: 1000.0"))
    result = subprocess.run(
        [sys.executable, "-m", "pbmsim", "run", "long.yaml", "-o", "long.mcap", "-q"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120, preexec_fn=_file_size_limit(30_000),
        env={**os.environ, "PBMSIM_FLUSH_SECONDS": "0"},
    )
    assert result.returncode == 2, result.stderr
    assert result.stderr.startswith("long.mcap: disk full or file too large while writing ")
    assert result.stderr.endswith("(File too large); the partial log was removed; free some space or choose "
                                  "another place (-o), then run again\n")
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.yaml"]


@pytest.mark.parametrize(("output", "message"), [
    ("notes.txt/run.mcap", "notes.txt is a file, not a directory; choose another place for the log"),
    ("missing/run.mcap", "the directory missing does not exist; create it first"),
    ("logs", "is a directory; give a file name for the log, e.g. run.mcap"),
    ("locked/run.mcap", "the directory locked is not writable; choose another place"),
], ids=["parent-is-a-file", "missing-parent", "a-directory", "unwritable-directory"])
def test_an_output_path_that_cannot_be_written_is_refused_with_exit_2_and_nothing_written(tmp_path, output, message):
    (tmp_path / "swing.yaml").write_text(SCENE)
    (tmp_path / "notes.txt").write_text("keep me")
    (tmp_path / "logs").mkdir()
    (tmp_path / "locked").mkdir(mode=0o500)
    if output.startswith("locked") and os.access(tmp_path / "locked", os.W_OK):
        # Root writes through permissions, but sysfs refuses new files even to root.
        if not Path("/sys/kernel").is_dir():
            pytest.skip("running as root without sysfs: nothing here refuses a write")
        output = "/sys/pbmsim-run.mcap"
        message = f"cannot create {output}.partial: Permission denied; check the directory"
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    result = pbmsim("run", "swing.yaml", "-o", output, cwd=tmp_path)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr == f"{output}: {message}\n"
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before
    assert (tmp_path / "notes.txt").read_text() == "keep me"


def test_limit_options_and_variables_change_what_validate_and_run_accept(scene: Path):
    from typer.testing import CliRunner

    from pbmsim.cli import app

    def invoke(*args, env=None):
        return CliRunner().invoke(app, [str(a) for a in args], env=env)

    tight = invoke("validate", scene, "--limit", "particles=1")
    assert tight.exit_code == 2 and "Traceback" not in tight.output
    assert tight.stderr.endswith("the limit is 1: use fewer or smaller generators, or raise it with "
                                 "--limit particles=N or PBMSIM_MAX_PARTICLES=N\n")
    assert invoke("validate", scene, "--limit", "particles=2").exit_code == 0
    assert invoke("validate", scene, env={"PBMSIM_MAX_PARTICLES": "1"}).exit_code == 2
    assert invoke("validate", scene, "--limit", "particles=2", env={"PBMSIM_MAX_PARTICLES": "1"}).exit_code == 0
    frames = invoke("run", scene, "-o", scene.parent / "f.mcap", "--limit", "frames=3", "--limit", "events=9")
    assert frames.exit_code == 2 and "the run would write 10 frames (1 s, one every 0.1 s); the limit is 3" in frames.stderr
    unknown = invoke("run", scene, "--limit", "frame=3")
    assert unknown.exit_code == 2 and unknown.stderr.startswith("--limit: unknown limit 'frame' (did you mean 'frames'?)")
    bad = invoke("validate", scene, env={"PBMSIM_MAX_FRAMES": "-3"})
    assert bad.exit_code == 2 and bad.stderr == (
        "PBMSIM_MAX_FRAMES: the limit frames must be a whole number >= 1 (e.g. 5000000 or 5e6); got '-3'\n")
    assert not list(scene.parent.glob("*.mcap*"))


#: A cloth of large frames (80×80 particles, 614 kB).
LARGE_CLOTH = hanging_cloth(80, name="large", duration=0.002, interval=0.001)


def test_a_large_scene_logs_the_same_bytes_twice_with_the_frames_of_an_in_process_run(tmp_path: Path):
    import pbmsim as api

    scene = tmp_path / "large.yaml"
    scene.write_text(LARGE_CLOTH)
    env = {"SOURCE_DATE_EPOCH": "0"}
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        result = pbmsim("run", str(scene), "-o", "log.mcap", "-q", cwd=tmp_path / folder, env=env)
        assert result.returncode == 0, result.stderr
    assert (tmp_path / "a" / "log.mcap").read_bytes() == (tmp_path / "b" / "log.mcap").read_bytes()
    log = read_log(tmp_path / "a" / "log.mcap")
    expected = api.simulate(api.loads(LARGE_CLOTH), backend=log.run["backend"])
    assert log.status == "ok" and len(log.frames) == 3 and log.scene_bytes == scene.read_bytes()
    for frame, x, v in zip(log.frames, expected.x, expected.v):  # the frames of an in-process run
        assert frame.x.tobytes() == x.tobytes() and frame.v.tobytes() == v.tobytes()


def test_a_mistake_found_after_the_log_was_opened_leaves_no_log_and_no_process(tmp_path: Path):
    scene = tmp_path / "large.yaml"
    scene.write_text(LARGE_CLOTH)
    result = pbmsim("run", scene.name, "--solver", "rk45", "--dt", "0.001", cwd=tmp_path)
    assert result.returncode == 2 and "is adaptive: give --rtol/--atol instead of --dt" in result.stderr
    assert "Traceback" not in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["large.yaml"]
