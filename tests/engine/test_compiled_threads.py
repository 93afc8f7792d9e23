"""The compiled backend on several threads: the same bits as one thread and as numpy, whatever
the thread count, and the thread count a run gets by default or on request.

States are compared bit for bit (their bytes), so that a −0.0 where numpy has +0.0 would fail
too. Three threads need numba's pool to have them: that case runs in a child process started
with ``NUMBA_NUM_THREADS=3``. Speed is measured by benchmarks/perf_threads.py, never here."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

import pbmsim
from pbmsim.errors import SimulationFailure
from pbmsim.engine.backends import compiled
from pbmsim.model.build import build
from pbmsim.run.loop import RunSettings, run
from helpers import scene_text

CLOTH = """
generators:
  - {type: grid, name: cloth, nx: 20, ny: 16, origin: [0, 0, 0], along_i: [1, 0, 0], along_j: [0, 0, 1],
     structural: {ks: 80, kd: 0.3}, shear: {ks: 20, kd: 0.1}, pin: ["cloth[0,0]", "cloth[19,0]"]}
forces:
  - {type: gravity}
  - {type: drag, k: 0.05}
"""


def cloth(method: str = "symplectic_euler", duration: float = 0.3, stiffness: str = "80") -> str:
    body = CLOTH.replace("ks: 80,", f"ks: {stiffness},")
    return scene_text(body, dim=3, method=method, dt=0.002, duration=duration, interval=0.1)


def far_apart_springs_2d() -> str:
    """400 particles in 2-D, springs between particles far apart in numbering (gathered springs)."""
    particles = "".join(f"  - {{name: p{i}, x: [{i * 0.01!r}, {(i % 7) * 0.1!r}]}}\n" for i in range(400))
    springs = "".join(f"  - {{type: spring, a: p{i}, b: p{(i * 97 + 150) % 400}, ks: 40, kd: 0.1}}\n"
                      for i in range(0, 400, 3))
    body = f"particles:\n{particles}forces:\n  - {{type: gravity}}\n{springs}"
    return scene_text(body, dim=2, method="symplectic_euler", dt=0.001, duration=0.1, interval=0.05)


def final_bits(text: str, backend: str, threads: int | None = None) -> bytes:
    built = build(pbmsim.loads(text))
    settings = replace(RunSettings.from_scene(built, backend=backend), threads=threads)
    result = run(built, settings)
    assert result.status == "ok"
    return result.state.tobytes()


def test_a_cloth_run_has_the_same_bits_on_one_and_two_threads_and_on_numpy():
    text = cloth()
    assert final_bits(text, "compiled", 1) == final_bits(text, "numpy")
    assert final_bits(text, "compiled", 2) == final_bits(text, "numpy")


def test_a_cloth_run_on_three_threads_has_the_bits_of_numpy():
    probe = ("import sys; sys.path.insert(0, sys.argv[1]); import hashlib, test_compiled_threads as t\n"
             "print(hashlib.sha256(t.final_bits(t.cloth(), 'compiled', 3)).hexdigest())\n"
             "from pbmsim.engine.backends import compiled; print(compiled.max_threads())")
    here = os.path.dirname(__file__)
    env = {**os.environ, "NUMBA_NUM_THREADS": "3",
           "PYTHONPATH": os.pathsep.join([os.path.join(here, ".."), os.environ.get("PYTHONPATH", "")])}
    child = subprocess.run([sys.executable, "-c", probe, here], capture_output=True, text=True, env=env, timeout=120)
    assert child.returncode == 0, child.stderr
    digest, threads = child.stdout.split()
    import hashlib

    assert threads == "3" and digest == hashlib.sha256(final_bits(cloth(), "numpy")).hexdigest()


def test_a_two_dimensional_scene_of_springs_far_apart_in_numbering_has_the_same_bits_on_two_threads():
    text = far_apart_springs_2d()
    assert final_bits(text, "compiled", 2) == final_bits(text, "numpy")


@pytest.mark.parametrize("method", ["rk4", "verlet"])
def test_solvers_that_evaluate_forces_from_python_get_the_same_bits_on_two_threads(method):
    text = cloth(method, duration=0.1)
    assert final_bits(text, "compiled", 2) == final_bits(text, "numpy")


def test_a_cloth_blowing_up_on_two_threads_stops_at_the_step_and_state_numpy_stops_at():
    text = cloth(duration=2.0, stiffness="1.0e7")
    failures = {}
    for backend, threads in (("numpy", None), ("compiled", 2)):
        built = build(pbmsim.loads(text))
        with pytest.raises(SimulationFailure) as caught:
            run(built, replace(RunSettings.from_scene(built, backend=backend), threads=threads))
        failures[backend] = caught.value
    assert failures["numpy"].reason == failures["compiled"].reason
    assert failures["numpy"].result.steps == failures["compiled"].result.steps
    assert failures["numpy"].result.state.tobytes() == failures["compiled"].result.state.tobytes()


def test_forces_evaluated_on_two_threads_have_the_bits_of_numpy_even_at_rest_without_gravity():
    # At rest at their rest lengths the springs' forces are ±0: the sign of each zero sum
    # depends on the order of additions, fillers included.
    text = cloth().replace("  - {type: gravity}\n", "")
    forces = {}
    for backend, threads in (("numpy", None), ("compiled", 2)):
        built = build(pbmsim.loads(text))
        compiled.attach(built.system, backend, threads=threads)
        y = built.system.get_state()
        forces[backend] = built.system.acceleration(0.0, y).tobytes()
        assert backend == "numpy" or built.system.compiled.threads == 2
    assert forces["numpy"] == forces["compiled"]


@pytest.mark.parametrize("body", [
    "particles:\n  - {name: a, x: [0, 0], v: [1, 2]}\nforces:\n  - {type: gravity}\n",
    "particles:\n  - {name: a, x: [0, 0]}\n  - {name: b, x: [0, 0], v: [0.5, 0]}\n  - {name: c, x: [1, 0], fixed: true}\n"
    "forces:\n  - {type: spring, a: a, b: b, ks: 50, kd: 0.2, rest: 0.3}\n"
    "  - {type: spring, a: b, b: c, ks: 50, kd: 0.2, rest: 0.5}\n  - {type: gravity}\n",
], ids=["one particle, no springs", "coincident ends"])
def test_a_scene_of_fewer_particles_than_threads_has_the_bits_of_numpy_on_two_threads(body):
    text = scene_text(body, dim=2, method="symplectic_euler", dt=0.001, duration=0.2)
    assert final_bits(text, "compiled", 2) == final_bits(text, "numpy")


def test_a_small_scene_runs_on_one_thread_and_a_large_one_on_all_of_numbas_threads_by_default():
    most = compiled.max_threads()
    assert compiled.resolve_threads(None, particles=10, springs=9) == 1
    assert compiled.resolve_threads(None, particles=10_000, springs=40_000) == most
    assert compiled.resolve_threads(1, particles=10_000, springs=40_000) == 1
    assert compiled.resolve_threads(2, particles=10, springs=9) == min(2, most)


def test_a_request_for_more_threads_than_numba_has_gets_numbas_and_zero_threads_are_refused():
    assert compiled.resolve_threads(compiled.max_threads() + 5, particles=10, springs=9) == compiled.max_threads()
    with pytest.raises(ValueError, match="threads must be at least 1, not 0"):
        compiled.resolve_threads(0, particles=10, springs=9)
