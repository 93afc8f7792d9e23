"""Runs that could not finish are refused before they start: a fixed-step run longer than the
limit ``steps``, or one whose time would stop advancing; an adaptive run stops once it has taken
``steps`` steps; an output interval that writes more frames than the limit is refused when the
scene is validated."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

import pbmsim
from helpers import scene_text
from pbmsim.errors import SimulationFailure
from pbmsim.solvers.base import grid_step

BALL = """
particles:
  - {name: ball, x: [0, 1], v: [1, 0]}
forces:
  - {type: gravity, g: [0, -9.81]}
"""


def pbmsim_cli(*args, cwd, timeout=30) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pbmsim", *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.parametrize("dt, duration", [(1e-300, 1.0), (5e-324, 1.0), (1e-12, 1.0), (1.0, 1e17)])
def test_a_fixed_step_run_of_more_steps_than_the_limit_is_refused_at_validation(tmp_path, dt, duration):
    scene = tmp_path / "long.yaml"
    scene.write_text(scene_text(BALL, dt=dt, duration=duration, interval=duration / 4))
    began = time.monotonic()
    result = pbmsim_cli("validate", scene, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert "solver.dt" in result.stderr and "steps" in result.stderr and "--limit steps=" in result.stderr
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert time.monotonic() - began < 20  # a hang guard, not a timing


def test_a_run_whose_time_would_stop_advancing_is_refused_even_with_the_limit_raised(tmp_path):
    scene = tmp_path / "stuck.yaml"
    scene.write_text(scene_text(BALL, dt=1.0, duration=1e17, interval=2.5e16))
    result = pbmsim_cli("validate", scene, "--limit", "steps=1000000000000000000", cwd=tmp_path)
    assert result.returncode == 2 and "time may stop advancing" in result.stderr, result.stderr


def test_raising_the_steps_limit_admits_a_run_and_lowering_it_refuses_one(tmp_path):
    scene = tmp_path / "ball.yaml"
    scene.write_text(scene_text(BALL, dt=0.001, duration=1.0, interval=0.25))
    assert pbmsim_cli("validate", scene, cwd=tmp_path).returncode == 0
    lowered = pbmsim_cli("validate", scene, "--limit", "steps=999", cwd=tmp_path)
    assert lowered.returncode == 2 and "the limit is 999" in lowered.stderr, lowered.stderr


def test_a_dt_override_that_makes_the_run_too_long_is_refused_naming_the_option(tmp_path):
    scene = tmp_path / "ball.yaml"
    scene.write_text(scene_text(BALL, dt=0.01, duration=1.0, interval=0.25))
    result = pbmsim_cli("run", scene, "--dt", "1e-300", "-o", tmp_path / "out.mcap", cwd=tmp_path)
    assert result.returncode == 2 and result.stderr.startswith("--dt:"), result.stderr
    assert not (tmp_path / "out.mcap").exists() and not list(tmp_path.glob("*.partial"))


def test_a_duration_override_that_makes_the_run_too_long_is_refused_naming_the_option(tmp_path):
    scene = tmp_path / "ball.yaml"
    scene.write_text(scene_text(BALL, dt=0.01, duration=1.0, interval=0.25))
    result = pbmsim_cli("run", scene, "--duration", "1e12", "-o", tmp_path / "out.mcap", cwd=tmp_path)
    assert result.returncode == 2 and result.stderr.startswith("--duration:"), result.stderr


def test_an_adaptive_run_stops_as_failed_once_it_has_taken_the_limit_of_steps(tmp_path):
    scene = tmp_path / "ball.yaml"
    body = BALL + "  - {type: drag, k: 5}\n"  # an exponential: no step of rk45 is exact
    scene.write_text(scene_text(body, method="rk45", dt=0.01, duration=1.0, interval=0.25).replace(", dt: 0.01", ""))
    out = tmp_path / "out.mcap"
    result = pbmsim_cli("run", scene, "--rtol", "1e-12", "--limit", "steps=20", "-o", out, cwd=tmp_path)
    assert result.returncode == 3, result.stderr
    assert "more than 20 steps in all" in result.stderr and "--limit steps=" in result.stderr
    assert pbmsim.read_log(out).status == "failed"


def test_a_grid_step_below_the_resolution_of_time_is_a_failure_not_an_endless_loop():
    with pytest.raises(SimulationFailure, match="time no longer advances"):
        grid_step(2.0**60, 0, 1.0, 2.0**61, 1e-9)


def test_an_output_interval_writing_more_frames_than_the_limit_is_refused_at_validation(tmp_path):
    scene = tmp_path / "frames.yaml"
    scene.write_text(scene_text(BALL, dt=0.01, duration=1.0, interval=1e-12))
    began = time.monotonic()
    result = pbmsim_cli("validate", scene, cwd=tmp_path)
    assert result.returncode == 2 and "output.interval" in result.stderr and "frames" in result.stderr, result.stderr
    assert time.monotonic() - began < 20  # a hang guard, not a timing
