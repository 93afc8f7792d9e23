"""Comparing logs frame by frame: matching by time, tolerances, first divergence, worst errors."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import numpy as np
import pytest

from pbmsim.errors import LogError
from pbmsim.log import LogWriter, read_log
from pbmsim.tools.diff import compare
from pbmsim.tools.diff_report import format_json, format_text, to_json

NAN_PAYLOAD = struct.unpack("<d", struct.pack("<Q", 0x7FF8_0000_0BAD_F00D))[0]


def write(path: Path, x: np.ndarray, v: np.ndarray | None = None, *, names=("a", "b"), times=None) -> Path:
    """A log with frames x[k], v[k] of shape (n, d) at ``times`` (default 0, 0.1, …)."""
    frames, n, d = x.shape
    v = np.zeros_like(x) if v is None else v
    times = [k * 0.1 for k in range(frames)] if times is None else times
    run = {"particle_names": json.dumps(list(names)), "dim": str(d), "particles": str(n)}
    writer = LogWriter(path, flush_seconds=math.inf)
    writer.start(run=run, scene_name="s.yaml", scene_bytes=b"name: s\n")
    for k, t in enumerate(times):
        writer.write_state(t, k, 0, x[k], v[k])
    return writer.finish({"status": "ok"})


def states(frames: int = 5, n: int = 2, d: int = 2) -> np.ndarray:
    return np.arange(frames * n * d, dtype=np.float64).reshape(frames, n, d) / 7 + 1


@pytest.fixture
def reference(tmp_path) -> Path:
    return write(tmp_path / "b.mcap", states())


def test_identical_logs_are_equal_and_their_worst_errors_are_zero(tmp_path, reference):
    c = compare(read_log(write(tmp_path / "a.mcap", states())), read_log(reference))
    assert (c.outcome, c.equal, c.common, c.differing_frames, c.first) == ("equal", True, 5, 0, None)
    assert c.worst == {"position": None, "velocity": None}
    assert "worst position error: 0 (bit-identical)" in format_text(c)


def test_diff_reports_the_first_divergence_with_time_particle_and_component(tmp_path, reference):
    x = states()
    x[3, 1, 0] = np.nextafter(x[3, 1, 0], np.inf)  # one ulp, particle b, x[0], t = 0.3
    x[4, 0, 1] += 1.0  # later and bigger: not the first
    c = compare(read_log(write(tmp_path / "a.mcap", x)), read_log(reference))
    first = c.first
    assert (c.outcome, c.differing_frames) == ("differ", 2)
    assert (first.t, first.particle, first.component) == (0.30000000000000004, "b", "x[0]")
    assert (first.a, first.b) == (x[3, 1, 0], states()[3, 1, 0])
    text = format_text(c)
    assert f"first divergence: t = 0.3 s, particle 'b', x[0]: a = {float(x[3, 1, 0])!r}, b = 3.0" in text


def test_the_worst_error_of_positions_and_velocities_is_reported_where_it_occurs(tmp_path):
    x, v = states(), states() * 2
    b = write(tmp_path / "b.mcap", x, v)
    x2, v2 = x.copy(), v.copy()
    x2[1, 0, 0] += 1e-9
    x2[2, 1, 1] += 1e-6  # the worst position error
    v2[4, 0, 1] -= 0.5  # the worst velocity error
    c = compare(read_log(write(tmp_path / "a.mcap", x2, v2)), read_log(b))
    pos, vel = c.worst["position"], c.worst["velocity"]
    assert (pos.t, pos.particle, pos.component) == (0.2, "b", "x[1]")
    assert pos.error == pytest.approx(1e-6)
    assert (vel.t, vel.particle, vel.component, vel.error) == (0.4, "a", "v[1]", 0.5)
    assert c.first.component == "x[0]" and c.first.t == 0.1


def test_values_within_atol_plus_rtol_times_the_reference_value_are_equal(tmp_path, reference):
    x = states()
    b = states()[2, 0, 0]
    x[2, 0, 0] = b + (1e-6 + 1e-3 * abs(b)) * 0.999
    a = read_log(write(tmp_path / "a.mcap", x))
    assert compare(a, read_log(reference), atol=1e-6, rtol=1e-3).equal
    assert not compare(a, read_log(reference), atol=1e-6, rtol=0).equal
    assert not compare(a, read_log(reference)).equal


@pytest.mark.parametrize(("mine", "golden"), [(-0.0, 0.0), (NAN_PAYLOAD, math.nan)], ids=["signed-zero", "nan-payload"])
def test_zero_tolerances_demand_bit_identical_values(tmp_path, mine, golden):
    x, y = states(), states()
    x[1, 0, 0], y[1, 0, 0] = mine, golden
    c = compare(read_log(write(tmp_path / "a.mcap", x)), read_log(write(tmp_path / "b.mcap", y)))
    assert c.outcome == "differ" and (c.first.t, c.first.component) == (0.1, "x[0]")


def test_nan_equals_nan_only_bitwise_and_infinity_is_never_within_a_tolerance(tmp_path):
    x, y = states(), states()
    x[1, 0, 0] = y[1, 0, 0] = math.nan
    x[2, 0, 0] = y[2, 0, 0] = math.inf
    same = compare(read_log(write(tmp_path / "a.mcap", x)), read_log(write(tmp_path / "b.mcap", y)), atol=1)
    assert same.equal
    x[3, 1, 1], y[3, 1, 1] = math.nan, 1.0
    x[4, 1, 1], y[4, 1, 1] = 1e308, math.inf
    c = compare(read_log(write(tmp_path / "c.mcap", x)), read_log(write(tmp_path / "d.mcap", y)), atol=1, rtol=1)
    assert c.differing_frames == 2 and c.first.t == 0.30000000000000004
    assert c.worst["position"].error == math.inf
    report = to_json(c)
    assert report["first_divergence"]["a"] == "nan" and report["first_divergence"]["error"] == "inf"


def test_logs_with_different_output_rates_are_compared_at_their_common_frame_times(tmp_path):
    fine = states(frames=9)
    coarse = fine[::2].copy()
    # Times of the coarse log as another interval gives them: equal up to the last bits.
    times = [k * 0.2 * (1 + 1e-12) for k in range(5)]
    a = read_log(write(tmp_path / "a.mcap", fine))
    c = compare(a, read_log(write(tmp_path / "b.mcap", coarse, times=times)))
    assert (c.outcome, c.common, c.same_frame_times) == ("equal", 5, False)
    assert "4 frame times only in a, not compared" in format_text(c)


def test_logs_whose_particle_sets_differ_report_the_names_that_differ(tmp_path, reference):
    other = write(tmp_path / "a.mcap", states(n=3), names=("a", "c", "d"))
    c = compare(read_log(other), read_log(reference))
    assert (c.outcome, c.only_in_a, c.only_in_b) == ("particles differ", ["c", "d"], ["b"])
    assert "the particle sets differ: only in a: c, d; only in b: b" in format_text(c)


def test_particles_listed_in_another_order_are_matched_by_name(tmp_path, reference):
    swapped = states()[:, ::-1].copy()
    assert compare(read_log(write(tmp_path / "a.mcap", swapped, names=("b", "a"))), read_log(reference)).equal


def test_logs_without_common_frame_times_do_not_compare_equal(tmp_path, reference):
    late = write(tmp_path / "a.mcap", states(), times=[10 + k for k in range(5)])
    c = compare(read_log(late), read_log(reference))
    assert (c.outcome, c.equal) == ("no common frame times", False)
    assert "no common frame times (a: t = 10 … 14 s; b: t = 0 … 0.4 s)" in format_text(c)


def test_the_json_report_holds_the_same_content_as_the_text_report(tmp_path, reference):
    x = states()
    x[2, 1, 1] = -x[2, 1, 1]
    c = compare(read_log(write(tmp_path / "a.mcap", x)), read_log(reference), atol=1e-9)
    report = json.loads(format_json(c))
    assert report["outcome"] == "differ" and report["equal"] is False
    assert report["first_divergence"] == {
        "t": 0.2, "particle": "b", "component": "x[1]", "a": x[2, 1, 1], "b": -x[2, 1, 1], "error": 2 * abs(x[2, 1, 1]),
    }
    assert report["worst"]["velocity"] is None and report["common_frames"] == 5
    assert (report["atol"], report["rtol"], report["a"]["frames"], report["b"]["status"]) == (1e-9, 0.0, 5, "ok")


def test_a_frame_that_does_not_fit_the_particle_table_is_a_log_error(tmp_path, reference):
    bad = write(tmp_path / "a.mcap", states(n=3), names=("a", "b"))
    with pytest.raises(LogError, match="holds 6 position and 6 velocity values, but the log has 2 particles in 2-D"):
        compare(read_log(bad), read_log(reference))
