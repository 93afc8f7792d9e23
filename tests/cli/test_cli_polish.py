"""The command line as a whole: every command's help shows an example, shell completion is
offered, colours appear only on a terminal (and never with NO_COLOR), and the README's table of
exit codes names every code the commands use."""

from __future__ import annotations

import os
import pty
import re
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from pbmsim.cli import app

REPO = Path(__file__).resolve().parents[2]
COMMANDS = sorted(c.name or c.callback.__name__ for c in app.registered_commands)
COLOUR = re.compile(rb"\x1b\[[0-9;]*(?:3[0-9]|9[0-7]|38;)[0-9;]*m")
_SWITCHES = ("NO_COLOR", "FORCE_COLOR", "PY_COLORS", "GITHUB_ACTIONS", "TTY_COMPATIBLE", "TTY_INTERACTIVE")
#: The environment without the variables that switch colours on or off, on an ordinary terminal.
WITHOUT_COLOUR_SETTINGS = {
    **{k: v for k, v in os.environ.items() if k not in _SWITCHES},
    "TERM": "xterm-256color",
}


def test_every_command_is_registered():
    assert set(COMMANDS) >= {"bench", "check", "diff", "new", "plot", "replay", "run", "schema", "sweep", "validate"}


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_s_help_shows_an_example_of_itself(command):
    result = CliRunner().invoke(app, [command, "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0
    assert f"Example: pbmsim {command} " in result.stdout


def test_shell_completion_can_be_installed_or_shown():
    result = CliRunner().invoke(app, ["--help"], env={"COLUMNS": "200"})
    assert "--install-completion" in result.stdout and "--show-completion" in result.stdout


def on_a_terminal(args: list[str], env: dict) -> bytes:
    """What the command writes to a pseudo-terminal (stdout and stderr)."""
    master, slave = pty.openpty()
    process = subprocess.Popen([sys.executable, "-m", "pbmsim", *args], stdin=slave, stdout=slave, stderr=slave,
                               env={**WITHOUT_COLOUR_SETTINGS, **env})
    os.close(slave)
    out = b""
    while True:
        try:
            chunk = os.read(master, 1 << 16)
        except OSError:  # the terminal closed with the process
            break
        if not chunk:
            break
        out += chunk
    process.wait(timeout=60)
    os.close(master)
    return out


@pytest.mark.parametrize("args", [["--help"], ["run", "--help"]])
def test_colours_only_on_a_terminal_and_never_with_no_color(args):
    piped = subprocess.run([sys.executable, "-m", "pbmsim", *args], capture_output=True, timeout=60,
                           env=WITHOUT_COLOUR_SETTINGS)
    assert b"\x1b[" not in piped.stdout + piped.stderr
    assert COLOUR.search(on_a_terminal(args, {})) is not None
    assert COLOUR.search(on_a_terminal(args, {"NO_COLOR": "1"})) is None


def test_the_readme_exit_code_table_names_every_code_the_commands_use():
    readme = (REPO / "README.md").read_text()
    table = readme.split("### Exit codes", 1)[1].split("\n\n", 2)[1]
    documented = {int(code) for code in re.findall(r"^\| (\d+) \|", table, re.M)}
    used = set()
    for path in [*(REPO / "pbmsim" / "cli").glob("*.py"), REPO / "pbmsim" / "errors.py"]:
        text = path.read_text()
        used |= {int(c) for c in re.findall(r"exit_code = (\d+)", text)}
        for call in re.findall(r"typer\.Exit\(([^)]*)\)", text):  # Exit(3), Exit(143 if … else 130)
            used |= {int(c) for c in re.findall(r"\b\d+\b", call)}
    assert used <= documented and {0, 1, 2, 3, 130, 143} <= documented


@pytest.mark.parametrize(
    "args, expected",
    [
        (["run", "--bogus", "x.yaml"], "pbmsim run: No such option: --bogus; see 'pbmsim run --help'"),  # not --host
        (["run", "--forse", "x.yaml"], "pbmsim run: No such option: --forse (did you mean --force?); see"),
        (["run"], "pbmsim run: Missing argument 'SCENE'; see 'pbmsim run --help'"),
        (["run", "x.yaml", "--dt", "abc"], "pbmsim run: Invalid value for '--dt'"),
        (["frobnicate"], "pbmsim: No such command 'frobnicate'; see 'pbmsim --help'"),
    ],
)
def test_a_command_line_usage_mistake_is_one_line_and_exit_2(args, expected, tmp_path):
    import subprocess
    import sys

    result = subprocess.run([sys.executable, "-m", "pbmsim", *args], capture_output=True, text=True, cwd=tmp_path,
                            timeout=60)
    assert result.returncode == 2
    assert result.stderr.startswith(expected) and result.stderr.count("\n") == 1, result.stderr
    assert "Traceback" not in result.stderr and "╭" not in result.stderr


def test_the_progress_bar_shows_simulated_time_and_estimates_only_from_a_rate(tmp_path):
    from pbmsim.cli.scene_commands import remaining_text

    assert remaining_text(0.5, 5.0, 10.0) == "estimating"  # under a second of wall time
    assert remaining_text(3.0, 0.05, 10.0) == "estimating"  # under 1 % of the run
    assert remaining_text(10.0, 2.5, 10.0) == "about 30 s left"  # the average rate so far
    assert remaining_text(10.0, 9.99, 10.0) == "under 1 s left"
    scene = Path(__file__).resolve().parents[2] / "scenes" / "hanging_cloth.yaml"
    shown = on_a_terminal(["run", str(scene), "-o", str(tmp_path / "c.mcap"), "--duration", "6"], {"COLUMNS": "160"})
    assert re.search(rb"t = [0-9.]+ / 6 s", shown), shown[-400:]
