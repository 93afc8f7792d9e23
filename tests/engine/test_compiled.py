"""The compiled backend (numba): the same numbers as numpy, bit for bit, and honest fallbacks.

These tests need numba (it is in the ``test`` extra); ``test_without_numba_...`` simulates its
absence. Speed is measured by benchmarks/performance.py, never here."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import pbmsim
from pbmsim.errors import SceneError, SimulationFailure
from pbmsim.engine.backends import compiled
from pbmsim.engine.backends import offset_runs
from pbmsim.model.build import build
from pbmsim.run.loop import RunSettings, run
from helpers import scene_text

SCENES = sorted((Path(__file__).parents[2] / "scenes").glob("*.yaml"))

DAMPED_CLOTH_3D = """
generators:
  - {type: grid, name: cloth, nx: 7, ny: 5, origin: [0, 0, 0], along_i: [1, 0, 0], along_j: [0, 0, 1],
     structural: {ks: 80, kd: 0.3}, shear: {ks: 20, kd: 0.1}, pin: ["cloth[0,0]", "cloth[6,0]"]}
forces:
  - {type: gravity}
  - {type: drag, k: 0.05}
"""

COINCIDENT_2D = """
particles:
  - {name: a, x: [0, 0]}
  - {name: b, x: [0, 0], v: [0.5, 0]}
  - {name: c, x: [1, 0], fixed: true}
forces:
  - {type: spring, a: a, b: b, ks: 50, kd: 0.2, rest: 0.3}
  - {type: spring, a: b, b: c, ks: 50, kd: 0.2}
  - {type: gravity}
"""


def _states(text: str, backend: str, **overrides):
    result = pbmsim.simulate(pbmsim.loads(text), backend=backend, **overrides)
    return result.x, result.v


def _assert_bit_identical(text: str, **overrides):
    x0, v0 = _states(text, "numpy", **overrides)
    x1, v1 = _states(text, "compiled", **overrides)
    assert np.array_equal(x0, x1, equal_nan=True) and np.array_equal(v0, v1, equal_nan=True)


def _assert_same_failure(text: str):
    """Both backends stop at the same step, for the same reason, with the same last state."""
    failures = {}
    for backend in ("numpy", "compiled"):
        built = build(pbmsim.loads(text))
        with pytest.raises(SimulationFailure) as caught:
            run(built, RunSettings.from_scene(built, backend=backend))
        failures[backend] = caught.value
    assert failures["numpy"].reason == failures["compiled"].reason
    assert failures["numpy"].result.steps == failures["compiled"].result.steps
    assert np.array_equal(failures["numpy"].result.state, failures["compiled"].result.state)


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: p.stem)
def test_every_example_scene_gives_bit_identical_frames_on_both_backends(scene):
    _assert_bit_identical(scene.read_text())


@pytest.mark.parametrize("size", ["7x5", "20x16"])  # 20×16: its spring families are offset runs
@pytest.mark.parametrize("method", ["symplectic_euler", "verlet", "rk4", "euler", "midpoint", "implicit_euler"])
def test_a_damped_3d_cloth_with_drag_is_bit_identical_on_both_backends_for_every_fixed_step_solver(method, size):
    nx, ny = size.split("x")
    cloth = DAMPED_CLOTH_3D.replace("nx: 7, ny: 5", f"nx: {nx}, ny: {ny}").replace("cloth[6,0]", f"cloth[{int(nx) - 1},0]")
    _assert_bit_identical(scene_text(cloth, dim=3, method=method, dt=0.002, duration=0.5))


def test_a_cloth_blowing_up_on_offset_runs_stops_at_the_same_step_and_state_on_both_backends():
    stiff = DAMPED_CLOTH_3D.replace("nx: 7, ny: 5", "nx: 20, ny: 16").replace("cloth[6,0]", "cloth[19,0]")
    stiff = stiff.replace("ks: 80,", "ks: 1.0e7,")
    text = scene_text(stiff, dim=3, method="symplectic_euler", dt=0.01, duration=5.0)
    assert next(f for f in build(pbmsim.loads(text)).system.forces if f.kind == "spring").runs is not None
    _assert_same_failure(text)


def _layouts(monkeypatch, layout: str) -> None:
    """``gathered``: no offset runs (offset_runs.py), so a generated cloth's springs are gathered."""
    if layout == "gathered":
        monkeypatch.setattr(offset_runs, "MIN_RUN", 10**9)


