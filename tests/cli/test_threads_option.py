"""`pbmsim run --threads`: the compiled backend's threads, which never change the results."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import hanging_cloth
from pbmsim.log.reader import read_log

CLOTH = hanging_cloth(24, name="cloth", duration=0.02, interval=0.01)


def pbmsim(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pbmsim", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=120, env={**os.environ, "NUMBA_NUM_THREADS": "2"})


@pytest.fixture
def cloth(tmp_path: Path) -> Path:
    path = tmp_path / "cloth.yaml"
    path.write_text(CLOTH)
    return path


def test_a_compiled_run_logs_the_same_frames_on_one_and_on_two_threads(cloth: Path):
    pytest.importorskip("numba")
    for threads in ("1", "2"):
        result = pbmsim("run", cloth.name, "--backend", "compiled", "--threads", threads, "-o", f"t{threads}.mcap", "-q",
                        cwd=cloth.parent)
        assert result.returncode == 0, result.stderr
    one, two = (read_log(cloth.parent / f"t{n}.mcap") for n in ("1", "2"))
    assert one.run["backend"] == two.run["backend"] == "compiled" and len(one.frames) == len(two.frames) == 3
    for a, b in zip(one.frames, two.frames):
        assert a.x.tobytes() == b.x.tobytes() and a.v.tobytes() == b.v.tobytes()


def test_threads_below_one_are_refused_with_the_option_named(cloth: Path):
    result = pbmsim("run", cloth.name, "--threads", "0", cwd=cloth.parent)
    assert result.returncode == 2 and "--threads: must be a whole number >= 1; got 0" in result.stderr
    assert "Traceback" not in result.stderr and not list(cloth.parent.glob("*.mcap*"))


def test_threads_for_a_run_on_numpy_are_a_warning_not_an_error(cloth: Path):
    result = pbmsim("run", cloth.name, "--backend", "numpy", "--threads", "2", "-q", cwd=cloth.parent)
    assert result.returncode == 0, result.stderr
    assert "warning: --threads applies to the compiled backend only; this run is on numpy" in result.stderr
