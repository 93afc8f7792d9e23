"""Help reads as written: every bracketed unit or extra of a help text shows, placeholders are
words (never Python's types), flags are flags; -h is --help, and --version prints the version."""

from __future__ import annotations

import re

import pytest
import typer.main
from typer.testing import CliRunner

from pbmsim.cli.app import app
from pbmsim.fingerprint import package_version

WIDE = {"COLUMNS": "400", "NO_COLOR": "1"}
COMMANDS = sorted(typer.main.get_command(app).commands)
PYTHON_TYPES = re.compile(r"<(?:list\[|bool>|float>|int>|str>|path>|Path>|tuple)")


def _help(*args: str) -> str:
    result = CliRunner().invoke(app, [*args, "--help"], env=WIDE)
    assert result.exit_code == 0, result.output
    return result.output


def _written_texts(command: str) -> list[str]:
    """The help texts of a command and its parameters, as the source writes them."""
    cmd = typer.main.get_command(app).commands[command]
    return [text for text in [cmd.help, *(getattr(p, "help", None) for p in cmd.params)] if text]


def test_the_help_texts_do_hold_bracketed_units_so_the_check_below_can_fail():
    bracketed = [m for c in COMMANDS for t in _written_texts(c) for m in re.findall(r"\[[^\]]*\]", t)]
    assert "[s]" in bracketed and "pbmsim[fast]" in " ".join(_written_texts("run"))


@pytest.mark.parametrize("command", COMMANDS)
def test_every_bracketed_unit_and_extra_in_a_help_text_shows(command):
    shown = " ".join(_help(command).split())
    for text in _written_texts(command):
        for word in re.findall(r"\S*\[[^\]]*\]\S*", text):
            assert word.rstrip(".,;:") in shown, (command, word)


@pytest.mark.parametrize("command", ["", *COMMANDS])
def test_placeholders_are_words_and_flags_take_none(command):
    shown = _help(*([command] if command else []))
    assert PYTHON_TYPES.search(shown) is None, PYTHON_TYPES.search(shown)


def test_a_required_argument_is_named_in_capitals_in_usage_and_errors():
    assert "run [OPTIONS] {SCENE}" in _help("run")
    missing = CliRunner().invoke(app, ["run"], env=WIDE)
    assert missing.exit_code == 2 and "Missing argument 'SCENE'" in missing.output


@pytest.mark.parametrize("command", ["", "run", "replay"])
def test_dash_h_is_help(command):
    args = [command] if command else []
    assert CliRunner().invoke(app, [*args, "-h"], env=WIDE).output == _help(*args)


def test_version_prints_pbmsims_version_and_exits_0():
    result = CliRunner().invoke(app, ["--version"])
    assert (result.exit_code, result.output) == (0, f"pbmsim {package_version('pbmsim')}\n")


def test_short_options_mean_one_thing_on_every_command():
    meanings: dict[str, set[str]] = {}
    for name, command in typer.main.get_command(app).commands.items():
        for param in command.params:
            for opt in param.opts:
                if len(opt) == 2:
                    long = next((o for o in param.opts if o.startswith("--")), opt)
                    meanings.setdefault(opt, set()).add(long)
    assert all(len(longs) == 1 for longs in meanings.values()), meanings
    assert meanings["-p"] == {"--particle"} and meanings["-s"] == {"--solver"} and meanings["-o"] == {"--output"}
