"""The Python API: the CLI's pipeline as functions returning arrays and raising the CLI's errors."""

from __future__ import annotations

import numpy as np
import pytest

import pbmsim
from pbmsim.errors import SceneError

SCENE = """version: 1
name: api
dim: 2
duration: 1.0
solver: {method: rk4, dt: 0.01}
output: {interval: 0.5}
particles:
  - {name: ball, x: [0, 0], v: [1, 2]}
"""


def test_simulate_returns_frames_as_arrays_per_particle():
    result = pbmsim.simulate(pbmsim.loads(SCENE))
    np.testing.assert_array_equal(result.times, [0.0, 0.5, 1.0])
    x, v = result.particle("ball")
    np.testing.assert_allclose(x[-1], [1.0, 2.0], atol=1e-15)
    assert result.x.shape == (3, 1, 2) and result.run.status == "ok"


def test_loads_raises_the_clis_error_with_positions():
    with pytest.raises(SceneError) as caught:
        pbmsim.loads(SCENE.replace("rk4", "rk5"), file="s.yaml")
    assert str(caught.value).startswith("s.yaml:5:18: 'method' must be one of")


def test_a_lone_surrogate_in_text_is_a_scene_error_with_its_position():
    with pytest.raises(SceneError, match="s.yaml:2:9: the text holds a lone surrogate"):
        pbmsim.loads("version: 1\nname: ab\udfffc\n", file="s.yaml")


# -- read_log, simulate(log=...), and the documented examples -------------------------------------

import doctest  # noqa: E402
from pathlib import Path  # noqa: E402

from pbmsim.errors import LogError  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def test_the_examples_of_docs_python_api_md_run_as_written(monkeypatch):
    monkeypatch.chdir(REPO)  # the page's paths are relative to the repository's root
    failures, tried = doctest.testfile(str(REPO / "docs" / "python-api.md"), module_relative=False,
                                       optionflags=doctest.NORMALIZE_WHITESPACE, report=True)
    assert tried > 20 and failures == 0


def test_read_log_gives_back_the_frames_simulate_wrote_including_created_particles(tmp_path):
    scene = REPO / "scenes" / "rain_on_springs.yaml"
    result = pbmsim.simulate(scene, log=tmp_path / "rain.mcap")
    log = pbmsim.read_log(tmp_path / "rain.mcap")
    assert log.names == result.names and log.status == "ok"
    np.testing.assert_array_equal(log.times, result.times)
    np.testing.assert_array_equal(log.x, result.x)  # NaN where a drop does not exist yet, in both
    np.testing.assert_array_equal(log.v, result.v)
    assert log.diagnostics == result.diagnostics and log.steps[-1] == result.diagnostics[-1]["step"]
    assert log.scene_text == scene.read_text()


def test_simulate_never_writes_its_log_over_an_existing_file(tmp_path):
    existing = tmp_path / "api.mcap"
    existing.write_bytes(b"precious")
    with pytest.raises(LogError, match="the log already exists; pass --force"):
        pbmsim.simulate(pbmsim.loads(SCENE), log=existing)
    assert existing.read_bytes() == b"precious"
    pbmsim.simulate(pbmsim.loads(SCENE), log=existing, force=True)
    assert pbmsim.read_log(existing).x.shape == (3, 1, 2)


def test_read_log_of_a_file_that_is_not_a_log_raises_the_clis_error(tmp_path):
    notes = tmp_path / "notes.txt"
    notes.write_text("hello\n")
    with pytest.raises(LogError, match=r"notes.txt: not an MCAP file"):
        pbmsim.read_log(notes)


# --- changing a scene: set= ------------------------------------------------------------------------

PENDULUM = Path(__file__).resolve().parents[1] / "scenes" / "spring_pendulum.yaml"


