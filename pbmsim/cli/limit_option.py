"""The ``--limit NAME=VALUE`` option of every command that reads a scene or a log (docs/limits.md)."""

from __future__ import annotations

import typer

from pbmsim.limits import Limits

_HELP = ("Raise or lower a limit, e.g. --limit particles=5000000 (repeatable; names and defaults: "
         "docs/limits.md). Also PBMSIM_MAX_<NAME> in the environment.")


def limit_option():
    """The typer option, to be the default of a command's ``limit: list[str]`` parameter."""
    return typer.Option([], "--limit", help=_HELP, metavar="NAME=VALUE")


def limits_from(options: list[str]) -> Limits:
    """The defaults, then PBMSIM_MAX_* from the environment, then the --limit options."""
    return Limits.from_environment().with_options(options)
