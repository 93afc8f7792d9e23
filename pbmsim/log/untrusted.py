"""Text that came from a file (a log's names and metadata, a scene's name, a path) as it may be
printed: a log is input like any other and pbmsim never trusts that it wrote it.

Control characters in such text would reach the terminal raw: an OSC sequence sets the window
title, CSI sequences clear the screen, an embedded newline forges a line of the report ("status
ok"). So every such string goes through :func:`plain` (or :func:`short` for one-line summaries)
where it is put into a report, and :func:`printable` escapes whatever else is left before a
report is printed; JSON output needs neither (``json.dumps`` escapes control characters)."""

from __future__ import annotations

import dataclasses

from pbmsim.errors import UserError, one_line, shown


def plain(value: object) -> str:
    """``value`` with every character that is not printable escaped (``\\x1b``, ``\\n``,
    ``\\u202e``), never cut: for names in tables and CSV, where cutting would merge two."""
    return one_line(str(value))


def short(value: object, limit: int = 200) -> str:
    """Like :func:`plain`, cut to ``limit`` characters with '…': for one summary line."""
    return shown(value, limit)


def printable(text: str) -> str:
    """A report of several lines with every non-printable character but the line ends escaped;
    the fields in it were escaped already (so this is a second fence, and changes nothing in a
    report of pbmsim's own text)."""
    return "\n".join(plain(line) for line in text.split("\n"))


def escaped_error(error: UserError) -> UserError:
    """The same error (same class and exit code) with its files and messages escaped, so that a
    name quoted from a log in a message cannot forge a line on stderr. Each message is one line:
    escaping a newline in it changes nothing that pbmsim wrote."""
    problems = [
        dataclasses.replace(p, position=dataclasses.replace(p.position, file=plain(p.position.file)),
                            message=plain(p.message))
        for p in error.problems
    ]
    return type(error)(problems)
