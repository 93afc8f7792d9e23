"""Where commands write: a log's partial file is locked so that two runs never lose each other's
frames; nothing is overwritten without --force, and --force replaces regular files only; the
scene is recognized as a file (a hard link to it too); every unusable path is one message and
exit 2, before any work."""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from helpers import SWING, default_sigint
from pbmsim.cli import app
from pbmsim.errors import LogError
from pbmsim.log import LogWriter, read_log

RUN = {"command": "pbmsim run s.yaml"}
LONG = SWING.replace("duration: 1.0", "duration: 10000.0").replace("interval: 0.1", "interval: 0.01")


def pbmsim(*args: str | Path, cwd: Path | None = None):
    """The command in this process; an exception other than the exit is a traceback: raised."""
    old = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        result = CliRunner().invoke(app, [str(a) for a in args])
    finally:
        os.chdir(old)
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result


def one_message(result) -> str:
    assert result.exit_code == 2, result.output
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    return result.stderr


def started(path: Path, particles: int = 2, **kwargs) -> LogWriter:
    writer = LogWriter(path, flush_seconds=1e-9, **kwargs)
    writer.start(run=RUN, scene_name="s.yaml", scene_bytes=SWING.encode())
    for i in range(5):
        writer.write_state(i * 0.1, i, 0, np.zeros((particles, 2)), np.ones((particles, 2)))
    return writer


class TestTwoRunsOnOneLog:
    @pytest.mark.parametrize("particles", [2, 20_000], ids=["small-frames", "large-frames"])
    def test_a_second_forced_run_is_refused_while_the_first_writes_and_the_first_keeps_every_frame(
            self, tmp_path, particles):
        path = tmp_path / "run.mcap"
        first = started(path, particles, force=True)
        with pytest.raises(LogError, match="another pbmsim run is writing this log now"):
            LogWriter(path, force=True)
        assert first.finish({"status": "ok"}) == path
        assert len(read_log(path).frames) == 5 and not (tmp_path / "run.mcap.partial").exists()

    def test_a_stale_partial_log_nobody_writes_is_replaced_with_force(self, tmp_path):
        path = tmp_path / "run.mcap"
        (tmp_path / "run.mcap.partial").write_bytes(b"left by a killed run")
        with pytest.raises(LogError, match="partial log from an interrupted run"):
            LogWriter(path)
        assert len(read_log(started(path, force=True).finish({"status": "ok"})).frames) == 5

    def test_a_partial_log_swapped_for_another_file_is_not_published_and_the_message_says_so(self, tmp_path):
        path = tmp_path / "run.mcap"
        writer = started(path)
        (tmp_path / "other").write_bytes(b"not this run's")
        os.replace(tmp_path / "other", tmp_path / "run.mcap.partial")
        with pytest.raises(LogError) as caught:
            writer.finish({"status": "ok"})
        assert "was removed or replaced" in str(caught.value) and "kept at" not in str(caught.value)
        assert not path.exists() and (tmp_path / "run.mcap.partial").read_bytes() == b"not this run's"

    def test_a_second_forced_run_of_the_command_is_refused_and_the_first_log_survives(self, tmp_path):
        (tmp_path / "long.yaml").write_text(LONG)
        first = subprocess.Popen([sys.executable, "-m", "pbmsim", "run", "long.yaml", "-o", "out.mcap", "--force", "-q"],
                                 cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                 preexec_fn=default_sigint, env={**os.environ, "PBMSIM_FLUSH_SECONDS": "0.05"})
        partial = tmp_path / "out.mcap.partial"
        try:
            deadline = time.monotonic() + 30
            while not (partial.exists() and partial.stat().st_size > 5000) and time.monotonic() < deadline:
                time.sleep(0.05)
            second = subprocess.run([sys.executable, "-m", "pbmsim", "run", "long.yaml", "-o", "out.mcap", "--force"],
                                    cwd=tmp_path, capture_output=True, text=True, timeout=60)
            first.send_signal(signal.SIGINT)
            _, stderr = first.communicate(timeout=60)
        finally:
            first.kill()
        assert second.returncode == 2
        assert second.stderr == "out.mcap: another pbmsim run is writing this log now; wait for it to finish or write to another file\n"
        assert first.returncode == 130 and f"the log out.mcap is kept" in stderr
        log = read_log(tmp_path / "out.mcap")
        assert log.status == "interrupted" and len(log.frames) > 1 and not partial.exists()


