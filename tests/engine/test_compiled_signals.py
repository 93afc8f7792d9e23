"""The compiled backend returns to Python often enough for Ctrl-C and SIGTERM to stop a run at
once, and how its steps are split into kernel calls never changes a bit."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import pbmsim
import pbmsim.engine.backends.compiled as compiled
from helpers import default_sigint

pytestmark = pytest.mark.skipif(not compiled.available() or compiled.import_problem() != "",
                                reason="the compiled backend needs a working numba")

REPO = Path(__file__).resolve().parents[2]


def cloth(n: int, *, dt: float, duration: float, interval: float) -> str:
    text = (REPO / "scenes" / "hanging_cloth.yaml").read_text()
    return (text.replace("nx: 10", f"nx: {n}").replace("ny: 10", f"ny: {n}")
            .replace("duration: 2.0", f"duration: {duration}").replace("dt: 0.001", f"dt: {dt}")
            .replace("interval: 0.05", f"interval: {interval}"))


def cpu_seconds(pid: int) -> float:
    """CPU time a process has used [s] (its wall time is no measure on a busy machine)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return time.monotonic()  # no /proc: wall time instead
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def final_state(text: str, backend: str) -> np.ndarray:
    result = pbmsim.simulate(pbmsim.loads(text), backend=backend)
    return np.concatenate([result.x.ravel(), result.v.ravel(), result.times])


def test_a_compiled_run_gives_the_same_bits_however_its_steps_are_split_into_kernel_calls(monkeypatch):
    text = cloth(12, dt=0.001, duration=0.5, interval=0.25)
    whole = final_state(text, "compiled")  # the default split: calls of about CALL_SECONDS
    monkeypatch.setattr(compiled, "CALL_SECONDS", 1e-9)  # one step per call
    monkeypatch.setattr(compiled, "FIRST_CALL_WORK", 1.0)
    single = final_state(text, "compiled")
    monkeypatch.setattr(compiled, "CALL_SECONDS", 1e-4)  # a few steps per call, changing
    some = final_state(text, "compiled")
    assert whole.tobytes() == single.tobytes() == some.tobytes()
    assert whole.tobytes() == final_state(text, "numpy").tobytes()


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_stops_a_compiled_run_of_a_large_cloth_with_a_tiny_dt_within_seconds(tmp_path, sig, code):
    # One frame interval is 10⁶ steps of 6400 particles: many minutes in one kernel call.
    (tmp_path / "big.yaml").write_text(cloth(80, dt=1e-6, duration=10.0, interval=1.0))
    process = subprocess.Popen(
        [sys.executable, "-m", "pbmsim", "run", "big.yaml", "-o", "big.mcap", "-q", "--backend", "compiled"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PBMSIM_FLUSH_SECONDS": "0"}, preexec_fn=default_sigint)
    partial = tmp_path / "big.mcap.partial"
    deadline = time.monotonic() + 60
    while not (partial.exists() and partial.stat().st_size > 100_000) and time.monotonic() < deadline:
        time.sleep(0.05)  # the frame at t = 0 is on disk: the steps to the next one have begun
    # Past numba's start-up (about 1.5 s of CPU), into the kernel's steps.
    started = cpu_seconds(process.pid)
    while cpu_seconds(process.pid) - started < 4.0 and time.monotonic() < deadline + 60:
        time.sleep(0.1)
    process.send_signal(sig)
    try:
        _, err = process.communicate(timeout=20)  # generous (a busy machine): a kernel call is ~0.1 s
    except subprocess.TimeoutExpired:
        process.kill()
        process.communicate()
        pytest.fail("the compiled run did not stop within 20 s of the signal")
    assert process.returncode == code, err
    assert "Traceback" not in err
    assert pbmsim.read_log(tmp_path / "big.mcap").status == "interrupted"
