"""Error types that carry where the user's mistake is.

Every mistake a user can make (in a scene, on the command line, in a log file) is raised as one of
these and printed by the CLI as ``file:line:col: what is wrong; what to do`` — never as a
traceback. Internal bugs are ordinary exceptions and are allowed to show a traceback.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from dataclasses import dataclass, field


@dataclass(frozen=True, order=True)
class Position:
    """A place in a text file; ``line`` and ``col`` are 1-based, as editors show them."""

    file: str
    line: int = 0
    col: int = 0

    def __str__(self) -> str:
        if self.line <= 0:
            return self.file
        return f"{self.file}:{self.line}:{self.col}"


@dataclass(frozen=True)
class Problem:
    """One user mistake: where it is and what to do about it.

    ``more`` > 0 marks the last line of a capped list, which stands for that many problems not
    shown (see ``UserError``)."""

    position: Position
    message: str
    more: int = field(default=0, compare=False)

    def __str__(self) -> str:
        return f"{self.position}: {self.message}"


class UserError(Exception):
    """Base of every error caused by user input; the CLI prints it and exits with ``exit_code``.

    ``problems`` are sorted by position, a last line that counts problems not shown (``more`` > 0,
    see :func:`pbmsim.limits.capped`) kept last."""

    exit_code = 2

    def __init__(self, problems: list[Problem]):
        listed = sorted((p for p in problems if not p.more), key=lambda p: (p.position, p.message))
        self.problems = listed + [p for p in problems if p.more]
        super().__init__("\n".join(str(p) for p in self.problems))

    @classmethod
    def at(cls, position: Position, message: str) -> "UserError":
        return cls([Problem(position, message)])


class SceneError(UserError):
    """A scene file that cannot be read, validated or built (exit code 2)."""


class LogError(UserError):
    """A log file that is not a readable pbmsim log (exit code 2)."""


class CommandError(UserError):
    """A command-line mistake that the argument parser could not catch (exit code 2)."""


@dataclass
class SimulationFailure(Exception):
    """The simulation itself failed (e.g. a non-finite state); the log is kept, marked failed."""

    reason: str
    time: float = float("nan")
    details: dict = field(default_factory=dict)

    exit_code = 3

    def __str__(self) -> str:
        return self.reason


class Terminated(BaseException):
    """SIGTERM arrived. Like KeyboardInterrupt it unwinds the run, so the log is finalized
    (marked interrupted) before the process exits with 143."""

    exit_code = 143


def closest(word: str, choices: Iterable[str]) -> str | None:
    """The choice closest to ``word`` by its letters, or None when none is close."""
    match = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=0.6)
    return match[0] if match else None


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` or an empty string."""
    match = closest(word, choices)
    return f" (did you mean '{match}'?)" if match is not None else ""


def one_line(text: str) -> str:
    """``text`` with every character that is not printable escaped, never cut: a line on a
    terminal that no control character or newline from a file can rewrite or forge."""
    return text if text.isprintable() else shown(text, len(text))  # isprintable runs in C: fast when clean


def shown(value: object, limit: int = 40) -> str:
    """User text as it can stand inside a one-line message: characters that are not printable
    (a newline, a tab, NUL, a right-to-left override …) escaped as ``\\n``, ``\\x00``, ``\\u202e``,
    and cut to ``limit`` characters with '…'."""
    text = str(value)
    cut = len(text) > limit
    text = "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in text[:limit])
    return text + ("…" if cut else "")
