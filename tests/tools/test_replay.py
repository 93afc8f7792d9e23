"""What replay shows of a log (summary, states, trajectories) and how --verify re-runs it."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest

import pbmsim
from pbmsim import fingerprint
from helpers import nudge_gravity, scene_text
from pbmsim.model.build import build
from pbmsim.errors import CommandError
from pbmsim.log import LogWriter, read_log
from pbmsim.run.loop import Sink
from pbmsim.tools.golden import run_to_log
from pbmsim.tools.replay import format_summary, frames_at, particle_row, state_at, trajectory, truncation_note
from pbmsim.tools.verify import format_verification, verify
from pbmsim.log.frames import particles_of
from pbmsim.run.log_sink import LogSink, run_metadata
from pbmsim.run.loop import RunSettings, run

CHAIN = """\
defaults: {mass: 0.1, spring: {ks: 200, kd: 0.1}}
generators:
  - {type: chain, name: rope, n: 4, start: [0, 0], end: [1, 0], pin: ['rope[0]']}
forces:
  - {type: gravity}
"""
BLOW_UP = """\
particles:
  - {name: nail, x: [0, 0], fixed: true}
  - {name: bob, x: [1, 0], v: [0, 1]}
forces:
  - {type: spring, a: nail, b: bob, ks: 1000000, kd: 0}
