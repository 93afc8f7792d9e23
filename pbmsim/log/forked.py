"""A forked child process that runs a log writer's calls in order while the simulation goes on.

Chunking, LZ4 and CRCs of a large frame are several passes over its bytes: on the simulating
thread they cost the run their whole time, and from a second thread much of it again (the mcap
writer's Python and copies hold the GIL the simulation needs). The child is a fork of the writer
at the moment it hands over: it inherits the started mcap writer and the open file and runs the
writer's own methods on them, by name, in the order sent, so the bytes are those the calling
thread would write. A frame's arrays are copied once, into a ring of shared memory the child
reads them from; small payloads and those too large for the ring go through the pipe.

The child's loop and the wire format are in :mod:`pbmsim.log.forked_child`. Wire format, parent
to child: ``<I Q`` (lengths of the pickled call and of the raw payload that
follows it in the pipe), the pickled ``(what, name, args, reply, ring)``, the payload; ``ring``
is None or the payload's (offset, size, end position) in the ring. Child to parent: ``<I`` and a
pickled ``("ok", result)``, ``("skipped", None)``, ``("failed", what, error)`` (of a call that
wants a reply), ``("failure", what, error)`` (of one that does not) or ``("freed", end)`` (the
ring up to ``end`` may be reused). After a failure the child skips calls until ``resume``.

The child ignores SIGINT and SIGTERM (a terminal sends them to the whole process group): the
parent answers them by finishing the log through it. If the parent dies, the child reads
end-of-file and closes the log as a killed run leaves it, with every frame it received. Linux
only (``AVAILABLE``): elsewhere forking a process with threads of system libraries is not safe.
"""

from __future__ import annotations

import math
import mmap
import os
import pickle
import select
import signal
import sys
import time
import warnings
import weakref
from contextlib import suppress
from typing import Any, Sequence

from pbmsim.log.forked_child import CALL, PING, REPLY, RESUME, SHIELDED, STOP, child_main

try:
    import fcntl
except ImportError:  # not POSIX: no forked writer (AVAILABLE is False)
    fcntl = None

#: Whether logs can be written by a forked process on this platform.
AVAILABLE = sys.platform.startswith("linux") and hasattr(os, "fork")

_F_SETPIPE_SZ = getattr(fcntl, "F_SETPIPE_SZ", 1031)  # Linux's value; the name is Python >= 3.10
#: Smallest ring of shared memory [bytes]; LogWriter makes it two frames when that is more.
RING_MIN = 1 << 20
#: Payloads from this size [bytes] on go through the ring; smaller ones (a frame's JSON
#: diagnostics) ride in the pipe with their call, which spares the child's "freed" reply.
_RING_FROM = 1 << 12
#: Seconds between looks at the child's replies between frames: how late a failed write may be
#: reported.
_POLL_EVERY = 0.02
#: Seconds between checks that the child is still there while waiting on it.
_POLL = 0.1
#: The pipe ends of every live worker, closed in each new child so that a child never holds
#: another child's pipe open (which would hide the parent's death from it).
_LIVE: "weakref.WeakSet[ForkedWorker]" = weakref.WeakSet()


class WorkerGone(RuntimeError):
    """The child ended without being asked to (killed, or a bug in it)."""


