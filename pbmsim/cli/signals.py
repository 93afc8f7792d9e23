"""Ctrl-C (SIGINT) and SIGTERM for the command line: one line and exit 130 / 143, at any moment.

The first signal unwinds what runs, as KeyboardInterrupt or ``Terminated``, so that the code on
the way finishes its log (marked interrupted) or removes its temporary file. A later signal is
only noted: a second Ctrl-C must not cut that cleanup short and leave a half-written file, nor
raise inside an ``except`` or ``finally`` that is handling the first one. Only a signal more than
``STUCK_SECONDS`` after the first, when the cleanup seems stuck, ends the process at once. Once
the command's exit code is decided (``closing``), signals are ignored, so none raises, or kills,
while the interpreter exits.

The first signal is not raised inside the standard library's locks, conditions and queues: an
exception there can leave a condition half-notified (the log's writing thread then waits for
ever). It is raised as soon as control is back in the code that called them.

``install`` runs before typer and the commands are imported (``pbmsim.cli``), so a signal during
start-up is handled the same way; a stop that escapes everything (during those imports) is said
in one line by the exception hook, not as a traceback.
"""

from __future__ import annotations

import os
import signal
import sys
import time

_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}
#: [s] after the first signal, a later one means the cleanup is stuck: exit without it.
STUCK_SECONDS = 3.0
#: [s] a deferred stop waits for the code it arrived in to return, before taking that code to be
#: blocked in a wait (bookkeeping takes microseconds).
BLOCKED_SECONDS = 0.1
#: Modules whose frames a stop must not be raised in: their bookkeeping is not exception-safe, or
#: (the import system's lock callbacks, weakref callbacks) an exception there is only printed as
#: "ignored" and the stop would be lost.
_FRAGILE = ("threading", "queue", "concurrent.futures", "multiprocessing", "importlib", "weakref")

#: The first signal received (None: none yet), and when [s, monotonic clock].
_first: int | None = None
_first_at = 0.0
#: A stop that waits to be raised outside the standard library's synchronization: (the frame it
#: arrived in, its instruction then, the function that stops waiting), or None.
_pending = None
#: True once the exit code is decided: signals are then ignored.
_closing = False
_installed = False
_previous_hook = sys.excepthook
#: pbmsim.errors.Terminated, imported once the handlers are in place (its imports take tens of ms).
_Terminated = None


def install() -> None:
    """Make SIGINT and SIGTERM unwind the command once (idempotent)."""
    global _installed, _previous_hook, _Terminated
    if _installed:
        return
    for signum in _CODES:
        # A signal ignored when the process started stays ignored (a shell starts a background
        # job with Ctrl-C ignored; nohup ignores hang-ups the same way).
        if signal.getsignal(signum) is not signal.SIG_IGN:
            signal.signal(signum, _on_signal)
    _previous_hook = sys.excepthook
    sys.excepthook = _excepthook
    _installed = True
    from pbmsim.errors import Terminated

    _Terminated = Terminated
    if _first is not None:  # it arrived during that import, and was only noted: raise it now
        raise _stop()


class Interrupted(KeyboardInterrupt):
    """Ctrl-C, as the command line raises it. A subclass, not KeyboardInterrupt itself: CPython
    marks the process to be killed by SIGINT at exit, whatever its exit code, when a plain
    KeyboardInterrupt leaves an ``eval`` of a string (numpy evaluates some while importing),
    even if the program then handles it."""


def _stop() -> BaseException:
    return Interrupted() if _first == signal.SIGINT else _Terminated()


def _on_signal(signum, frame):
    global _first, _first_at
    if _closing:
        return
    if _first is not None:
        if time.monotonic() - _first_at > STUCK_SECONDS:
            _give_up()
        return
    _first, _first_at = signum, time.monotonic()
    if _Terminated is None:  # still importing pbmsim.errors: install() raises it right after
        return
    from pbmsim import interrupts

    if interrupts.deferred(_raise_stop):  # inside a section that must not be cut: at its end
        return
    outer = frame
    while outer is not None and str(outer.f_globals.get("__name__")).startswith(_FRAGILE):
        outer = outer.f_back
    if outer is frame or outer is None:
        raise _stop()
    _raise_back_in(outer, blocked_in=frame)