class TestNeverOverwriteWithoutForce:
    def test_schema_refuses_an_existing_file_and_replaces_it_with_force(self, tmp_path):
        scene = tmp_path / "my_scene.yaml"
        scene.write_text(SWING)
        assert one_message(pbmsim("schema", "-o", scene)) == (
            f"{scene}: the file already exists; pass --force to overwrite it\n")
        assert scene.read_text() == SWING
        assert pbmsim("schema", "-o", scene, "--force").exit_code == 0
        assert scene.read_text().startswith("{")

    def test_bench_refuses_an_existing_csv_before_running(self, tmp_path):
        out = tmp_path / "points.csv"
        out.write_text("mine")
        assert "already exists; pass --force" in one_message(
            pbmsim("bench", "--problem", "kepler", "-s", "rk4", "--quick", "--csv", out))
        assert out.read_text() == "mine"


class TestUnusablePathsAreOneMessage:
    @pytest.mark.parametrize(("where", "message"), [
        ("missing/schema.json", "the directory missing does not exist; create it first"),
        ("a-directory", "is a directory; give a file name for the schema, e.g. scene.schema.json"),
        ("/dev/full", "is a character device, not a regular file"),
    ], ids=["missing-directory", "a-directory", "dev-full"])
    def test_schema_to_a_path_it_cannot_write_is_one_message(self, tmp_path, where, message):
        (tmp_path / "a-directory").mkdir()
        result = pbmsim("schema", "-o", where, cwd=tmp_path)
        assert one_message(result).startswith(f"{where}: {message}")

    def test_schema_into_a_directory_where_nothing_can_be_created_is_one_message(self, tmp_path):
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        target = locked / "schema.json"
        if os.access(locked, os.W_OK):  # root writes through permissions; sysfs refuses even root
            if not Path("/sys/kernel").is_dir():
                pytest.skip("running as root without sysfs: nothing here refuses a write")
            target = Path("/sys/pbmsim-schema.json")
        assert one_message(pbmsim("schema", "-o", target)).startswith(f"{target}: ")
        assert not target.exists() and list(locked.iterdir()) == []

    def test_run_with_an_empty_output_name_is_one_message(self, tmp_path):
        (tmp_path / "s.yaml").write_text(SWING)
        assert "is a directory; give a file name for the log" in one_message(pbmsim("run", "s.yaml", "-o", "", cwd=tmp_path))
        assert sorted(p.name for p in tmp_path.iterdir()) == ["s.yaml"]


class TestForceReplacesRegularFilesOnly:
    @pytest.mark.parametrize("command", [["run", "s.yaml", "-q"], ["new", "flag"], ["schema"]])
    def test_a_fifo_given_as_the_output_is_refused_even_with_force(self, tmp_path, command):
        (tmp_path / "s.yaml").write_text(SWING)
        os.mkfifo(tmp_path / "pipe")
        # A subprocess: opening a FIFO to write would wait for a reader forever.
        result = subprocess.run([sys.executable, "-m", "pbmsim", *command, "-o", "pipe", "--force"], cwd=tmp_path,
                                capture_output=True, text=True, timeout=60)
        assert result.returncode == 2 and result.stderr.count("\n") == 1
        assert result.stderr.startswith("pipe: is a FIFO (named pipe), not a regular file")
        assert stat.S_ISFIFO(os.lstat(tmp_path / "pipe").st_mode)
        assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe", "s.yaml"]


class TestTheSceneIsRecognizedAsAFile:
    def test_a_hard_link_to_the_scene_is_refused_as_the_log_even_with_force(self, tmp_path):
        scene = tmp_path / "s.yaml"
        scene.write_text(SWING)
        os.link(scene, tmp_path / "same.mcap")
        message = one_message(pbmsim("run", "s.yaml", "-o", "same.mcap", "--force", cwd=tmp_path))
        assert message.startswith("same.mcap: the log would overwrite the scene file itself")
        assert os.stat(tmp_path / "same.mcap").st_ino == os.stat(scene).st_ino and scene.read_text() == SWING


class TestDanglingLinks:
    @pytest.mark.parametrize("force", [False, True])
    def test_a_dangling_symlink_as_the_log_is_refused_before_the_run(self, tmp_path, force):
        (tmp_path / "s.yaml").write_text(SWING)
        os.symlink("nowhere/run.mcap", tmp_path / "run.mcap")
        result = pbmsim("run", "s.yaml", "-o", "run.mcap", "-q", *(["--force"] if force else []), cwd=tmp_path)
        assert one_message(result) == ("run.mcap: is a symbolic link to nowhere/run.mcap, which does not exist; "
                                       "remove the link or give another file name for the log\n")
        assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap", "s.yaml"]
        assert os.readlink(tmp_path / "run.mcap") == "nowhere/run.mcap"
