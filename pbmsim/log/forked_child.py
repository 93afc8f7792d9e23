"""The child side of :mod:`pbmsim.log.forked`: the loop that reads calls from the pipe (their
payloads from the pipe or the shared ring), runs them on the inherited log writer in order, and
answers; and the wire format both sides speak (see :mod:`pbmsim.log.forked`)."""

from __future__ import annotations

import mmap
import os
import pickle
import select
import signal
import struct
from contextlib import suppress
from typing import Any

CALL = struct.Struct("<IQ")  # lengths of the pickled call and of the raw payload after it
REPLY = struct.Struct("<I")  # length of the pickled reply
#: Names of the calls the child answers itself (not methods of the target).
STOP, PING, RESUME = "", ".", "!"
#: Signals the child ignores (a terminal sends them to the whole process group) and the parent
#: blocks while it forks and while a read or write of the pipe must not be cut.
SHIELDED = {signal.SIGINT, signal.SIGTERM}


def _read_exactly(fd: int, n: int) -> bytearray | None:
    """``n`` bytes from ``fd``, or None at end-of-file."""
    buffer = bytearray(n)
    view, got = memoryview(buffer), 0
    while got < n:
        read = os.readv(fd, [view[got:]])
        if read == 0:
            return None
        got += read
    return buffer


def child_main(target: Any, hooks: tuple[str, str | None], from_parent: int, to_parent: int,
               inherited: list[int], ring: mmap.mmap) -> None:
    """The child's whole life: run calls until told to stop or the parent is gone; never returns.
    ``inherited``: the parent's ends of this pipe pair and of every other live writer's, closed
    here so that each child sees end-of-file when its own parent goes."""
    code = 0
    try:
        for sig in SHIELDED:
            signal.signal(sig, signal.SIG_IGN)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, SHIELDED)
        for fd in inherited:
            with suppress(OSError):
                os.close(fd)
        _serve(target, hooks, from_parent, to_parent, memoryview(ring))
    except BaseException as exc:  # nothing may escape into the parent's copy of the program
        # A bug here, not a user's mistake: one line, and the parent reports the lost writer.
        with suppress(Exception):
            os.write(2, f"pbmsim: the log's writing process failed: {type(exc).__name__}: {exc}\n".encode())
        code = 1
    finally:
        os._exit(code)


def _serve(target: Any, hooks: tuple[str, str | None], from_parent: int, to_parent: int, ring: memoryview) -> None:
    on_eof, on_idle = hooks
    failed = False

    def reply(*message: Any) -> None:
        try:
            body = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:  # an exception that does not pickle: send its text instead
            kind, what, error, *rest = message
            body = pickle.dumps((kind, what, RuntimeError(f"{type(error).__name__}: {error}"), *rest))
        try:
            os.write(to_parent, REPLY.pack(len(body)) + body)
        except BrokenPipeError:  # the parent is gone: write what it sent, then close the log
            pass

    while True:
        if on_idle is not None and not failed and not select.select([from_parent], [], [], 0)[0]:
            try:
                getattr(target, on_idle)()
            except BaseException as exc:
                reply("failure", "writing the log to disk", exc)
                failed = True
        head = _read_exactly(from_parent, CALL.size)
        if head is None:  # the parent is gone: keep what was written, as a killed run would
            getattr(target, on_eof)()
            return
        call_size, payload_size = CALL.unpack(head)
        what, name, args, wants_reply, in_ring = pickle.loads(_read_exactly(from_parent, call_size))
        payload = _read_exactly(from_parent, payload_size) if payload_size else None
        if in_ring is not None:
            offset, size, end = in_ring
            payload = ring[offset:offset + size]  # mcap copies it into its chunk before it is freed
        try:
            failed = _run(target, what, name, args, wants_reply, payload, failed, reply)
        finally:
            if in_ring is not None:
                reply("freed", end)
        if failed is None:  # told to stop
            return


def _run(target: Any, what: str, name: str, args: tuple, wants_reply: bool, payload, failed: bool,
         reply) -> bool | None:
    """Answer one call; whether the child is failed (skipping calls) afterwards, None to stop."""
    if name == RESUME:
        return False
    if name == STOP:
        reply("ok", None)
        return None
    if name == PING:
        reply("skipped" if failed else "ok", None)
        return failed
    if failed:
        if wants_reply:
            reply("skipped", None)
        return True
    try:
        result = getattr(target, name)(*args, *(() if payload is None else (payload,)))
    except BaseException as exc:
        if wants_reply:
            reply("failed", what, exc)
            return False
        reply("failure", what, exc)
        return True
    if wants_reply:
        reply("ok", result)
    return False