def _raise_stop() -> None:
    raise _stop()


def _raise_back_in(frame, *, blocked_in) -> None:
    """Raise the stop at the next line (or return) of ``frame``, once the calls it made into
    the standard library's synchronization return; or, if ``blocked_in`` (the innermost frame)
    is still at the same instruction ``BLOCKED_SECONDS`` later, there: it is then blocked in a
    wait, which an exception leaves safely (a lock's wait, a join)."""
    global _pending
    previous = sys.gettrace()

    def on_event(f, event, arg):
        if f is frame:
            _done()
            raise _stop()
        return None

    def _done():
        global _pending
        _pending = None
        signal.setitimer(signal.ITIMER_REAL, 0)
        frame.f_trace = None
        sys.settrace(previous)

    _pending = (blocked_in, blocked_in.f_lasti, _done)
    signal.signal(signal.SIGALRM, _on_alarm)
    signal.setitimer(signal.ITIMER_REAL, BLOCKED_SECONDS)
    frame.f_trace = on_event
    frame.f_trace_lines = True
    # Frame-local tracing runs only while a global trace function is set; it traces no new call.
    sys.settrace(previous or (lambda f, event, arg: None))


def _on_alarm(signum, frame):
    global _pending
    if _pending is None or _closing:
        return
    blocked_in, at, done = _pending
    fragile = str(frame.f_globals.get("__name__")).startswith(_FRAGILE)
    if not fragile or (frame is blocked_in and frame.f_lasti == at):
        done()
        raise _stop()
    _pending = (frame, frame.f_lasti, done)  # moved on, into another wait: look again later
    signal.setitimer(signal.ITIMER_REAL, BLOCKED_SECONDS)


def _give_up() -> None:
    """A signal long after the first: the cleanup is stuck; exit now with the first's code."""
    closing()
    code = _CODES[_first]
    os.write(2, b"pbmsim: stopped again while finishing up; exiting without waiting\n")
    os._exit(code)


def closing() -> None:
    """The exit code is decided: from now on a signal is ignored, never raised."""
    global _closing
    _closing = True
    # Ignored by the kernel, not only by the handler: at exit the interpreter puts back the
    # default action of every signal it has a Python handler for, and that would kill the
    # process by the signal after its message was said.
    for signum in _CODES:
        if signal.getsignal(signum) is _on_signal:
            signal.signal(signum, signal.SIG_IGN)


def stopped(stop: BaseException) -> int:
    """Say in one line that the command was stopped by ``stop`` (KeyboardInterrupt or
    Terminated); return its exit code."""
    closing()
    if _first is not None:
        terminated = _first == signal.SIGTERM
    else:  # raised, not signalled (e.g. a sweep passing on its runs' stop)
        terminated = _Terminated is not None and isinstance(stop, _Terminated)
    print(f"pbmsim: {'terminated' if terminated else 'interrupted'}", file=sys.stderr, flush=True)
    return 143 if terminated else 130


def stop_behind(error: BaseException) -> BaseException | None:
    """The KeyboardInterrupt or Terminated that ``error`` was raised from (its cause or context,
    at any depth), or None."""
    seen = set()
    while error is not None and id(error) not in seen:
        seen.add(id(error))
        if isinstance(error, KeyboardInterrupt) or (_Terminated is not None and isinstance(error, _Terminated)):
            return error
        error = error.__cause__ or error.__context__
    return None


def _excepthook(kind, value, traceback) -> None:
    """A stop that reached the top (e.g. during the imports before ``main``): one line, no
    traceback. Anything else (a bug) keeps its traceback; an interactive session is left alone."""
    stop = stop_behind(value) if isinstance(value, BaseException) else None
    if stop is None or hasattr(sys, "ps1") or sys.flags.interactive:
        _previous_hook(kind, value, traceback)
        return
    code = stopped(stop)
    try:
        sys.stdout.flush()
    except Exception:  # a closed or broken stdout: nothing more can be said there
        pass
    # Not sys.exit: the interpreter would unwind into module teardown, where nothing is ours.
    os._exit(code)
