"""`pbmsim sweep` against hostile input: a --scheduler that is no Dask scheduler (a web server, a
file URL) is one message and exit 2, never a hang or a traceback; the number of runs is bounded
by the `runs` limit before any combination is built; a large sweep starts running (and writing
sweep.csv) at once, checking each combination only when its turn comes."""

from __future__ import annotations

import csv
import http.server
import os
import signal
import socketserver
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from helpers import SWING, default_sigint

QUICK = SWING.replace("duration: 1.0", "duration: 0.01").replace("interval: 0.1", "interval: 0.01")
VALUES = ",".join(str(100 + i) for i in range(30))
THIRTY_CUBED = ["--set", f"forces.spring.ks={VALUES}", "--set", f"forces.spring.kd={VALUES}",
                "--set", f"particles.bob.mass={VALUES}"]


def sweep(tmp_path: Path, *args: str, env: dict | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    (tmp_path / "s.yaml").write_text(QUICK)
    return subprocess.run([sys.executable, "-m", "pbmsim", "sweep", "s.yaml", "-o", "out", *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=timeout, env={**os.environ, **(env or {})})


def one_message(result: subprocess.CompletedProcess) -> str:
    assert result.returncode == 2, result.stderr
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr, result.stderr
    return result.stderr


@pytest.fixture
def server():
    """Start a loopback TCP server in a thread; yields a function taking a handler class."""
    servers = []

    def start(handler) -> str:
        srv = socketserver.ThreadingTCPServer(("127.0.0.1", 0), handler)
        srv.daemon_threads = True
        threading.Thread(target=srv.serve_forever, daemon=True).start()
        servers.append(srv)
        return f"tcp://127.0.0.1:{srv.server_address[1]}"

    yield start
    for srv in servers:
        srv.shutdown()
        srv.server_close()


class _TalksFirst(socketserver.BaseRequestHandler):
    """A server that answers before it is asked (as some do): its first 8 bytes, read as a Dask
    frame length, say exabytes."""

    def handle(self):
        self.request.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")


class TestSchedulersThatAreNotDask:
    @pytest.mark.parametrize("handler", [http.server.SimpleHTTPRequestHandler, _TalksFirst], ids=["waits", "talks-first"])
    def test_a_web_server_given_as_the_scheduler_is_one_message_and_nothing_is_written(self, tmp_path, server, handler):
        pytest.importorskip("distributed")
        address = server(handler)
        message = one_message(sweep(tmp_path, "--scheduler", address, timeout=90))
        assert message.startswith(f"--scheduler: {address} is not a Dask scheduler (")
        assert not (tmp_path / "out").exists()

    @pytest.mark.parametrize("address", ["file:///x", "tcp://127.0.0.1", "tcp://127.0.0.1:99999", "http://127.0.0.1:80"])
    def test_an_address_dask_does_not_take_is_refused_before_connecting(self, tmp_path, address):
        assert one_message(sweep(tmp_path, "--scheduler", address)) == (
            f"--scheduler: '{address}' is not pool, dask or a Dask address such as tcp://127.0.0.1:8786\n")
        assert not (tmp_path / "out").exists()


class TestTheRunsLimit:
    def test_a_30_by_30_by_30_sweep_is_refused_at_once_with_the_runs_limit(self, tmp_path):
        message = one_message(sweep(tmp_path, *THIRTY_CUBED, timeout=60))
        assert message == ("--set: the sweep would make 27,000 runs (30 × 30 × 30); the limit is 10,000: give fewer "
                           "values, or raise it with --limit runs=N or PBMSIM_MAX_RUNS=N\n")
        assert not (tmp_path / "out").exists()

    def test_the_limit_option_and_variable_set_the_bound(self, tmp_path):
        two = ["--set", "forces.spring.ks=100,200", "--solver", "rk4,verlet"]
        assert "4 runs (2 × 2); the limit is 3" in one_message(sweep(tmp_path, *two, "--limit", "runs=3"))
        assert "4 runs (2 × 2); the limit is 2" in one_message(sweep(tmp_path, *two, env={"PBMSIM_MAX_RUNS": "2"}))
        assert sweep(tmp_path, *two, "-j", "1", "-q", "--limit", "runs=4").returncode == 0


class TestLargeSweepsStartAtOnce:
    def test_a_large_allowed_sweep_writes_its_first_csv_rows_promptly(self, tmp_path):
        (tmp_path / "s.yaml").write_text(QUICK)
        process = subprocess.Popen(
            [sys.executable, "-m", "pbmsim", "sweep", "s.yaml", "-o", "out", "-j", "1", "-q", *THIRTY_CUBED],
            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
            preexec_fn=default_sigint, env={**os.environ, "PBMSIM_MAX_RUNS": "27000"},
        )
        summary = tmp_path / "out" / "sweep.csv"
        lines: list = []
        try:
            deadline = time.monotonic() + 60  # all 27,000 combinations take minutes to build
            while len(lines) < 3 and time.monotonic() < deadline and process.poll() is None:
                time.sleep(0.2)
                if summary.exists():
                    lines = list(csv.reader(summary.open(newline="")))
            os.killpg(process.pid, signal.SIGINT)
            _, stderr = process.communicate(timeout=60)
        finally:
            try:
                os.killpg(process.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        assert len(lines) >= 3, stderr
        assert lines[0][:5] == ["run", "log", "forces.spring.ks", "forces.spring.kd", "particles.bob.mass"]
        assert [row[0] for row in lines[1:3]] == ["0", "1"] and all(row[6] == "ok" for row in lines[1:3])
        assert process.returncode == 130 and "Traceback" not in stderr

    def test_a_combination_that_is_no_valid_scene_is_an_error_row_and_the_others_run(self, tmp_path):
        # Each value is fine with the other's first value; only the last combination has too many frames.
        result = sweep(tmp_path, "--set", "output.interval=0.01,0.0001", "--set", "duration=0.01,10", "-j", "1",
                       env={"PBMSIM_MAX_FRAMES": "1000"})
        assert result.returncode == 3, result.stderr
        with open(tmp_path / "out" / "sweep.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        assert [r["status"] for r in rows] == ["ok", "ok", "ok", "error"]
        assert "frames" in rows[3]["reason"] and not (tmp_path / "out" / rows[3]["log"]).exists()