def test_simulate_with_set_runs_the_changed_scene_to_the_bits_of_that_scene_written_out():
    changed = pbmsim.simulate(PENDULUM, set={"forces.spring.ks": 40.0, "duration": 0.5})
    text = PENDULUM.read_text()
    assert "ks: 40.0" not in text
    scene = pbmsim.load(PENDULUM)
    spring = next(i for i, f in enumerate(scene.spec.forces) if f.type == "spring")
    written = pbmsim.simulate(pbmsim.loads(text), set={f"forces[{spring}].ks": 40, "duration": 0.5})
    assert changed.x.tobytes() == written.x.tobytes() and changed.times[-1] == 0.5
    assert changed.x.tobytes() != pbmsim.simulate(PENDULUM, duration=0.5).x.tobytes()


def test_the_log_of_a_changed_scene_carries_it_so_verify_re_runs_the_same_bits(tmp_path):
    from pbmsim.tools.verify import verify

    log = tmp_path / "changed.mcap"
    pbmsim.simulate(PENDULUM, set={"forces.spring.ks": 40.0, "duration": 0.3}, log=log)
    data = pbmsim.read_log(log)
    assert "ks: 40.0" in data.scene_text and data.scene_text.startswith("# pbmsim.simulate of spring_pendulum.yaml")
    from pbmsim.log.reader import read_log as read_raw

    outcome = verify(read_raw(log))
    assert outcome.ok and outcome.compared == len(data.times), outcome.mismatch


def test_a_loaded_scene_cannot_be_changed_in_place():
    scene = pbmsim.load(PENDULUM)
    with pytest.raises(Exception, match="frozen"):
        scene.spec.duration = 3.0
    with pytest.raises(Exception, match="frozen"):
        scene.spec.solver.dt = 0.5


@pytest.mark.parametrize(("values", "message"), [
    ({"forces.spring.kss": 1.0}, "set= forces.spring.kss=1.0: unknown field 'kss' (did you mean 'ks'?)"),
    ({"forces.spring.ks": -1}, "set= forces.spring.ks=-1: 'ks' must be at least 0; got -1"),
    ({"forcez.ks": 1}, "set= forcez.ks: the scene has no 'forcez' (did you mean 'forces'?)"),
])
def test_a_wrong_key_or_value_in_set_is_the_clis_error_at_the_key(values, message):
    with pytest.raises(pbmsim.errors.UserError) as caught:
        pbmsim.simulate(PENDULUM, set=values)
    assert str(caught.value.problems[0]).startswith(message)


# --- looking at the API ----------------------------------------------------------------------------

def test_dir_shows_the_lazy_api():
    assert {"load", "loads", "simulate", "read_log"} <= set(dir(pbmsim))


def test_reprs_say_shapes_not_arrays(tmp_path):
    scene = pbmsim.load(PENDULUM)
    result = pbmsim.simulate(scene, duration=0.2, log=tmp_path / "p.mcap")
    from pbmsim.model.build import build

    shown = [repr(scene), repr(build(scene)), repr(result), repr(pbmsim.read_log(tmp_path / "p.mcap"))]
    assert all(len(text) < 200 and "array(" not in text and "\n" not in text for text in shown), shown
    assert "2 particles in 3-D" in shown[2] and "frames, t = 0 … 0.2 s, status ok" in shown[2]


@pytest.mark.parametrize("stop", [KeyboardInterrupt, pbmsim.errors.Terminated])
def test_a_stop_before_the_run_writes_its_log_leaves_no_partial_file(tmp_path, monkeypatch, stop):
    from pbmsim.run import pipeline
    from pbmsim.tools import sweep
    from pbmsim.tools.sweep_plan import Task

    def stopped(*args, **kwargs):
        raise stop()

    monkeypatch.setattr(pipeline, "execute", stopped)
    with pytest.raises(stop):
        pbmsim.simulate(PENDULUM, log=tmp_path / "api.mcap")
    task = Task(index=0, params=(), method=None, source=PENDULUM.read_bytes(), scene_file="p.yaml",
                log=str(tmp_path / "sweep.mcap"), force=False)
    assert sweep.run_task(task).status == "interrupted"
    assert list(tmp_path.iterdir()) == []


def test_simulate_refuses_threads_below_one_naming_the_keyword():
    from pbmsim.errors import CommandError

    with pytest.raises(CommandError, match="threads: must be a whole number >= 1; got 0"):
        pbmsim.simulate(pbmsim.loads(SCENE), threads=0)
