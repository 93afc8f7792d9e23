"""Bounds on what pbmsim accepts, so that hostile input is refused quickly with bounded memory.

Every limit has a default (``DEFAULT_LIMITS``), an environment variable ``PBMSIM_MAX_<NAME>``
and a command-line form ``--limit NAME=VALUE`` (``pbmsim run`` and ``pbmsim validate``); the
Python API takes ``limits=`` (``pbmsim.load(path, limits=DEFAULT_LIMITS.replace(particles=10**7))``).
The command line wins over the environment, which wins over the defaults. docs/limits.md lists
them with the time it takes to refuse input at each.

The defaults are chosen so that input past any of them is refused well within a second, in tens
of MiB, on a small machine: composing a YAML node costs time and memory whatever it holds, so
``yaml_nodes`` bounds that (``benchmarks/hostile_input.py`` measures every limit).
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import os
import re
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass

from pbmsim.errors import CommandError, Position, Problem

ENV_PREFIX = "PBMSIM_MAX_"


@dataclass(frozen=True)
class Limits:
    """The bounds on one scene and its run; every value is a whole number >= 1.

    Attributes (units in brackets):

    * ``file_bytes`` — size of a scene file [bytes]; a larger file is refused from its size,
      without reading it.
    * ``yaml_nodes`` — YAML nodes of a scene (every scalar, list, mapping and key, counting what
      aliases expand to) [nodes]; counted while the YAML is composed, so refusal is early.
    * ``yaml_aliases`` — nodes reached again through aliases [nodes] (a "billion laughs").
    * ``yaml_depth`` — nesting of lists and mappings [levels]; a scene needs about 6.
    * ``particles`` — particles of a scene after generators are expanded, counting those
      ``create`` events add [particles]; counted from the entries before anything is allocated.
    * ``springs`` — springs, counted the same way [springs].
    * ``events`` — entries of the timeline ``events:`` [events].
    * ``frames`` — output frames of a run after the one at t = 0, duration / interval [frames].
    * ``selected`` — particle indices all the selectors of a scene pick together [indices].
    * ``expression_chars`` — length of one field expression [characters].
    * ``adaptive_steps`` — internal step attempts (accepted and rejected) an adaptive solver may
      take from one output frame (or event) to the next [steps]; past it, or as soon as a
      prediction says ten times as many are needed, the run stops (exit 3): the scene is too
      stiff for the method.
    * ``steps`` — solver steps of one run [steps]: a fixed-step run's duration / dt is checked
      when the scene is built; an adaptive run counts its accepted steps as it goes (exit 3).
    * ``problems`` — problems one command reports [problems]; past it the rest are counted
      ("… and N more"), and checks that cost time per problem (e.g. "did you mean") stop.
    * ``chunk_bytes`` — what one chunk of a log may expand to when it is read [bytes], beyond
      the largest frame the log's own layout allows; bounds decompression bombs.
    * ``runs`` — runs of one sweep (the combinations of its parameters) [runs].
    """

    file_bytes: int = 4 * 1024 * 1024
    yaml_nodes: int = 50_000
    yaml_aliases: int = 20_000
    yaml_depth: int = 100
    particles: int = 2_000_000
    springs: int = 8_000_000
    events: int = 5_000
    frames: int = 1_000_000
    selected: int = 50_000_000
    expression_chars: int = 500
    adaptive_steps: int = 50_000
    steps: int = 100_000_000
    problems: int = 200
    chunk_bytes: int = 16 * 1024 * 1024
    runs: int = 10_000

    def __post_init__(self):
        for name, value in self.items():
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"limit {name} must be a whole number >= 1, got {value!r}")

    def items(self) -> Iterator[tuple[str, int]]:
        for f in dataclasses.fields(self):
            yield f.name, getattr(self, f.name)

    def replace(self, **changes: int) -> "Limits":
        """These limits with some changed: ``DEFAULT_LIMITS.replace(particles=10_000_000)``."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_environment(cls, environ: Mapping[str, str] | None = None, *, base: "Limits | None" = None) -> "Limits":
        """``base`` (the defaults) with every ``PBMSIM_MAX_<NAME>`` of ``environ`` applied; a bad
        value is a CommandError naming the variable."""
        environ = os.environ if environ is None else environ
        changes = {}
        for name, _ in (base or DEFAULT_LIMITS).items():
            variable = env_name(name)
            if variable in environ:
                changes[name] = _whole_number(environ[variable], Position(variable), name)
        return (base or DEFAULT_LIMITS).replace(**changes)

    def with_options(self, options: Iterable[str]) -> "Limits":
        """These limits with command-line ``NAME=VALUE`` options applied (``--limit``)."""
        changes = {}
        names = [name for name, _ in self.items()]
        for option in options:
            where = Position("--limit")
            name, equals, text = option.partition("=")
            name = name.strip().replace("-", "_")
            if not equals or not name:
                raise CommandError.at(where, f"'{option}' is not NAME=VALUE; write e.g. --limit particles=5000000")
            if name not in names:
                from pbmsim.errors import did_you_mean

                raise CommandError.at(
                    where, f"unknown limit '{name}'{did_you_mean(name, names)}; limits: {', '.join(names)}"
                )
            changes[name] = _whole_number(text, where, name)
        return self.replace(**changes)