@pytest.mark.parametrize("layout", ["runs", "gathered"])
def test_a_cloth_of_several_blocks_of_springs_is_bit_identical_on_both_backends(monkeypatch, layout):
    from pbmsim.engine.backends.offset_runs import BLOCK

    _layouts(monkeypatch, layout)
    cloth = DAMPED_CLOTH_3D.replace("nx: 7, ny: 5", "nx: 60, ny: 50").replace('"cloth[6,0]"', '"cloth[59,0]"')
    text = scene_text(cloth, dim=3, method="symplectic_euler", dt=0.002, duration=0.02, interval=0.01)
    springs = next(f for f in build(pbmsim.loads(text)).system.forces if f.kind == "spring")
    assert springs.count > BLOCK and (springs.runs is not None) == (layout == "runs")
    _assert_bit_identical(text)


def test_springs_between_particles_far_apart_in_numbering_are_bit_identical_on_both_backends():
    # 400 particles, 30 springs each joining particles ~100–300 apart: numpy adds them with
    # gathered springs, added by np.add.at in the same order as the compiled loop.
    particles = "".join(f"  - {{name: p{i}, x: [{i * 0.01!r}, {(i % 7) * 0.1!r}]}}\n" for i in range(400))
    springs = "".join(f"  - {{type: spring, a: p{i}, b: p{(i * 97 + 150) % 400}, ks: 40, kd: 0.1}}\n"
                      for i in range(0, 400, 13))
    body = f"particles:\n{particles}forces:\n  - {{type: gravity}}\n{springs}"
    _assert_bit_identical(scene_text(body, dim=2, method="symplectic_euler", dt=0.001, duration=0.2))


@pytest.mark.parametrize("layout", ["runs", "gathered"])
def test_a_damped_cloth_whose_last_block_is_small_is_bit_identical_on_both_backends(monkeypatch, layout):
    # 8251 springs: as runs, two blocks of about 4200 slots; gathered, one pass over all of them.
    _layouts(monkeypatch, layout)
    cloth = DAMPED_CLOTH_3D.replace("nx: 7, ny: 5", "nx: 41, ny: 52").replace('"cloth[6,0]"', '"cloth[40,0]"')
    text = scene_text(cloth, dim=3, method="symplectic_euler", dt=0.002, duration=0.01, interval=0.01)
    assert build(pbmsim.loads(text)).spring_count == 8251
    _assert_bit_identical(text)


def test_coincident_spring_ends_in_2d_are_bit_identical_on_both_backends():
    _assert_bit_identical(scene_text(COINCIDENT_2D, dim=2, method="symplectic_euler", dt=0.001, duration=0.3))


def test_the_compiled_run_loop_takes_many_steps_per_call_and_lands_on_every_frame():
    built = build(pbmsim.loads(scene_text(DAMPED_CLOTH_3D, dim=3, method="symplectic_euler", dt=0.003,
                                          duration=0.25, interval=0.1)))
    settings = RunSettings.from_scene(built, backend="compiled")
    result = run(built, settings)
    assert settings.backend == "compiled" and result.status == "ok"
    # 0.1/0.003 is not whole: each frame interval ends with one shortened step.
    assert result.steps == 3 * 34 - (34 - 17)  # 34 + 34 + 17 steps for 0.1 + 0.1 + 0.05 s
    assert result.nfev == result.steps


def test_a_blow_up_on_the_compiled_path_names_the_same_time_and_particle_as_numpy():
    text = scene_text(
        "particles:\n  - {name: a, x: [0, 0]}\n  - {name: b, x: [1, 0]}\n"
        "forces:\n  - {type: spring, a: a, b: b, ks: 1.0e6, rest: 0.5}\n  - {type: gravity}\n",
        dim=2, method="symplectic_euler", dt=0.01, duration=5.0,
    )
    _assert_same_failure(text)


def test_auto_chooses_numpy_for_a_small_run_and_compiled_for_a_large_one():
    small = compiled.resolve_backend("auto", particles=10, springs=9, steps=1000)
    large = compiled.resolve_backend("auto", particles=10_000, springs=40_000, steps=1000)
    assert (small.name, large.name) == ("numpy", "compiled")
    assert compiled.resolve_backend("numpy", particles=10_000, springs=40_000, steps=1e6).name == "numpy"


def test_without_numba_compiled_falls_back_to_numpy_and_says_how_to_install_it(monkeypatch):
    monkeypatch.setattr(compiled, "available", lambda: False)
    asked = compiled.resolve_backend("compiled", particles=10, springs=9, steps=10)
    assert asked.name == "numpy" and 'pip install "pbmsim[fast]"' in asked.note
    quiet = compiled.resolve_backend("auto", particles=10_000, springs=40_000, steps=1e6)
    assert quiet.name == "numpy" and quiet.note == ""


