"""Symplectic Euler on numpy takes a frame's steps in one ``advance`` call: the same steps, bits,
counts and failure reports as the run loop stepping one step at a time."""

import numpy as np
import pytest

import pbmsim
from pbmsim.engine.build import build
from pbmsim.errors import SimulationFailure
from pbmsim.run.loop import RunSettings, run
from pbmsim.solvers import symplectic

from helpers import BOUNCING_BALL, scene_text

ADVANCE_HERE = symplectic.SymplecticEuler._advance_here

CHAIN = """
generators:
  - {type: chain, name: rope, n: 12, start: [0, 0], end: [1.1, 0], pin: ["rope[0]"], ks: 300, kd: 0.2}
forces:
  - {type: gravity}
  - {type: drag, k: 0.01}
"""


def _run(text, monkeypatch, *, one_by_one: bool):
    """(result, advance calls) of a numpy run; ``one_by_one``: with ``advance`` declining."""
    calls = []

    def counted(self, *args):
        calls.append(args[0])
        return None if one_by_one else ADVANCE_HERE(self, *args)

    monkeypatch.setattr(symplectic.SymplecticEuler, "_advance_here", counted)
    built = build(pbmsim.loads(text))
    try:
        return run(built, RunSettings.from_scene(built, backend="numpy")), calls
    except SimulationFailure as failure:
        return failure, calls


def test_a_frame_of_steps_in_one_call_gives_the_run_loops_states_counts_and_times(monkeypatch):
    # dt does not divide the interval: each frame ends with a shortened step.
    text = scene_text(CHAIN, method="symplectic_euler", dt=0.0007, duration=0.5, interval=0.05)
    stepped, _ = _run(text, monkeypatch, one_by_one=True)
    advanced, calls = _run(text, monkeypatch, one_by_one=False)
    assert len(calls) == advanced.frames - 1  # one call per frame after the first
    assert np.array_equal(advanced.state, stepped.state)
    assert (advanced.t_end, advanced.steps, advanced.nfev, advanced.frames) == (
        stepped.t_end, stepped.steps, stepped.nfev, stepped.frames)


def test_a_blow_up_inside_a_call_reports_the_step_time_and_state_of_the_run_loop(monkeypatch):
    stiff = CHAIN.replace("ks: 300", "ks: 3.0e8")
    text = scene_text(stiff, method="symplectic_euler", dt=0.001, duration=2.0, interval=0.1)
    stepped, _ = _run(text, monkeypatch, one_by_one=True)
    advanced, _ = _run(text, monkeypatch, one_by_one=False)
    assert isinstance(stepped, SimulationFailure) and isinstance(advanced, SimulationFailure)
    assert advanced.reason == stepped.reason and advanced.time == stepped.time
    assert advanced.result.steps == stepped.result.steps
    assert np.array_equal(advanced.result.state, stepped.result.state)


def test_a_scene_with_walls_steps_through_the_run_loop_so_collisions_are_handled_between_steps(monkeypatch):
    text = scene_text(BOUNCING_BALL, method="symplectic_euler", dt=0.001, duration=0.5)
    result, calls = _run(text, monkeypatch, one_by_one=False)
    assert calls == [] and result.status == "ok"


def test_an_interrupt_inside_a_call_reports_the_last_frame_and_its_state(monkeypatch):
    text = scene_text(CHAIN, method="symplectic_euler", dt=0.001, duration=0.5, interval=0.1)
    built = build(pbmsim.loads(text))
    frames = []

    class Frames:
        def frame(self, t, step, y, diagnostics):
            frames.append((t, y.copy()))

        def event(self, t, event):
            pass

    step = symplectic.SymplecticEuler.step

    def interrupted(self, t, y, h):
        if t > 0.25:
            raise KeyboardInterrupt
        return step(self, t, y, h)

    monkeypatch.setattr(symplectic.SymplecticEuler, "step", interrupted)
    with pytest.raises(KeyboardInterrupt) as caught:
        run(built, RunSettings.from_scene(built, backend="numpy"), sinks=[Frames()])
    result = caught.value.result
    assert result.status == "interrupted" and result.t_end == frames[-1][0] == pytest.approx(0.2)
    assert np.array_equal(result.state, frames[-1][1])
