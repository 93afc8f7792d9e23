"""A log's frames as an xarray Dataset and a long pandas DataFrame: the logged values exactly,
with names, groups and grid indices as coordinates, and a clear message without the extra."""

from __future__ import annotations

import numpy as np
import pytest

import pbmsim

from helpers import logged, scene_text

GROWING = scene_text("""
generators:
  - {type: grid, name: sheet, nx: 3, ny: 2, origin: [0, 0], along_i: [1, 0], along_j: [0, 1], pin: ["sheet[0,0]"]}
particles:
  - {name: ball, x: [5, 5]}
forces:
  - {type: gravity}
events:
  - {at: 0.2, kind: create, particle: {name: late, x: [7, 7]}}
""", method="rk4", dt=0.01, duration=0.4)


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    return pbmsim.read_log(logged(GROWING, tmp_path_factory.mktemp("frames") / "growing.mcap"))


def test_the_dataset_holds_the_logged_values_with_names_groups_and_grid_indices(log):
    pytest.importorskip("xarray")
    ds = log.to_xarray()
    assert dict(ds.sizes) == {"time": len(log.times), "particle": 8, "axis": 2}
    assert list(ds.particle.values) == log.names and list(ds.axis.values) == ["x", "y"]
    assert np.array_equal(ds.x.values, log.x, equal_nan=True) and np.array_equal(ds.v.values, log.v, equal_nan=True)
    row = log.names.index("sheet[2,1]")
    assert (ds.group.values[row], ds.i.values[row], ds.j.values[row]) == ("sheet", 2, 1)
    assert (ds.group.values[log.names.index("ball")], ds.i.values[log.names.index("ball")]) == ("", -1)
    assert ds.x.attrs["units"] == "m" and ds.v.attrs["units"] == "m/s" and ds.time.attrs["units"] == "s"
    assert ds.attrs["scene"] == log.scene_text and ds.attrs["run_solver"] == "rk4"
    assert np.array_equal(ds.total.values, log.diagnostic("total")[1])


def test_the_long_table_has_a_row_per_frame_and_existing_particle(log):
    pytest.importorskip("pandas")
    table = log.to_pandas()
    before = int((log.times < 0.2).sum())
    assert 0 < before < len(log.times)
    assert len(table) == len(log.times) * 8 - before  # 'late' has no rows before it is created
    late = table[table.particle == "late"]
    assert late.time.min() == log.times[before] and late.x.iloc[0] == 7.0
    ball = table[table.particle == "ball"]
    assert np.array_equal(ball[["x", "y"]].to_numpy(), log.particle("ball")[0])
    assert list(table.columns) == ["time", "step", "particle", "group", "i", "j", "x", "y", "vx", "vy"]


@pytest.mark.parametrize(("method", "module"), [("to_xarray", "xarray"), ("to_pandas", "pandas")])
def test_without_the_library_the_message_says_how_to_install_it(log, monkeypatch, method, module):
    import sys

    monkeypatch.setitem(sys.modules, module, None)  # as if it were not installed: importing it fails
    with pytest.raises(ModuleNotFoundError, match=rf'needs {module}, which is not installed: pip install "pbmsim\[notebook\]"'):
        getattr(log, method)()