def test_a_scene_can_ask_for_a_backend_and_a_typo_is_refused_with_its_position():
    text = scene_text("particles:\n  - {name: a, x: [0, 0]}\n", method="rk4").replace(
        "solver: {method: rk4, dt: 0.01}", "solver: {method: rk4, dt: 0.01, backend: compiled}")
    built = build(pbmsim.loads(text))
    assert RunSettings.from_scene(built).backend == "compiled"
    with pytest.raises(SceneError) as caught:
        pbmsim.loads(text.replace("backend: compiled", "backend: numba"), file="s.yaml")
    assert str(caught.value).startswith("s.yaml:5:42: 'backend' must be one of auto, numpy, compiled")


def test_fields_and_mouse_springs_stay_on_numpy_after_the_compiled_forces():
    text = scene_text(
        "particles:\n  - {name: a, x: [0, 0]}\n  - {name: b, x: [1, 0]}\n"
        "forces:\n  - {type: gravity}\n  - {type: spring, a: a, b: b}\n"
        "  - {type: field, kind: vortex, center: [0, 0], strength: 1}\n",
        dim=2, method="symplectic_euler", dt=0.01,
    )
    built = build(pbmsim.loads(text))
    compiled.attach(built.system, "compiled")
    kernel = built.system.compiled
    assert [f.kind for f in kernel.rest] == ["field:vortex"] and not kernel.complete
    _assert_bit_identical(text)


def test_the_log_records_the_backend_that_ran(tmp_path):
    from pbmsim.log.reader import read_log
    from pbmsim.run.log_sink import record_run
    from pbmsim.log.writer import LogWriter

    text = scene_text(DAMPED_CLOTH_3D, dim=3, method="symplectic_euler", dt=0.002, duration=0.1)
    for backend in ("numpy", "compiled"):
        built = build(pbmsim.loads(text))
        path = tmp_path / f"{backend}.mcap"
        record_run(built, RunSettings.from_scene(built, backend=backend), LogWriter(path), command=["test"])
        assert read_log(path).run["backend"] == backend


def test_pbmsim_run_without_numba_warns_and_runs_on_numpy(tmp_path):
    import subprocess
    import sys

    scene = tmp_path / "cloth.yaml"
    scene.write_text(scene_text(DAMPED_CLOTH_3D, dim=3, method="symplectic_euler", dt=0.002, duration=0.1))
    hide_numba = "import sys; sys.modules['numba'] = None; import pbmsim.cli; pbmsim.cli.main()"
    result = subprocess.run(
        [sys.executable, "-c", hide_numba, "run", str(scene), "-o", str(tmp_path / "c.mcap"), "--backend", "compiled"],
        capture_output=True, text=True, timeout=60,
    )
    assert result.returncode == 0, result.stderr
    assert 'needs numba, which is not installed; running on numpy (pip install "pbmsim[fast]")' in result.stderr
    from pbmsim.log.reader import read_log

    assert read_log(tmp_path / "c.mcap").run["backend"] == "numpy"


def test_an_unknown_backend_on_the_command_line_is_refused_with_a_suggestion(tmp_path):
    import subprocess
    import sys

    scene = tmp_path / "s.yaml"
    scene.write_text(scene_text("particles:\n  - {name: a, x: [0, 0]}\n"))
    result = subprocess.run([sys.executable, "-m", "pbmsim", "run", str(scene), "--backend", "numbaa"],
                            capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "--backend: unknown backend 'numbaa'" in result.stderr and not list(tmp_path.glob("*.mcap"))


def test_running_a_small_spring_scene_imports_neither_scipy_nor_numba_nor_matplotlib(tmp_path):
    import json
    import subprocess
    import sys

    scene = tmp_path / "chain.yaml"
    scene.write_text((Path(__file__).parents[2] / "benchmarks" / "scenes" / "chain_10.yaml").read_text())
    probe = (
        "import sys, json; from pbmsim.cli import app\n"
        "try:\n    app(['run', sys.argv[1], '-o', sys.argv[2], '-q', '--duration', '0.01'])\n"
        "except SystemExit:\n    pass\n"
        "print(json.dumps(sorted(m for m in ('scipy', 'scipy.sparse', 'numba', 'matplotlib') if m in sys.modules)))"
    )
    result = subprocess.run([sys.executable, "-c", probe, str(scene), str(tmp_path / "c.mcap")],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout.strip().splitlines()[-1]) == []


def test_a_numba_that_fails_to_import_falls_back_to_numpy_and_says_why(monkeypatch):
    monkeypatch.setattr(compiled, "import_problem", lambda: "ImportError: Numba needs NumPy 2.4 or less")
    for requested in ("compiled", "auto"):
        choice = compiled.resolve_backend(requested, particles=10_000, springs=40_000, steps=1e6)
        assert choice.name == "numpy"
        assert choice.note == ("numba is installed but cannot be used (ImportError: Numba needs NumPy 2.4 or less); "
                               "running on numpy")