def env_name(limit: str) -> str:
    """The environment variable of a limit: ``particles`` → ``PBMSIM_MAX_PARTICLES``."""
    return ENV_PREFIX + limit.upper()


def capped(problems: list[Problem], limit: int | None = None) -> list[Problem]:
    """``problems`` sorted by position and cut to ``limit`` (the limit ``problems`` in force when
    not given), the rest counted in a last line '… and N more problems'. Counting lines already
    among ``problems`` (from errors gathered into one) are summed into that one line."""
    limit = current().problems if limit is None else limit
    listed = sorted((p for p in problems if not p.more), key=lambda p: (p.position, p.message))
    hidden = sum(p.more for p in problems) + max(len(listed) - limit, 0)
    if not hidden:
        return listed
    first_file = next((p.position.file for p in problems if p.more), listed[-1].position.file if listed else "")
    return listed[:limit] + [Problem(Position(first_file), (
        f"… and {hidden:,} more problem{'s' if hidden != 1 else ''} not shown (the limit problems is {limit:,}); "
        f"fix these first, or {how_to_raise('problems')}"), more=hidden)]


def count_text(count: int) -> str:
    """A count for a message about a limit: 12,345,678, or about 1e+40 for the absurd ones."""
    return f"{count:,}" if count < 10**15 else f"about 1e+{len(str(count)) - 1}"


def how_to_raise(limit: str) -> str:
    """The end of a message about a limit that was exceeded."""
    return f"raise it with --limit {limit}=N or {env_name(limit)}=N"


_NUMBER = re.compile(r"^\s*(?:[0-9][0-9_]*|[0-9]+(?:\.[0-9]*)?[eE]\+?[0-9]+)\s*$")


def _whole_number(text: str, where: Position, name: str) -> int:
    """A limit's value: digits (``2_000_000`` is fine) or an exact power form such as ``1e6``."""
    value = None
    if _NUMBER.match(text) and len(text) < 40:
        try:
            number = float(text) if any(c in text for c in "eE.") else int(text)
            value = int(number) if number == int(number) else None
        except (ValueError, OverflowError):  # `1__0`, `1e400`
            value = None
    if value is None or value < 1:
        raise CommandError.at(
            where, f"the limit {name} must be a whole number >= 1 (e.g. 5000000 or 5e6); got '{text}'"
        )
    return value


DEFAULT_LIMITS = Limits()

_ACTIVE: contextvars.ContextVar[Limits | None] = contextvars.ContextVar("pbmsim_limits", default=None)


def current() -> Limits:
    """The limits in force: those of the innermost ``using`` block, else the defaults with the
    environment applied."""
    active = _ACTIVE.get()
    return active if active is not None else Limits.from_environment()


@contextlib.contextmanager
def using(limits: Limits) -> Iterator[Limits]:
    """Make ``limits`` the ones in force inside the block (a run uses its scene's limits)."""
    token = _ACTIVE.set(limits)
    try:
        yield limits
    finally:
        _ACTIVE.reset(token)
