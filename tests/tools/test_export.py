"""pbmsim export: a whole run as one row per (frame, particle), exact, as CSV or Parquet."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

import pbmsim
from pbmsim.cli.app import app
from typer.testing import CliRunner

from helpers import scene_text

CLOTH = scene_text("""
generators:
  - {type: grid, name: c, nx: 4, ny: 3, origin: [0, 0, 0], along_i: [1, 0, 0], along_j: [0, 0, 1],
     structural: true, shear: true, pin: ["c[0,0]"]}
forces:
  - {type: gravity}
""", dim=3, method="symplectic_euler", dt=0.001, duration=0.3)


@pytest.fixture()
def log(tmp_path):
    path = tmp_path / "cloth.mcap"
    pbmsim.simulate(pbmsim.loads(CLOTH), log=path)
    return path


def test_the_csv_reads_back_to_the_logged_bits(log):
    result = CliRunner().invoke(app, ["export", str(log), "--to", "csv"])
    assert result.exit_code == 0, result.output
    rows = list(csv.DictReader(io.StringIO(log.with_suffix(".csv").read_text())))
    data = pbmsim.read_log(log)
    assert len(rows) == len(data.times) * len(data.names)
    x = np.array([[float(r[a]) for a in "xyz"] for r in rows]).reshape(data.x.shape)
    v = np.array([[float(r[f"v{a}"]) for a in "xyz"] for r in rows]).reshape(data.v.shape)
    assert x.tobytes() == data.x.tobytes() and v.tobytes() == data.v.tobytes()
    assert rows[7]["particle"] == "c[2,1]" and (rows[7]["group"], rows[7]["i"], rows[7]["j"]) == ("c", "2", "1")


def test_parquet_holds_the_same_rows_as_csv(log, tmp_path):
    pd = pytest.importorskip("pandas")
    pytest.importorskip("pyarrow")
    runner = CliRunner()
    assert runner.invoke(app, ["export", str(log), "--to", "parquet", "-o", str(tmp_path / "t.parquet")]).exit_code == 0
    assert runner.invoke(app, ["export", str(log), "--to", "csv", "-o", str(tmp_path / "t.csv")]).exit_code == 0
    parquet, text = pd.read_parquet(tmp_path / "t.parquet"), pd.read_csv(tmp_path / "t.csv", keep_default_na=False)
    assert list(parquet.columns) == list(text.columns)
    assert parquet[["x", "y", "z", "vx", "vy", "vz"]].to_numpy().tobytes() == \
        text[["x", "y", "z", "vx", "vy", "vz"]].to_numpy().tobytes()


def test_an_existing_file_is_kept_without_force(log):
    target = log.with_suffix(".csv")
    target.write_text("mine\n")
    result = CliRunner().invoke(app, ["export", str(log), "--to", "csv"])
    assert result.exit_code == 2 and "already exists; pass --force" in result.output
    assert target.read_text() == "mine\n"
    assert CliRunner().invoke(app, ["export", str(log), "--to", "csv", "--force"]).exit_code == 0
    assert target.read_text().startswith("time,step,particle")


def test_replay_with_a_format_and_no_time_prints_every_frame(log):
    result = CliRunner().invoke(app, ["replay", str(log), "--format", "csv"])
    assert result.exit_code == 0
    lines = result.output.strip().splitlines()
    data = pbmsim.read_log(log)
    assert len(lines) == 1 + len(data.times) * len(data.names)


class _FakeRerun:
    """Stands in for rerun-sdk (a large install): records what the export logs, as Rerun would."""

    def __init__(self):
        self.logged, self.saved = [], None
        outer = self

        class Recording:
            def __init__(self, application_id, **_):
                outer.application_id = application_id
                self.now = None

            def save(self, path):
                outer.saved = path

            def set_time(self, timeline, *, duration):
                self.now = (timeline, duration)

            def log(self, entity, value):
                outer.logged.append((self.now, entity, value))

            def flush(self):
                pass

            def disconnect(self):
                from pathlib import Path
                Path(outer.saved).write_bytes(b"RRF2fake")

        self.RecordingStream = Recording
        self.Points3D = lambda points, labels: ("points", np.asarray(points).copy(), list(labels))
        self.LineStrips3D = lambda strips: ("strips", np.asarray(strips).copy())


def test_rerun_gets_the_particles_and_springs_of_every_frame_at_its_simulated_time(log, monkeypatch):
    import sys

    fake = _FakeRerun()
    monkeypatch.setitem(sys.modules, "rerun", fake)
    result = CliRunner().invoke(app, ["export", str(log), "--to", "rerun"])
    assert result.exit_code == 0, result.output
    assert log.with_suffix(".rrd").read_bytes() == b"RRF2fake" and fake.application_id == "pbmsim_test"
    data = pbmsim.read_log(log)
    points = [(now, value) for now, entity, value in fake.logged if entity == "particles"]
    strips = [value for _, entity, value in fake.logged if entity == "springs"]
    assert [now for now, _ in points] == [("sim_time", t) for t in data.times.tolist()]
    assert all(np.array_equal(value[1], data.x[k]) and value[2] == data.names for k, (_, value) in enumerate(points))
    assert len(strips) == len(data.times) and strips[0][1].shape == (29, 2, 3)  # the 4x3 grid's springs


def test_a_real_rerun_recording_has_its_footer(log):
    bindings = pytest.importorskip("rerun_bindings")
    assert CliRunner().invoke(app, ["export", str(log), "--to", "rerun"]).exit_code == 0
    assert bindings.check_for_rrd_footer(str(log.with_suffix(".rrd")))
