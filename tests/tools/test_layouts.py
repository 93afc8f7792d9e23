"""Logs whose particles grow mid-run (`create` events): each frame follows the particle layout
it names, layouts are announced on /pbmsim/events and only append, and replay, diff and verify
go by the particles present in each frame."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import pbmsim
from helpers import scene_text
from pbmsim.cli import app
from pbmsim.model.build import build
from pbmsim.errors import CommandError, LogError
from pbmsim.log import LogWriter, read_log
from pbmsim.tools.diff import compare
from pbmsim.tools.diff_report import format_text, to_json
from pbmsim.log.frames import layouts_of, particles_of
from pbmsim.tools.golden import run_to_log
from pbmsim.tools.replay import format_summary, frames_at, state_at, trajectory
from pbmsim.tools.verify import FrameChecker, RunStopped, verify

BASE = ["a", "b"]
#: Layout 1 adds c at a frame time, layout 2 a group of two between frames.
LAYOUTS = [
    (0.2, ["a", "b", "c"], {}),
    (0.25, ["a", "b", "c", "g[0]", "g[1]"], {"g": {"start": 3, "shape": [2]}}),
]
TIMES = [0.0, 0.1, 0.2, 0.3, 0.4]


def run_metadata(names=BASE, dim: int = 2) -> dict[str, str]:
    """The keys of ``pbmsim.run`` that reading the particle layouts needs."""
    return {
        "format": "pbmsim-log/1",
        "dim": str(dim),
        "particles": str(len(names)),
        "particle_names": json.dumps(list(names)),
        "groups": "{}",
        "fixed": "[0]",
    }


def layout_of_time(t: float, layouts) -> int:
    return sum(1 for since, *_ in layouts if since <= t)


def values(names: list[str], t: float, dim: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """A state that depends only on the particle's row and the time, so that logs creating the
    same particles at the same times hold the same values."""
    rows = np.arange(len(names), dtype=np.float64)[:, None]
    x = 1.0 + rows + 0.125 * np.arange(dim) + t
    return x, -0.5 * x


def write(
    path: Path,
    layouts=LAYOUTS,
    times=TIMES,
    *,
    frame_layout=None,
    frame_names=None,
    announce=None,
    status: str | None = "ok",
) -> Path:
    """A log of ``times`` whose particles grow by ``layouts`` [(t, names, groups)]. Each frame uses
    the layout in effect at its time, unless ``frame_layout(k, t)`` says otherwise;
    ``frame_names(k, t)`` overrides the rows written; ``announce`` overrides the layout events
    as a list of (t, record). ``status=None`` leaves the log unfinished (a killed run)."""
    tables = [BASE] + [names for _, names, _ in layouts]
    if announce is None:
        announce = [
            (t, {"kind": "layout", "layout": k, "particle_names": names, "groups": groups, "fixed": [0]})
            for k, (t, names, groups) in enumerate(layouts, start=1)
        ]
    creates = [
        (t, {"kind": "create", "particles": names[len(before):], "rows": list(range(len(before), len(names)))})
        for (t, names, _), before in zip(layouts, tables)
    ]
    events = sorted(creates + announce, key=lambda e: e[0])
    with LogWriter(path, flush_seconds=math.inf) as writer:
        writer.start(run=run_metadata(), scene_name="s.yaml", scene_bytes=b"name: s\n")
        for k, t in enumerate(times):
            while events and events[0][0] <= t:  # events first, as the run loop writes them
                writer.write_event(*events.pop(0))
            layout = layout_of_time(t, layouts) if frame_layout is None else frame_layout(k, t)
            names = tables[min(layout, len(tables) - 1)] if frame_names is None else frame_names(k, t)
            writer.write_state(t, 10 * k, layout, *values(names, t))
        if status is None:  # leaving the block unfinished keeps a partial log, as a kill would
            return writer.partial
        for event in events:  # after the last frame: a run that ends between an event and a frame
            writer.write_event(*event)
        return writer.finish({"status": status})


def pbmsim_cli(*args):
    result = CliRunner().invoke(app, [str(a) for a in args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result


@pytest.fixture
def grown(tmp_path) -> Path:
    return write(tmp_path / "grown.mcap")


# -- reading -----------------------------------------------------------------------------------------


def test_each_frame_is_read_with_the_particles_of_its_own_layout(grown):
    log = read_log(grown)
    layouts = layouts_of(log)
    assert [f.layout for f in log.frames] == [0, 0, 1, 2, 2]
    assert [layouts.names_at(f) for f in log.frames][1:3] == [["a", "b"], ["a", "b", "c"]]
    assert layouts.all_names() == ["a", "b", "c", "g[0]", "g[1]"] == particles_of(log).names
    assert (layouts.initial.count, layouts.at_end.count, layouts.end) == (2, 5, 2)
    assert layouts.at_end.groups == {"g": {"start": 3, "shape": [2]}}
    assert [t.since for t in layouts.tables] == [None, 0.2, 0.25]
    assert layouts.first_seen == {"a": 0.0, "b": 0.0, "c": 0.2, "g[0]": 0.3, "g[1]": 0.3}
    assert layouts.layout_of("g[1]").layout == 2 and layouts.layout_of("a").layout == 0
    assert layouts.layout_of("nobody") is None


def test_a_log_without_layout_events_has_the_one_table_of_its_metadata(tmp_path):
    log = read_log(write(tmp_path / "flat.mcap", layouts=[]))
    layouts = layouts_of(log)
    assert len(layouts.tables) == 1 and layouts.all_names() == BASE and layouts.end == 0
    assert "created" not in format_summary(log) and "particles     2 in 2-D, 1 nailed" in format_summary(log)


# -- corrupt layouts -----------------------------------------------------------------------------------


def test_a_frame_whose_layout_was_never_announced_is_a_corrupt_log(tmp_path):
    path = write(tmp_path / "bad.mcap", frame_layout=lambda k, t: 3 if k == 4 else layout_of_time(t, LAYOUTS))
    with pytest.raises(LogError, match=r"the frame at t = 0.4 s uses layout 3, which no layout event announces "
                                       r"\(the log has layouts 0 to 2\); the log is corrupt$"):
        layouts_of(read_log(path))


def test_a_frame_with_an_unannounced_layout_exits_2_through_replay_and_diff(tmp_path):
    path = write(tmp_path / "bad.mcap", layouts=[], frame_layout=lambda k, t: 1 if k == 2 else 0)
    for args in (["replay", path], ["replay", path, "--at", "0"], ["diff", path, path]):
        result = pbmsim_cli(*args)
        assert result.exit_code == 2, result.output
        assert "the frame at t = 0.2 s uses layout 1, which no layout event announces" in result.stderr
        assert "the log is corrupt" in result.stderr and "Traceback" not in result.output


def test_a_layout_that_does_not_append_exits_2_with_the_row_that_changed(tmp_path):
    reordered = [(0.2, ["b", "a", "c"], {})]
    path = write(tmp_path / "bad.mcap", layouts=reordered)
    result = pbmsim_cli("replay", path)
    assert result.exit_code == 2
    assert (
        "the layout event at t = 0.2 s: layout 1 does not append to layout 0 (row 0 is 'a' in layout 0 but "
        "'b' in layout 1); layouts keep every particle in its row and add new ones after them; the log is corrupt"
    ) in result.stderr
    shrunk = write(tmp_path / "shrunk.mcap", layouts=[(0.2, ["a", "b", "c"], {}), (0.3, ["a", "b"], {})])
    result = pbmsim_cli("diff", shrunk, shrunk)
    assert result.exit_code == 2
    assert "layout 2 does not append to layout 1 (it has 2 particles, layout 1 has 3)" in result.stderr


def test_a_layout_that_repeats_a_name_is_a_corrupt_log(tmp_path):
    path = write(tmp_path / "bad.mcap", layouts=[(0.2, ["a", "b", "a"], {})])
    with pytest.raises(LogError, match=r"layout 1 names 'a' twice; the log is corrupt$"):
        layouts_of(read_log(path))


def test_layout_ids_must_count_up_from_1(tmp_path):
    record = {"kind": "layout", "layout": 2, "particle_names": ["a", "b", "c"], "groups": {}, "fixed": []}
    path = write(tmp_path / "gap.mcap", layouts=[(0.2, ["a", "b", "c"], {})], announce=[(0.2, record)],
                 frame_layout=lambda k, t: 2 if t >= 0.2 else 0)
    with pytest.raises(LogError, match=r"at t = 0.2 s announces layout 2, but layout 1 is never announced"):
        layouts_of(read_log(path))
    twice = [(0.2, {**record, "layout": 1}), (0.3, {**record, "layout": 1})]
    path = write(tmp_path / "twice.mcap", layouts=[(0.2, ["a", "b", "c"], {})], announce=twice)
    with pytest.raises(LogError, match=r"at t = 0.3 s announces layout 1 again \(first at t = 0.2 s\)"):
        layouts_of(read_log(path))


def test_a_frame_must_use_the_layout_in_effect_at_its_time(tmp_path):
    early = write(tmp_path / "early.mcap", frame_layout=lambda k, t: 1 if k == 1 else layout_of_time(t, LAYOUTS))
    with pytest.raises(LogError, match=r"the frame at t = 0.1 s uses layout 1, which takes effect only at t = 0.2 s"):
        layouts_of(read_log(early))
    stale = write(tmp_path / "stale.mcap", frame_layout=lambda k, t: 1 if k == 3 else layout_of_time(t, LAYOUTS))
    with pytest.raises(LogError, match=r"the frame at t = 0.3 s uses layout 1, but layout 2 took effect at t = 0.25 s"):
        layouts_of(read_log(stale))


def test_a_frame_whose_size_does_not_fit_its_layout_is_a_corrupt_log(tmp_path):
    written = [BASE, BASE, ["a", "b", "c"], ["a", "b", "c"], LAYOUTS[1][1]]  # t = 0.3 s lacks g[0], g[1]
    path = write(tmp_path / "bad.mcap", frame_names=lambda k, t: written[k])
    with pytest.raises(LogError, match=r"the frame at t = 0.3 s holds 6 position and 6 velocity values, but its "
                                       r"layout 2 has 5 particles in 2-D \(10 each\); the log is corrupt$"):
        layouts_of(read_log(path))


# -- replay ------------------------------------------------------------------------------------------


def test_the_summary_gives_the_particles_at_the_end_and_how_many_were_created(grown):
    text = format_summary(read_log(grown))
    assert "particles     5 in 2-D at the end, 1 nailed\n" in text
    assert "created       3 particles in 2 layouts (at t = 0.2, 0.25 s), 2 at the start\n" in text
    assert "groups        g 2\n" in text


def test_replay_at_prints_the_particles_present_at_that_frame(grown):
    before = pbmsim_cli("replay", grown, "--at", "0.1")
    assert before.exit_code == 0
    assert [line.split()[0] for line in before.stdout.splitlines()] == ["t", "particle", "a", "b"]
    after = pbmsim_cli("replay", grown, "--at", "0.3")
    lines = after.stdout.splitlines()
    assert lines[0] == "t = 0.3 s (step 30, layout 2: 5 particles)"
    assert [line.split()[0] for line in lines[2:]] == ["a", "b", "c", "g[0]", "g[1]"]
    x, v = values(LAYOUTS[1][1], 0.3)
    assert lines[4].split() == ["c", *(repr(float(c)) for c in (*x[2], *v[2]))]


def test_replay_at_as_json_and_csv_gives_each_frame_its_own_particles(grown):
    log = read_log(grown)
    doc = json.loads(state_at(log, frames_at(log, [0.1, 0.2]), "json"))
    assert [f["layout"] for f in doc["frames"]] == [0, 1]
    assert [[p["name"] for p in f["particles"]] for f in doc["frames"]] == [["a", "b"], ["a", "b", "c"]]
    csv_rows = state_at(log, frames_at(log, [0.1, 0.2]), "csv").splitlines()[1:]
    assert [r.split(",")[:2] for r in csv_rows] == [["0.1", "a"], ["0.1", "b"], ["0.2", "a"], ["0.2", "b"], ["0.2", "c"]]


def test_replay_particle_prints_only_the_frames_in_which_it_exists(grown):
    result = pbmsim_cli("replay", grown, "--particle", "g[1]", "--format", "csv")
    assert result.exit_code == 0
    rows = [line.split(",") for line in result.stdout.splitlines()]
    assert [r[0] for r in rows[1:]] == ["0.3", "0.4"]
    assert float(rows[1][1]) == values(LAYOUTS[1][1], 0.3)[0][4, 0]
    table = pbmsim_cli("replay", grown, "--particle", "c").stdout
    assert table.startswith("particle 'c', 3 frames (it exists from t = 0.2 s)\n")


def test_replay_particle_at_a_time_before_it_exists_says_from_when_it_exists(grown):
    result = pbmsim_cli("replay", grown, "--particle", "g[0]", "--at", "0.2")
    assert result.exit_code == 2
    assert result.stderr == "--at: particle 'g[0]' does not exist at t = 0.2 s; it exists from t = 0.3 s (created at t = 0.25 s)\n"
    assert pbmsim_cli("replay", grown, "--particle", "g[0]", "--at", "0.4").exit_code == 0


def test_replay_of_a_particle_that_never_exists_names_what_any_layout_has(grown):
    result = pbmsim_cli("replay", grown, "--particle", "g[2]")
    assert result.exit_code == 2
    assert result.stderr == "--particle: index 2 in 'g[2]' is out of range: valid are 0 … 1 (or -2 … -1)\n"
    unknown = pbmsim_cli("replay", grown, "--particle", "h")
    assert unknown.stderr.startswith("--particle: unknown particle or group 'h'")
    assert unknown.stderr.endswith("it has: a, b, c, g[0], g[1]\n")


def test_a_particle_created_after_the_last_frame_is_named_with_its_creation_time(tmp_path):
    late = [(0.2, ["a", "b", "c"], {}), (0.45, ["a", "b", "c", "d"], {})]
    log = read_log(write(tmp_path / "late.mcap", layouts=late))
    with pytest.raises(CommandError, match=r"particle 'd' is in none of the frames; it is created at t = 0.45 s, after the log's last frame"):
        trajectory(log, log.frames, "d", "table")


# -- diff --------------------------------------------------------------------------------------------


def test_two_identical_grown_logs_compare_equal(tmp_path, grown):
    other = write(tmp_path / "other.mcap")
    c = compare(read_log(other), read_log(grown))
    assert (c.outcome, c.common, c.set_difference) == ("equal", 5, None)
    result = pbmsim_cli("diff", other, grown)
    assert result.exit_code == 0 and "equal at 5 common frame times" in result.stdout


def test_a_particle_created_later_in_one_log_is_reported_with_the_first_time_the_sets_differ(tmp_path, grown):
    later = [(0.3, ["a", "b", "c"], {}), (0.35, LAYOUTS[1][1], LAYOUTS[1][2])]
    a = write(tmp_path / "later.mcap", layouts=later)
    c = compare(read_log(a), read_log(grown))
    assert c.outcome == "particles differ" and not c.equal
    assert (c.only_in_a, c.only_in_b) == ([], [])
    d = c.set_difference
    assert (d.t, d.only_in_a, d.only_in_b) == (0.2, [], ["c"])
    assert d.since == {"c": (0.3, 0.2)}
    text = format_text(c)
    assert "the particle sets differ: at t = 0.2 s only in b: c (a has it from t = 0.3 s, b from t = 0.2 s)" in text
    assert "values compared for the particles present in both frames" in text
    assert to_json(c)["particles"]["differ_at"] == {"t": 0.2, "only_in_a": [], "only_in_b": ["c"], "since": {"c": {"a": 0.3, "b": 0.2}}}
    result = pbmsim_cli("diff", a, grown)
    assert result.exit_code == 1 and "only in b: c (a has it from t = 0.3 s" in result.stdout


def test_particles_only_one_log_ever_creates_are_named_over_the_whole_run(tmp_path, grown):
    fewer = write(tmp_path / "fewer.mcap", layouts=LAYOUTS[:1])
    c = compare(read_log(fewer), read_log(grown))
    assert (c.outcome, c.only_in_a, c.only_in_b) == ("particles differ", [], ["g[0]", "g[1]"])
    assert "the particle sets differ: only in b: g[0], g[1]" in format_text(c)


def test_particles_created_after_the_other_log_ends_are_not_a_difference(tmp_path, grown):
    cut = write(tmp_path / "cut.mcap", times=TIMES[:3], status=None)  # killed after t = 0.2 s
    c = compare(read_log(cut), read_log(grown))
    assert (c.outcome, c.common, c.late) == ("equal", 3, {"a": [], "b": ["g[0]", "g[1]"]})
    text = format_text(c)
    assert "2 particles created in b after the last frame of a, not compared: g[0], g[1]" in text
    assert "a is truncated after t = 0.2 s" in text


# -- verify ------------------------------------------------------------------------------------------

CREATE = """\
particles:
  - {name: a, x: [0, 1]}