"""


def built(body: str = CHAIN, **head):
    return build(pbmsim.loads(scene_text(body, name="chain", **head)))


@pytest.fixture
def log_path(tmp_path) -> Path:
    return run_to_log(built(), tmp_path / "chain.mcap", command=["pbmsim", "run", "chain.yaml"])


class _Crash(Exception):
    pass


class _CrashAfter(Sink):
    """A sink that stops the run abruptly after ``frames`` frames, as a kill would."""

    def __init__(self, frames: int):
        self.left = frames

    def frame(self, t, step, y, diagnostics, layout):
        self.left -= 1
        if self.left == 0:
            raise _Crash


def truncated_log(path: Path, frames: int) -> Path:
    """A partial log of a run that stopped after ``frames`` frames (every frame flushed)."""
    b = built()
    settings = RunSettings.from_scene(b)
    with LogWriter(path, flush_seconds=0) as writer:
        writer.start(run=run_metadata(b, settings, command=["t"]), scene_name="chain.yaml", scene_bytes=b.scene.source)
        with pytest.raises(_Crash):
            run(b, settings, sinks=[LogSink(writer, b.system), _CrashAfter(frames)])
    return writer.partial


def test_the_summary_names_scene_versions_solver_frames_particles_status_and_wall_time(log_path):
    log = read_log(log_path)
    text = format_summary(log)
    for expected in (
        "scene         chain (<scene>)",
        f"scene sha256  {log.run['scene_sha256']}",
        f"pbmsim        {log.run['pbmsim']} (numpy {np.__version__}",
        "solver        rk4, dt = 0.01 s",
        "output        every 0.125 s for 1.0 s",
        "frames        9 (t = 0 … 1 s)",
        "particles     4 in 2-D, 1 nailed",
        "groups        rope 4",
        "status        ok",
        f"wall time     {log.run_end['wall_seconds']} s",
    ):
        assert expected in text


def test_the_summary_of_a_truncated_log_says_after_which_time(tmp_path):
    log = read_log(truncated_log(tmp_path / "cut.mcap", 3))
    assert "status        truncated after t = 0.25 s" in format_summary(log)
    assert "truncated after t = 0.25 s" in truncation_note(log)


def test_the_state_at_a_frame_time_is_a_table_of_every_particle(log_path):
    log = read_log(log_path)
    text = state_at(log, frames_at(log, [0.5]), "table")
    lines = text.splitlines()
    assert lines[0] == "t = 0.5 s (step 52)"  # 13 steps per interval: 12 of dt, one shortened
    assert lines[1].split() == ["particle", "x[0]", "x[1]", "v[0]", "v[1]"]
    assert [line.split()[0] for line in lines[2:]] == ["rope[0]", "rope[1]", "rope[2]", "rope[3]"]
    assert lines[2].split()[1:] == ["0.0", "0.0", "0.0", "0.0"]


def test_csv_and_json_states_give_back_every_value_exactly(log_path):
    log = read_log(log_path)
    frames = frames_at(log, [0.25, 1.0])
    particles = particles_of(log)
    rows = list(csv.DictReader(io.StringIO(state_at(log, frames, "csv"))))
    assert len(rows) == 8 and rows[5]["t"] == "1.0" and rows[5]["particle"] == "rope[1]"
    assert float(rows[5]["x[1]"]) == frames[1].x.reshape(4, 2)[1, 1]
    doc = json.loads(state_at(log, frames, "json"))
    assert [f["t"] for f in doc["frames"]] == [0.25, 1.0]
    assert doc["frames"][1]["particles"][3] == {
        "name": "rope[3]",
        "x": frames[1].x.reshape(4, 2)[3].tolist(),
        "v": frames[1].v.reshape(4, 2)[3].tolist(),
    }
    assert particles.names == [p["name"] for p in doc["frames"][0]["particles"]]


def test_a_trajectory_lists_one_particle_at_every_frame(log_path):
    log = read_log(log_path)
    rows = list(csv.reader(io.StringIO(trajectory(log, log.frames, "rope[3]", "csv"))))
    assert rows[0] == ["t", "x[0]", "x[1]", "v[0]", "v[1]"]
    assert [float(r[0]) for r in rows[1:]] == [f.t for f in log.frames]
    assert [float(r[2]) for r in rows[1:]] == [f.x[7] for f in log.frames]
    assert trajectory(log, log.frames[:1], "rope[3]", "table").startswith("particle 'rope[3]', 1 frame\n")
    doc = json.loads(trajectory(log, log.frames, "rope[3]", "json"))
    assert doc["particle"] == "rope[3]" and len(doc["frames"]) == 9


def test_a_time_that_is_not_a_frame_time_names_the_nearest_frame_times(log_path):
    log = read_log(log_path)
    assert frames_at(log, [0.5 * (1 + 1e-12)])[0].t == 0.5  # last-bit noise still finds the frame
    with pytest.raises(CommandError, match=r"^--at: no frame at t = 0.3 s; the nearest frame times are 0.25 and 0.375 s; replay shows logged frames only, it does not interpolate between them$"):
        frames_at(log, [0.3])
    with pytest.raises(CommandError, match="the nearest frame time is 1 s; replay shows logged frames only"):
        frames_at(log, [7])
    with pytest.raises(CommandError, match="must be a finite time"):
        frames_at(log, [float("nan")])


def test_a_time_past_the_end_of_a_truncated_log_says_the_log_is_truncated(tmp_path):
    log = read_log(truncated_log(tmp_path / "cut.mcap", 3))
    with pytest.raises(CommandError, match=r"nearest frame time is 0.25 s \(the log is truncated after t = 0.25 s\)"):
        frames_at(log, [0.5])


def test_an_unknown_particle_gets_a_did_you_mean(log_path):
    message = r"no particle 'rop\[3\]' in the log \(did you mean 'rope\[3\]'\?\); it has: rope\[0\], rope\[1\], rope\[2\], rope\[3\]$"
    with pytest.raises(CommandError, match=message):
        particle_row(particles_of(read_log(log_path)), "rop[3]")


def test_verify_re_runs_the_attached_scene_and_finds_every_frame_bit_identical(log_path):
    result = verify(read_log(log_path))
    assert (result.ok, result.compared) == (True, 9)
    assert format_verification(result) == "verified 9 frames bit-identical\n"


def test_verify_reports_the_first_frame_that_a_one_ulp_change_makes_differ(log_path, monkeypatch):
    nudge_gravity(monkeypatch)
    result = verify(read_log(log_path))
    assert not result.ok and result.compared >= 1
    assert result.mismatch.startswith(f"frame {result.compared} at t = ")
    assert "particle 'rope[" in result.mismatch and ": logged " in result.mismatch and ", re-run " in result.mismatch


def test_verify_checks_a_truncated_log_over_the_frames_it_has(tmp_path):
    result = verify(read_log(truncated_log(tmp_path / "cut.mcap", 4)))
    assert (result.ok, result.compared) == (True, 4)
    assert "verified 4 frames bit-identical (the log is truncated after t = 0.375 s" in format_verification(result)


def test_verify_checks_a_failed_run_over_the_frames_it_has(tmp_path):
    b = build(pbmsim.loads(scene_text(BLOW_UP, method="euler", dt=0.01, duration=100.0, name="boom")))
    log = read_log(run_to_log(b, tmp_path / "boom.mcap", command=["t"]))
    assert log.status == "failed" and len(log.frames) > 1
    result = verify(log)
    assert (result.ok, result.compared) == (True, len(log.frames))
    assert "(the run failed; checked the frames it has)" in format_verification(result)


def test_verify_says_when_the_log_was_written_with_other_versions(log_path):
    log = read_log(log_path)
    log.run["numpy"] = "1.0.0"
    assert f"note: the log was written with numpy 1.0.0; this is numpy {np.__version__}" in format_verification(verify(log))


def test_when_verify_finds_other_bits_it_says_how_the_platforms_differ(log_path, monkeypatch):
    log = read_log(log_path)
    log.run["fingerprint"] = json.dumps({**fingerprint.fingerprint(), "cpu": "Another CPU"})
    nudge_gravity(monkeypatch)
    text = format_verification(verify(log))
    assert "verification failed after 0 identical frames" not in text and "verification failed after" in text
    assert f"note: the platforms differ: CPU: 'Another CPU' (log) vs {fingerprint.fingerprint()['cpu']!r} (here)" in text


def test_verify_applies_the_scene_check_tolerance_when_bits_differ(tmp_path, monkeypatch):
    b = build(pbmsim.loads(scene_text(CHAIN, name="chain") + "check: {atol: 1.0e-9, rtol: 1.0e-9}\n"))
    log = read_log(run_to_log(b, tmp_path / "chain.mcap", command=["t"]))
    nudge_gravity(monkeypatch)
    result = verify(log)
    assert result.ok and result.compared == len(log.frames)
    text = format_verification(result)
    assert text.startswith(f"verified {len(log.frames)} frames within atol = 1e-09, rtol = 1e-09\n")
    assert "note: the bits differ (frame 1 at t = 0.125 s differs: particle 'rope[" in text
    assert "note: the platforms are the same" in text


def test_verify_with_a_tolerance_still_fails_beyond_it(tmp_path, monkeypatch):
    b = build(pbmsim.loads(scene_text(CHAIN, name="chain") + "check: {atol: 1.0e-30, rtol: 0}\n"))
    log = read_log(run_to_log(b, tmp_path / "chain.mcap", command=["t"]))
    nudge_gravity(monkeypatch)
    assert not verify(log).ok


def test_a_particle_is_chosen_by_a_scene_selector_and_a_wrong_one_is_said_as_the_scene_loader_says_it(tmp_path):
    from pbmsim.tools.replay import trajectories

    text = scene_text("""
