"""The stability warning describes the step the run takes, with the digits its inequality needs."""

from __future__ import annotations

import math
import re

import pytest
from typer.testing import CliRunner

from helpers import SWING, build_text
from pbmsim.cli import app
from pbmsim.engine.stability import DAMPING_LIMIT, UNDAMPED_LIMIT, stability_advice, step_taken
from pbmsim.run.loop import RunSettings

OMEGA = math.sqrt(1000.0)  # SWING's bob: ks = 1000 N/m to a nail, m = 1 kg [rad/s]


def warning_of(tmp_path, scene: str, *args: str) -> str:
    path = tmp_path / "swing.yaml"
    path.write_text(scene)
    result = CliRunner().invoke(app, ["run", str(path), "-o", str(tmp_path / "out.mcap"), "-q", *args])
    assert result.exit_code == 0, result.output
    return result.stderr


def test_frames_closer_than_dt_are_the_step_the_warning_checks_and_names(tmp_path):
    # solver.dt = 0.5 s, frames every 0.1 s: every step is 0.1 s (hω = 3.16 > 2√2 for rk4).
    scene = SWING.replace("method: verlet, dt: 0.001", "method: rk4, dt: 0.5")
    stderr = warning_of(tmp_path, scene)
    assert "a step of 0.1 s (solver.dt = 0.5 s" in stderr and "hω = 3.16 > 2.83" in stderr
    assert "dt = 0.5 s is past" not in stderr


def test_no_warning_when_the_frames_cap_the_step_below_the_limit(tmp_path):
    # Frames every 0.02 s cap solver.dt = 0.5 s to 0.02 s: hω = 0.63, stable for rk4.
    scene = SWING.replace("method: verlet, dt: 0.001", "method: rk4, dt: 0.5").replace("interval: 0.1", "interval: 0.02")
    assert "warning" not in warning_of(tmp_path, scene)


def test_a_dt_below_the_frame_interval_is_the_step_itself(tmp_path):
    stderr = warning_of(tmp_path, SWING, "--solver", "rk4", "--dt", "0.09")
    assert "a step of 0.09 s is past rk4's stability limit" in stderr and "solver.dt" not in stderr


def test_a_drag_s_keys_between_frames_shorten_the_step_too():
    # A drag's keys every 0.03 s over the whole run are landed on: no step is longer.
    keys = "\n".join(f"      - {{t: {0.03 * k:.2f}, x: [{k}, 0]}}" for k in range(11))
    body = f"""
particles:
  - {{name: p, x: [0, 0]}}
events:
  - kind: drag
    from: 0
    until: 0.3
    particle: p
    ks: 10
    path:
{keys}
"""
    built = build_text(body, duration=0.3, method="rk4", dt=0.2, interval=0.3)
    settings = RunSettings.from_scene(built)
    assert step_taken(settings, built.timeline) == pytest.approx(0.03, rel=1e-12)
    assert step_taken(settings) == 0.2


def shown_inequality(advice: str, label: str) -> tuple[str, str]:
    found = re.search(re.escape(label) + r" = ([0-9.e+-]+) > ([0-9.e+-]+)\)", advice)
    assert found, advice
    return found.group(1), found.group(2)


@pytest.mark.parametrize("method", UNDAMPED_LIMIT)
def test_h_omega_just_past_the_limit_is_printed_with_the_digits_that_make_it_visibly_larger(method):
    system = build_text("particles:\n  - {name: nail, x: [0, 0], fixed: true}\n  - {name: bob, x: [1, 0]}\n"
                        "forces:\n  - {type: spring, a: nail, b: bob, ks: 1000}\n").system
    for excess in (2e-4, 1e-7):
        h = UNDAMPED_LIMIT[method] * (1 + excess) / OMEGA
        value, limit = shown_inequality(stability_advice(system, method, h), "hω")
        assert float(value) > float(limit), (value, limit)
        assert len(value) <= len(f"{h * OMEGA:.17g}")


def test_two_point_zero_zero_zero_four_is_not_shown_as_two():
    system = build_text("particles:\n  - {name: nail, x: [0, 0], fixed: true}\n  - {name: bob, x: [1, 0]}\n"
                        "forces:\n  - {type: spring, a: nail, b: bob, ks: 1000}\n").system
    advice = stability_advice(system, "verlet", 2.0004 / OMEGA)
    assert "hω = 2.0004 > 2)" in advice and "hω = 2 > 2" not in advice


@pytest.mark.parametrize("method", DAMPING_LIMIT)
def test_the_damping_rate_just_past_its_limit_is_printed_visibly_larger_too(method):
    system = build_text("particles:\n  - {name: p, x: [0, 0]}\nforces:\n  - {type: drag, k: 1000}\n").system
    h = DAMPING_LIMIT[method] * (1 + 1e-6) / 1000.0
    value, limit = shown_inequality(stability_advice(system, method, h), "h·rate")
    assert float(value) > float(limit), (value, limit)
