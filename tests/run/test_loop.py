"""The run loop owns what a run changes: a built scene runs to the same bits however often it
runs, and its sinks are handed the system whenever the run rebuilds it."""

from __future__ import annotations

import numpy as np
import pytest

import pbmsim
from pbmsim.model.build import build
from pbmsim.run.loop import Recorder, RunSettings, Sink, run

from helpers import BOUNCING_BALL, scene_text

#: A ball that bounces and comes to rest on the floor: the run ends with a resting contact.
RESTING = scene_text(BOUNCING_BALL, method="symplectic_euler", dt=0.001, duration=10.0)

#: A timeline that creates a particle, attaches it by a spring and detaches it again.
GROWING = scene_text("""
particles:
  - {name: a, x: [0, 0], fixed: true}
  - {name: b, x: [1, 0]}
forces:
  - {type: gravity}
  - {type: spring, name: ab, a: a, b: b, ks: 50, kd: 0.1}
events:
  - {at: 0.2, kind: create, particle: {name: c, x: [2, 0]}}
  - {at: 0.3, kind: attach, spring: bc, a: b, b: c, ks: 40, kd: 0.1}
  - {at: 0.6, kind: detach, spring: bc}
""", method="rk4", dt=0.002, duration=1.0)


def _frames(built, backend="numpy") -> bytes:
    """Every frame's state, as bytes one after another (a create changes their size)."""
    recorder = Recorder()
    run(built, RunSettings.from_scene(built, backend=backend), sinks=[recorder])
    return b"".join(state.tobytes() for state in recorder.states)


@pytest.mark.parametrize("text", [RESTING, GROWING], ids=["resting-contact", "timeline"])
def test_a_built_scene_runs_twice_to_the_same_bits_and_is_left_as_it_was_built(text):
    built = build(pbmsim.loads(text))
    system = built.system
    state, names = system.get_state(), list(system.particle_names)
    contact = None if system.walls is None else system.walls.contact.copy()
    first, second = _frames(built), _frames(built)
    assert first == second
    assert built.system is system and system.get_state().tobytes() == state.tobytes() and system.time == 0.0
    assert list(system.particle_names) == names and system.compiled is None
    if contact is not None:
        assert np.array_equal(system.walls.contact, contact)


def test_the_resting_scene_does_end_in_contact_so_a_leak_would_show():
    recorder = Recorder()
    built = build(pbmsim.loads(RESTING))
    run(built, RunSettings.from_scene(built, backend="numpy"), sinks=[recorder])
    assert any(e["kind"] == "contact" for e in recorder.events)


def test_a_compiled_run_leaves_the_built_system_on_numpy():
    pytest.importorskip("numba")
    built = build(pbmsim.loads(RESTING))
    compiled = _frames(built, backend="compiled")
    assert built.system.compiled is None
    assert compiled == _frames(built)


class _Systems(Sink):
    def __init__(self):
        self.seen: list[tuple[float, int, int]] = []

    def system(self, t, system):
        springs = sum(f.count for f in system.forces if f.kind == "spring")
        self.seen.append((t, system.n_particles, springs))


def test_sinks_get_the_system_at_the_start_and_after_every_rebuild():
    built = build(pbmsim.loads(GROWING))
    sink = _Systems()
    run(built, RunSettings.from_scene(built, backend="numpy"), sinks=[sink])
    assert sink.seen == [(0.0, 2, 1), (0.2, 3, 1), (0.3, 3, 2), (0.6, 3, 1)]
