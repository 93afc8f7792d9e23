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