forces:
  - {type: gravity}
events:
  - {kind: create, at: 0.55, particle: {name: drop, x: [0.5, 2], v: [0.2, -1]}}
  - kind: create
    at: 0.8
    generator: {type: chain, name: rope, n: 3, start: [1, 3], end: [2, 3], ks: 50}
"""


def test_verify_re_runs_a_scene_that_creates_particles_and_finds_every_frame_and_layout_identical(tmp_path):
    built = build(pbmsim.loads(scene_text(CREATE, name="create", interval=0.1)))
    log = read_log(run_to_log(built, tmp_path / "create.mcap", command=["t"]))
    assert sorted({f.layout for f in log.frames}) == [0, 1, 2]
    result = verify(log)
    assert (result.ok, result.compared) == (True, len(log.frames)), result.mismatch


def test_verify_names_the_frame_whose_layout_the_re_run_does_not_reach(grown):
    log = read_log(grown)
    checker = FrameChecker(log, layouts_of(log), stop_after_last=False)
    for frame in log.frames[:2]:
        checker.frame(frame.t, frame.step, np.concatenate([frame.x, frame.v]), None, 0)
    third = log.frames[2]
    with pytest.raises(RunStopped):  # the checker stops the run
        checker.frame(third.t, third.step, np.concatenate([third.x, third.v]), None, 0)
    assert checker.compared == 2
    assert checker.mismatch == "frame 2 at t = 0.2 s: the re-run writes it in layout 0, the log in layout 1"


def test_verify_counts_the_re_runs_layout_events_and_checks_their_particles(grown):
    log = read_log(grown)
    checker = FrameChecker(log, layouts_of(log), stop_after_last=False)
    for frame in log.frames[:2]:
        checker.frame(frame.t, frame.step, np.concatenate([frame.x, frame.v]), None, 0)
    checker.event(0.2, {"t": 0.2, "kind": "create", "particles": ["c"], "rows": [2]})
    checker.event(0.2, {"t": 0.2, "kind": "layout", "layout": 1, "particle_names": ["a", "b", "c"]})
    third = log.frames[2]
    checker.frame(third.t, third.step, np.concatenate([third.x, third.v]), None, layout=1)
    assert (checker.compared, checker.mismatch) == (3, None)
    with pytest.raises(RunStopped):
        checker.event(0.25, {"t": 0.25, "kind": "layout", "layout": 2, "particle_names": ["a", "b", "c", "x", "y"]})
    assert checker.mismatch == "the re-run's layout 2 at t = 0.25 s has other particles than the log's: row 3 is 'x', in the log 'g[0]'"