class ForkedWorker:
    """Runs methods of ``target`` (as it is at this moment, copied by fork) in a child process.

    :meth:`submit` sends a call and returns at once; :meth:`call` waits for its result and raises
    its exception. A failed :meth:`submit` is kept in ``failure`` (taken in by :meth:`poll` and
    :meth:`call`); the owner reports it and calls :meth:`resume`. ``on_eof`` names the method the
    child runs when the parent goes away without :meth:`stop`; ``on_idle``, one it runs whenever
    no call is waiting. Raises OSError if no process can be made (nothing is left open then).
    """

    def __init__(self, target: Any, *, on_eof: str, on_idle: str | None = None, ring_bytes: int = RING_MIN):
        #: (what, exception) of the first submitted call that failed, or None.
        self.failure: tuple[str, BaseException] | None = None
        self._unsent: list[memoryview] = []  # held calls, or the rest of one a signal interrupted
        self._replies = bytearray()  # bytes from the child not yet taken as replies
        # The ring: payloads are placed at increasing positions (offset = position % size), each
        # in one piece; the child reports how far it has read ("freed").
        self._ring = mmap.mmap(-1, ring_bytes)  # shared with the child: anonymous, MAP_SHARED
        self._placed = self._freed = 0
        self._polled = -math.inf  # when poll() last looked at the replies [s, monotonic]
        from_parent, to_child = os.pipe()  # (read end, write end)
        from_child, to_parent = os.pipe()
        old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, SHIELDED)  # no Ctrl-C before SIG_IGN
        try:
            try:
                pid = self._fork(target, (on_eof, on_idle), from_parent, to_parent, to_child, from_child)
            except OSError:  # no process to be had (a process limit, no memory)
                for fd in (from_parent, to_child, from_child, to_parent):
                    os.close(fd)
                self._ring.close()
                raise
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        os.close(from_parent)
        os.close(to_parent)
        self.pid = pid
        self._to_child, self._from_child = to_child, from_child
        os.set_blocking(to_child, False)  # so a full pipe can be waited on interruptibly
        os.set_blocking(from_child, False)  # so a look at the replies is one read
        with suppress(OSError):  # room for whole frames: fewer wake-ups of either side
            fcntl.fcntl(to_child, _F_SETPIPE_SZ, 1 << 20)
        _LIVE.add(self)

    def _fork(self, target, hooks, from_parent, to_parent, to_child, from_child) -> int:
        with warnings.catch_warnings():
            # Python >= 3.12 warns about forking a process with threads (numpy's BLAS pool). The
            # child runs only the log writer's Python and zlib/lz4/zstd: no BLAS, no lock another
            # thread could hold.
            warnings.simplefilter("ignore", DeprecationWarning)
            pid = os.fork()
        if pid == 0:  # the child: never returns
            inherited = [to_child, from_child, *(fd for w in _LIVE for fd in (w._to_child, w._from_child))]
            child_main(target, hooks, from_parent, to_parent, inherited, self._ring)
        return pid

    # -- sending --------------------------------------------------------------------------------

    def submit(self, what: str, name: str, *args: Any, payload: Sequence[Any] = (), hold: bool = False) -> None:
        """Run ``target.name(*args, joined payload)`` after everything sent before. ``payload``:
        buffers (bytes, contiguous arrays), copied once, into the ring or the pipe. With
        ``hold`` the call may wait here until :meth:`flush` or the next call that is not held,
        so that several reach the child in one write, which wakes it once."""
        self._send(what, name, args, payload, reply=False, hold=hold)

    def flush(self) -> None:
        """Send the held calls."""
        self._finish_unsent()

    def call(self, what: str, name: str, *args: Any) -> Any:
        """Run ``target.name(*args)`` after everything sent before and return its result; its
        exception is raised here. A failure of an earlier :meth:`submit` is kept in ``failure``
        and this call is skipped (returns None)."""
        self._send(what, name, args, (), reply=True)
        while True:
            reply = self._read_reply(block=True)
            if reply[0] == "failed":
                raise reply[2]
            if reply[0] in ("ok", "skipped"):
                return reply[1]

    def wait(self) -> None:
        """Return when every call sent so far has run (or been skipped)."""
        self.call("waiting for the log's writes", PING)

    def resume(self) -> None:
        """After the owner has reported ``failure``: run the calls sent from now on."""
        self.failure = None
        self._send("resuming", RESUME, (), (), reply=False)

    def poll(self) -> None:
        """Take in the failures the child has reported so far (into ``failure``), at most every
        ``_POLL_EVERY`` seconds (each look is a read between two signal-mask calls)."""
        now = time.monotonic()
        if now - self._polled < _POLL_EVERY:
            return
        self._polled = now
        self._read_more(block=False)
        while self._take_reply() is not None:
            pass

    def stop(self, *, discard: bool = False) -> None:
        """End the child: after the calls already sent, or at once with ``discard``; it is reaped."""
        if self.pid is None:
            return
        if discard:
            self._kill()
            return
        try:
            self.call("stopping the log's writer", STOP)
        except WorkerGone:
            return  # reaped
        self._reap(block=True)

    # -- internals ------------------------------------------------------------------------------

    def _send(self, what: str, name: str, args: tuple, payload: Sequence[Any], *, reply: bool,
              hold: bool = False) -> None:
        views = [memoryview(p).cast("B") for p in payload]
        size = sum(v.nbytes for v in views)
        ring = self._place(views, size) if payload and size >= _RING_FROM else None
        if ring is not None:
            views, size = [], 0
        head = pickle.dumps((what, name, args, reply, ring), protocol=pickle.HIGHEST_PROTOCOL)
        held = hold and not reply
        if held and size < _RING_FROM:  # a small view of an array is copied: cheaper than a write
            views = [v if v.readonly else memoryview(bytes(v)) for v in views]
        self._unsent += [memoryview(CALL.pack(len(head), size) + head), *(v for v in views if v.nbytes)]
        if held and all(v.readonly for v in views):  # only what cannot change waits (a large array: sent now)
            return
        try:
            self._finish_unsent()
        except BaseException:  # interrupted: the rest goes first next time, so keep its bytes as
            self._unsent = [memoryview(bytes(v)) for v in self._unsent]  # they are now
            raise

    def _place(self, views: list[memoryview], size: int) -> tuple[int, int, int] | None:
        """Copy a payload into the ring, once there is room; its (offset, size, end position),
        or None if it is larger than half the ring (it then goes through the pipe)."""
        capacity = len(self._ring)
        if size > capacity // 2:
            return None
        start = self._placed
        if start % capacity + size > capacity:  # one piece: skip the rest of the ring
            start += capacity - start % capacity
        while start + size - self._freed > capacity:  # wait for the child to read on
            self._finish_unsent()  # the held calls first: freeing the ring may need them
            self._read_reply(block=True)
        offset = start % capacity
        with memoryview(self._ring) as ring:  # released even if a signal interrupts the copy
            for view in views:
                ring[offset:offset + view.nbytes] = view
                offset += view.nbytes
        self._placed = start + size
        return start % capacity, size, self._placed

    def _finish_unsent(self) -> None:
        """Write the calls not yet sent: held ones, and the rest of one a signal interrupted.
        Signals are blocked around each write and its bookkeeping, so an interrupt between the
        two cannot lose track of what was sent (the stream would be corrupt); it arrives in the
        interruptible wait instead, and the rest goes first next time."""
        while self._unsent:
            old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, SHIELDED)
            try:
                try:
                    sent = os.writev(self._to_child, self._unsent[:64])  # IOV_MAX is 1024 on Linux
                except BlockingIOError:
                    sent = 0
                except BrokenPipeError:
                    self._unsent = []
                    raise self._gone() from None
                while sent:
                    first = self._unsent[0]
                    if sent >= first.nbytes:
                        sent -= first.nbytes
                        self._unsent.pop(0)
                    else:
                        self._unsent[0] = first[sent:]
                        sent = 0
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
            if self._unsent:
                select.select([self._from_child], [self._to_child], [], _POLL)
                self._check_alive()

    def _read_reply(self, *, block: bool):
        """One reply from the child, or None when ``block`` is false and none has arrived. A
        reported failure of a submitted call is kept in ``failure`` (and returned)."""
        while True:
            reply = self._take_reply()
            if reply is not None:
                return reply
            if not self._read_more(block=block):
                return None

    def _read_more(self, *, block: bool) -> bool:
        """Add what the child has written to ``_replies``: one read, after waiting for something
        to read with ``block``; False if there was nothing (only without ``block``)."""
        while True:
            if block and not select.select([self._from_child], [], [], _POLL)[0]:
                self._check_alive()
                continue
            old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, SHIELDED)  # no byte read is lost
            try:
                try:
                    data = os.read(self._from_child, 1 << 16)
                except BlockingIOError:
                    data = None
                else:
                    self._replies += data
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
            if data == b"":
                raise self._gone()
            if data is not None:
                return True
            if not block:
                return False

    def _take_reply(self):
        """The next whole reply in ``_replies``, or None; "freed" and "failure" are noted."""
        buffered = self._replies
        if len(buffered) < REPLY.size:
            return None
        end = REPLY.size + REPLY.unpack_from(buffered)[0]
        if len(buffered) < end:
            return None
        reply = pickle.loads(buffered[REPLY.size:end])
        del buffered[:end]
        if reply[0] == "freed":
            self._freed = reply[1]
        elif reply[0] == "failure":
            if self.failure is None:
                self.failure = (reply[1], reply[2])
        return reply

    def _check_alive(self) -> None:
        if self._reap(block=False):
            raise self._gone()

    def _gone(self) -> WorkerGone:
        self._kill()
        return WorkerGone("the log's writing process has ended unexpectedly")

    def _kill(self) -> None:
        if self.pid is not None:
            try:
                os.kill(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self._reap(block=True)

    def _reap(self, *, block: bool) -> bool:
        """Collect the child if it has ended (waiting for it with ``block``); True if it has."""
        if self.pid is None:
            return True
        try:
            pid, _ = os.waitpid(self.pid, 0 if block else os.WNOHANG)
        except ChildProcessError:  # reaped elsewhere (a SIGCHLD handler of the program)
            pid = self.pid
        if pid == 0:
            return False
        self._release()
        return True

    def _release(self) -> None:
        """Close this end of the pipes and the ring; the child is no longer this worker's."""
        self.pid = None
        for fd in (self._to_child, self._from_child):
            try:
                os.close(fd)
            except OSError:
                pass
        with suppress(BufferError):  # a view still held by a traceback: unmapped when it goes
            self._ring.close()
        _LIVE.discard(self)

    def __del__(self) -> None:  # a forgotten worker must not leave a child behind
        if getattr(self, "pid", None) is not None:
            self._kill()
