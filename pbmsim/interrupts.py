"""Sections of code that a Ctrl-C or SIGTERM must not cut in two.

Writing one message into a log is several steps inside the MCAP writer (count it, add it to the
open chunk, maybe end the chunk and index it): stopped between two of them, the log's summary
would count a message or index a chunk that its data does not hold, and the log would read as
corrupt. Importing a library with C extensions (matplotlib) is another: stopped inside an
extension's initialization, the import fails as if the library were missing. ``with critical():`` around such steps makes a stop that arrives inside wait until the
section ends; the command line's signal handling (``pbmsim.cli.signals``) asks ``deferred()``
before it raises, and the stop is raised when the outermost section exits.
"""

from __future__ import annotations

_depth = 0
#: Called with no arguments when the outermost section ends and a stop waited for it; raises it.
_pending = None


class _Critical:
    __slots__ = ()

    def __enter__(self) -> None:
        global _depth
        _depth += 1

    def __exit__(self, *exc_info) -> None:
        global _depth, _pending
        _depth -= 1
        if _depth == 0 and _pending is not None:
            pending, _pending = _pending, None
            pending()


_CRITICAL = _Critical()


def critical() -> _Critical:
    """A context manager: a stop that arrives inside is raised when the section ends."""
    return _CRITICAL


def deferred(raise_stop) -> bool:
    """If a critical section runs now, keep ``raise_stop`` (a function that raises the stop) to
    be called when it ends, and return True; else return False (the caller raises now)."""
    global _pending
    if _depth == 0:
        return False
    _pending = raise_stop
    return True