generators:
  - {type: grid, name: cloth, nx: 3, ny: 2, origin: [0, 0], along_i: [1, 0], along_j: [0, 1], pin: ["cloth[0,0]"]}
forces:
  - {type: gravity}
""", dim=2, duration=0.25)
    path = tmp_path / "grid.mcap"
    pbmsim.simulate(pbmsim.loads(text), log=path)
    log = read_log(path)
    assert trajectories(log, log.frames, "cloth[-1,-1]", "table").startswith("particle 'cloth[2,1]'")
    rows = list(csv.reader(io.StringIO(trajectories(log, log.frames, "cloth[1,*]", "csv"))))
    assert rows[0][0] == "particle" and {r[0] for r in rows[1:]} == {"cloth[1,0]", "cloth[1,1]"}
    assert [d["particle"] for d in json.loads(trajectories(log, log.frames, "cloth[*,0]", "json"))] == \
        ["cloth[0,0]", "cloth[1,0]", "cloth[2,0]"]
    with pytest.raises(CommandError, match=r"index 3 in 'cloth\[3,0\]' is out of range"):
        trajectories(log, log.frames, "cloth[3,0]", "table")
    with pytest.raises(CommandError, match=r"unknown particle or group 'clth' \(did you mean 'cloth'\?\)"):
        trajectories(log, log.frames, "clth[0,0]", "table")
