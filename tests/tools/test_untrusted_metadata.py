"""What a log says is untrusted: settings in its metadata that pbmsim never writes are refused
before `replay --verify` re-runs anything, misshapen groups do not break the summary, frame times
that are not finite and increasing are never compared as equal, and `check --update` replaces a
golden it cannot read."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from helpers import SWING
from pbmsim.cli import app
from pbmsim.errors import LogError
from pbmsim.log import LogWriter, read_log
from pbmsim.tools.diff import compare
from pbmsim.log.reader import Log, StateFrame
from pbmsim.tools.replay import format_summary

ADAPTIVE_SWING = SWING.replace("solver: {method: verlet, dt: 0.001}", "solver: {method: rk45, rtol: 1.0e-6, atol: 1.0e-9}")


def rewrite(source: Path, target: Path, *, run: dict | None = None) -> Path:
    """A copy of the log ``source`` whose ``pbmsim.run`` metadata has the values of ``run``."""
    log = read_log(source)
    dim = int(log.run["dim"])
    with LogWriter(target, flush_seconds=math.inf) as writer:
        writer.start(run={**log.run, **(run or {})}, scene_name=log.scene_name, scene_bytes=log.scene_bytes)
        for f in log.frames:
            writer.write_state(f.t, f.step, f.layout, f.x.reshape(-1, dim), f.v.reshape(-1, dim))
        writer.finish(log.run_end)
    return target


def run_scene(tmp_path: Path, text: str, name: str) -> Path:
    scene = tmp_path / f"{name}.yaml"
    scene.write_text(text)
    result = CliRunner().invoke(app, ["run", str(scene), "-o", str(tmp_path / f"{name}.mcap"), "-q"])
    assert result.exit_code == 0, result.output
    return tmp_path / f"{name}.mcap"


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("logs")
    return {"fixed": run_scene(tmp, SWING, "swing"), "adaptive": run_scene(tmp, ADAPTIVE_SWING, "adaptive")}


def verify_process(log: Path) -> subprocess.CompletedProcess:
    # A subprocess with a timeout: the settings refused here made the re-run hang.
    return subprocess.run([sys.executable, "-m", "pbmsim", "replay", str(log), "--verify"],
                          capture_output=True, text=True, timeout=60, env=os.environ.copy())


BAD_SETTINGS = [
    ("fixed", "output_interval", "0"),
    ("fixed", "output_interval", "1e-9"),  # 10⁹ frames
    ("fixed", "duration", "nan"),
    ("fixed", "duration", "inf"),
    ("fixed", "dt", "0"),
    ("fixed", "dt", "-0.001"),
    ("fixed", "dt", "1e-300"),  # 10³⁰⁰ steps
    ("fixed", "backend", "gpu"),
    ("adaptive", "rtol", "nan"),
    ("adaptive", "atol", "0"),
    ("adaptive", "dt", "0.001"),
]


@pytest.mark.parametrize(("which", "key", "value"), BAD_SETTINGS)
def test_verify_refuses_settings_of_the_metadata_that_pbmsim_never_writes_before_re_running(
        tmp_path, logs, which, key, value):
    log = rewrite(logs[which], tmp_path / "bad.mcap", run={key: value})
    result = verify_process(log)
    assert result.returncode == 2, result.stdout + result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith(f"{log}: ") and f"'{key}'" in lines[0]


def test_a_log_rewritten_with_its_own_settings_still_verifies(tmp_path, logs):
    result = verify_process(rewrite(logs["fixed"], tmp_path / "same.mcap"))
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("verified 11 frames bit-identical")


# -- logs built in memory: what the summary and diff make of any Log ---------------------------------


def memory_log(times: list[float], *, offset: float = 0.0, groups: str | None = None, name: str = "a") -> Log:
    """A log of one particle ``p`` in 2-D at x = (t + offset, 0), made without a file."""
    run = {"particle_names": '["p"]', "dim": "2", "solver": "rk4", "dt": "0.01"}
    if groups is not None:
        run["groups"] = groups
    frames = [StateFrame(t, k, 0, np.array([t + offset if k else t, 0.0]), np.zeros(2)) for k, t in enumerate(times)]
    return Log(Path(f"{name}.mcap"), run, {"status": "ok"}, "scene.yaml", b"", frames=frames)


@pytest.mark.parametrize("groups", ['{"g": 5}', '{"g": [1, 2]}', '{"g": {"shape": 7}}',
                                    '{"g": {"shape": [2, "x"]}}', '{"g": {"shape": null}}', "5", "[1, 2]"])
def test_the_summary_of_a_log_with_misshapen_groups_is_refused_or_printed_never_a_crash(groups):
    log = memory_log([0.0, 0.5], groups=groups)
    try:
        text = format_summary(log)
    except LogError:
        return  # refused as corrupt: as good as summarized
    assert "status" in text and "particles     1 in 2-D" in text


@pytest.mark.parametrize("times", [[0.0, 0.1, math.nan, 0.3, 0.4], [0.0, 0.1, math.inf, 0.3],
                                   [0.0, 0.2, 0.1, 0.3], [0.0, 0.1, 0.1, 0.2]])
def test_frame_times_that_are_not_finite_and_increasing_are_never_compared_as_equal(times):
    good = memory_log([0.0, 0.1, 0.2, 0.3, 0.4], name="good")
    bad = memory_log(times, offset=1.0, name="bad")  # every frame after the first 1 m off
    for a, b in ((bad, good), (good, bad)):
        with pytest.raises(LogError, match=r"bad\.mcap: frame \d is at t = .*frame times must be finite and increase"):
            compare(a, b)


# -- a golden that cannot be read ------------------------------------------------------------------


def test_check_update_replaces_a_golden_whose_particle_names_nest_too_deep(tmp_path, logs):
    scene = tmp_path / "swing.yaml"
    scene.write_text(SWING)
    golden = tmp_path / "golden"
    golden.mkdir()
    deep = "[" * 50_000 + "]" * 50_000
    rewrite(logs["fixed"], golden / "swing.mcap", run={"particle_names": deep})
    checked = CliRunner().invoke(app, ["check", str(scene), "--golden", str(golden)])
    assert checked.exit_code == 2 and not isinstance(checked.exception, RecursionError), checked.output
    updated = CliRunner().invoke(app, ["check", "--update", str(scene), "--golden", str(golden)])
    assert updated.exception is None or isinstance(updated.exception, SystemExit), repr(updated.exception)
    assert updated.exit_code == 0, updated.output
    assert f"{scene}: changed {golden / 'swing.mcap'}" in updated.stdout
    assert read_log(golden / "swing.mcap").run["particle_names"] == '["nail","bob"]'
