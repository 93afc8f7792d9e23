"""The limits on what a scene may hold (pbmsim.limits): defaults, environment, options, docs."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

from pbmsim.errors import CommandError
from pbmsim.limits import DEFAULT_LIMITS, Limits, current, env_name, how_to_raise, using

DOCS = (Path(__file__).resolve().parents[1] / "docs" / "limits.md").read_text(encoding="utf-8")
NAMES = [f.name for f in dataclasses.fields(Limits)]


@pytest.mark.parametrize("name", NAMES)
def test_every_limit_is_documented_with_its_default_unit_and_variable(name):
    default = getattr(DEFAULT_LIMITS, name)
    row = next((line for line in DOCS.splitlines() if line.startswith(f"| `{name}` |")), None)
    assert row is not None, f"docs/limits.md has no row for {name}"
    cells = [cell.strip() for cell in row.strip("|").split("|")]
    assert cells[1].split(" (")[0] == f"{default:,}"
    assert cells[2] and cells[3] == f"`{env_name(name)}`"


def test_the_environment_changes_a_limit_and_the_command_line_wins_over_it():
    limits = Limits.from_environment({"PBMSIM_MAX_PARTICLES": "5_000_000", "PBMSIM_MAX_EVENTS": "1e3", "HOME": "/"})
    assert (limits.particles, limits.events) == (5_000_000, 1000)
    assert limits.replace(particles=1).particles == 1  # frozen: a changed copy
    options = limits.with_options(["particles=7", "yaml-nodes=200"])
    assert (options.particles, options.yaml_nodes, options.events) == (7, 200, 1000)
    assert Limits.from_environment({}) == DEFAULT_LIMITS


@pytest.mark.parametrize("text", ["0", "-1", "lots", "1.5", "1e400", "", "0x10", "1__0"])
def test_a_bad_value_in_the_environment_is_a_command_error_naming_the_variable(text):
    with pytest.raises(CommandError) as caught:
        Limits.from_environment({"PBMSIM_MAX_SPRINGS": text})
    assert str(caught.value) == (
        f"PBMSIM_MAX_SPRINGS: the limit springs must be a whole number >= 1 (e.g. 5000000 or 5e6); got '{text}'"
    )


@pytest.mark.parametrize(("option", "message"), [
    ("particle=5", "--limit: unknown limit 'particle' (did you mean 'particles'?); limits: file_bytes, "),
    ("particles", "--limit: 'particles' is not NAME=VALUE; write e.g. --limit particles=5000000"),
    ("=5", "--limit: '=5' is not NAME=VALUE"),
    ("events=many", "--limit: the limit events must be a whole number >= 1"),
])
def test_a_bad_limit_option_says_what_is_wrong(option, message):
    with pytest.raises(CommandError) as caught:
        DEFAULT_LIMITS.with_options([option])
    assert str(caught.value).startswith(message)


def test_limits_in_code_must_be_whole_numbers_of_at_least_one():
    for bad in (0, -5, 1.5, True, "3"):
        with pytest.raises(ValueError, match="must be a whole number >= 1"):
            DEFAULT_LIMITS.replace(events=bad)


def test_the_limits_in_force_are_the_environments_unless_a_block_sets_them(monkeypatch):
    monkeypatch.setenv("PBMSIM_MAX_FRAMES", "12")
    assert current().frames == 12
    with using(DEFAULT_LIMITS.replace(frames=3)):
        assert current().frames == 3
    assert current().frames == 12


def test_each_message_says_how_to_raise_the_limit():
    assert how_to_raise("particles") == "raise it with --limit particles=N or PBMSIM_MAX_PARTICLES=N"
    assert all(re.fullmatch(r"PBMSIM_MAX_[A-Z_]+", env_name(name)) for name in NAMES)
