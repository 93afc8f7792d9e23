"""Collisions and the Zeno switch as the run loop's output interval varies: recording never
changes the physics; re-landing within a step; the sub-step guard's message."""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import BOUNCING_BALL, FIXED_STEP_SOLVERS, adaptive_text, scene_text
import pbmsim
from pbmsim.model.build import build
from pbmsim.errors import SimulationFailure
from pbmsim.run.loop import Recorder, RunSettings, run

G, KR = 9.81, 0.8
T_INFINITY = math.sqrt(2 / G) * (1 + KR) / (1 - KR)
ADAPTIVE = ["rk45", "dop853", "radau", "bdf"]

#: A 30° incline with friction: a block bouncing down it, a slider resting on it that slides onto
#: the floor (and bounces off it, away from the incline), and a ball bouncing on the floor.
INCLINE = """
particles:
  - {name: block, x: [0, 1], v: [0.5, 0]}
  - {name: slider, x: [-1, 1.5773502691896257], v: [0.8660254037844386, -0.5]}
  - {name: ball, x: [2, 0.6], v: [0.3, 0]}
forces:
  - {type: gravity}
walls:
  - {name: slope, point: [0, 1], normal: [0.5, 0.8660254037844386], friction: 0.2, applies_to: [block, slider],
     restitution: 0}
  - {name: floor, point: [0, 0], normal: [0, 1], restitution: 0.7, friction: 0.3}
"""


def recorded(text: str) -> Recorder:
    built = build(pbmsim.loads(text))
    recorder = Recorder()
    run(built, RunSettings.from_scene(built), sinks=[recorder])
    return recorder


def at_common_times(runs: list[Recorder]) -> list[np.ndarray]:
    """Each run's states at the frame times all runs share."""
    common = set(runs[0].times).intersection(*(r.times for r in runs[1:]))
    return [np.array([s for t, s in zip(r.times, r.states) if t in common]) for r in runs]


def contacts(recorder: Recorder) -> list[float]:
    return [e["t"] for e in recorder.events if e["kind"] == "contact"]


@pytest.mark.parametrize("method", ["rk45", "dop853"])
def test_an_adaptive_ball_bounces_down_to_t_infinity_whatever_the_output_interval(method):
    runs = [recorded(adaptive_text(BOUNCING_BALL, method, rtol=1e-9, atol=1e-12, duration=4.5, interval=interval))
            for interval in (0.01, 0.25)]
    for recorder in runs:
        bounces = [e for e in recorder.events if e["kind"] == "collision"]
        assert bounces[1]["normal_speed"] == pytest.approx(KR * math.sqrt(2 * G), rel=1e-6)
        (rest,) = contacts(recorder)
        # Switching at the last bounce cuts off the time its remaining bounces would take.
        cut = 2 * KR * bounces[-1]["normal_speed"] / (G * (1 - KR))
        assert rest == pytest.approx(T_INFINITY - cut, abs=1e-9)
        assert cut < 1e-3
    assert runs[0].events == runs[1].events  # every bounce at the same time, bit for bit


@pytest.mark.parametrize("method", ADAPTIVE)
@pytest.mark.parametrize("body", [BOUNCING_BALL, INCLINE], ids=["ball", "incline"])
def test_adaptive_runs_with_walls_are_bit_identical_at_common_frame_times_whatever_the_interval(method, body):
    runs = [recorded(adaptive_text(body, method, rtol=1e-8, atol=1e-10, duration=2.0, interval=interval))
            for interval in (0.02, 0.5)]
    first, other = at_common_times(runs)
    assert len(first) == 5
    assert np.array_equal(other, first)
    assert runs[0].events == runs[1].events


@pytest.mark.parametrize("method", FIXED_STEP_SOLVERS)
def test_fixed_step_runs_with_walls_are_bit_identical_at_common_frames_when_the_interval_is_a_multiple_of_dt(method):
    runs = [recorded(scene_text(INCLINE, method=method, dt=0.002, duration=2.0, interval=interval))
            for interval in (0.002, 0.02, 0.5)]
    first, *others = at_common_times(runs)
    assert len(first) == 5
    for states in others:
        assert np.array_equal(states, first)


def test_a_ball_that_lands_again_within_the_step_it_bounced_in_rests_there():
    body = BOUNCING_BALL.replace("restitution: 0.8}", "restitution: 0.8, rest_speed: 1.0e-6}")
    recorder = recorded(scene_text(body, method="rk4", dt=0.01, duration=5.0, interval=0.5))
    (rest,) = contacts(recorder)
    assert T_INFINITY - 0.05 <= rest <= T_INFINITY + 0.01
    assert recorder.states[-1][1] == 0.0 and recorder.states[-1][3] == 0.0


def test_a_particle_trapped_between_facing_walls_fails_with_a_message_that_names_it():
    body = """
    particles:
      - {name: p, x: [0, 0], v: [100, 0]}
    walls:
      - {name: left, point: [-1.0e-7, 0], normal: [1, 0], restitution: 1}
      - {name: right, point: [1.0e-7, 0], normal: [-1, 0], restitution: 1}
    """
    with pytest.raises(SimulationFailure) as failure:
        recorded(scene_text(body, method="verlet", dt=0.01, duration=0.1, interval=0.05))
    reason = failure.value.reason
    assert "collision sub-steps within one step from t = 0 s" in reason
    assert "'p' on 'left'" in reason and "'p' on 'right'" in reason
