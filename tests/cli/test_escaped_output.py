"""Names, scene names, attachment names, metadata values and paths from a log reach the terminal
escaped: no control character (an OSC title, a CSI clear-screen) passes raw, and no embedded
newline forges a line of a report ("status ok")."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from helpers import SWING
from pbmsim.cli import app
from pbmsim.log import LogWriter, read_log

TITLE = "\x1b]0;pwned\x07"
CLEAR = "\x1b[2J"
FORGED = "\nstatus ok"
#: Particle names with every attack in them; the first one also a mathtext formula for the plot.
NAIL = f"nail{TITLE}$\\undefinedcommand$"
BOB = f"bob{CLEAR}{FORGED}\u202e"


def rewrite(source: Path, target: Path, *, run: dict, run_end: dict, scene_name: str) -> Path:
    """A copy of the log ``source`` with other metadata and another attachment name."""
    log = read_log(source)
    dim = int(log.run["dim"])
    with LogWriter(target, flush_seconds=math.inf) as writer:
        writer.start(run={**log.run, **run}, scene_name=scene_name, scene_bytes=log.scene_bytes)
        for f in log.frames:
            writer.write_state(f.t, f.step, f.layout, f.x.reshape(-1, dim), f.v.reshape(-1, dim))
        writer.finish({**log.run_end, **run_end})
    return target


def pbmsim(*args):
    result = CliRunner().invoke(app, [str(a) for a in args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("logs")
    scene = tmp / "swing.yaml"
    scene.write_text(SWING)
    assert pbmsim("run", scene, "-o", tmp / "swing.mcap", "-q").exit_code == 0
    evil = rewrite(
        tmp / "swing.mcap", tmp / f"evil{FORGED}{CLEAR}.mcap",
        run={"particle_names": json.dumps([NAIL, BOB]), "groups": json.dumps({f"g{FORGED}": {"start": 0, "shape": [2]}}),
             "scene_name": f"swing{CLEAR}{FORGED}", "pbmsim": f"9{TITLE}", "dt": f"0.001{FORGED}"},
        run_end={"status": "failed", "reason": f"boom{FORGED}{CLEAR}"},
        scene_name=f"scene{TITLE}{FORGED}.yaml",
    )
    golden = tmp / "golden"
    golden.mkdir()
    (golden / "swing.mcap").write_bytes(evil.read_bytes())
    return {"scene": scene, "good": tmp / "swing.mcap", "evil": evil, "golden": golden}


def assert_escaped(result) -> None:
    """Every character printable but the line ends, and no line forged by a name."""
    for stream in (result.stdout, result.stderr):
        raw = sorted({c for c in stream if c != "\n" and not c.isprintable()})
        assert not raw, f"raw control characters {raw!r} in {stream!r}"
        assert not any(line.startswith("status ok") for line in stream.splitlines()), stream


@pytest.mark.parametrize("args", [
    [],
    ["--at", "0.5"],
    ["--at", "0.5", "--format", "csv"],
    ["--particle", BOB],
    ["--particle", "bobb"],  # did you mean: a name from the log in the message
    ["--verify"],
], ids=["summary", "state", "csv", "trajectory", "unknown-particle", "verify"])
def test_replay_escapes_everything_it_prints_from_a_log(logs, args):
    result = pbmsim("replay", logs["evil"], *args)
    assert result.exit_code in (0, 1, 2)
    assert_escaped(result)


def test_the_summary_shows_the_escaped_names_on_their_own_lines(logs):
    out = pbmsim("replay", logs["evil"]).stdout
    assert "scene         swing\\x1b[2J\\nstatus ok (scene\\x1b]0;pwned\\x07\\nstatus ok.yaml)" in out
    assert "status        failed: boom\\nstatus ok\\x1b[2J" in out
    assert "groups        g\\nstatus ok 2" in out


@pytest.mark.parametrize("order", ["evil-first", "evil-second"])
def test_diff_escapes_the_names_and_paths_of_both_logs(logs, order):
    pair = (logs["evil"], logs["good"]) if order == "evil-first" else (logs["good"], logs["evil"])
    result = pbmsim("diff", *pair)
    assert result.exit_code == 1
    assert "the particle sets differ" in result.stdout
    assert_escaped(result)


def test_check_escapes_what_it_prints_of_a_golden(logs):
    result = pbmsim("check", logs["scene"], "--golden", logs["golden"])
    assert result.exit_code == 1
    assert "only in golden: nail\\x1b]0;pwned\\x07" in result.stdout
    assert_escaped(result)


def test_plot_draws_and_reports_names_from_a_log_literally(logs, tmp_path):
    pytest.importorskip("matplotlib")
    drawn = pbmsim("plot", logs["evil"], "--quantity", "trajectory", "-o", tmp_path / "t.png")
    assert drawn.exit_code == 0, drawn.output
    assert_escaped(drawn)
    unknown = pbmsim("plot", logs["evil"], "--quantity", "trajectory", "-p", "bobb", "-o", tmp_path / "u.png")
    assert unknown.exit_code == 2
    assert_escaped(unknown)


@pytest.mark.parametrize("command", ["validate", "run"])
def test_an_error_quoting_a_path_with_control_characters_prints_them_escaped(tmp_path, command):
    result = pbmsim(command, tmp_path / f"scene{TITLE}{FORGED}.yaml")
    assert result.exit_code == 2
    assert "\x1b" not in result.stderr and "\x07" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "\\x1b]0;pwned\\x07\\nstatus ok" in result.stderr
