"""One background thread that runs a log's writes in order, while the simulation goes on.

Chunking, CRCs, LZ4 and the file writes of a large frame cost several passes over its bytes;
done on the simulating thread they were 5–6 % of a 100×100 cloth's run (docs/performance.md).
zlib, lz4 and file writes release the GIL, so on a machine with a second core they overlap
with the next steps. The log's bytes do not change: one thread, one queue, the same calls in
the same order.

The queue is short (``depth`` calls waiting), so a slow disk holds the simulation back instead
of piling frames up in memory. The first exception a call raises is kept in ``failure`` and
later calls are skipped; the owner reports it on the simulating thread.
"""

from __future__ import annotations

import queue
import threading
from typing import Any, Callable

_STOP = object()
#: Seconds between checks that the thread is still there while waiting on it.
_POLL = 0.1


class OrderedWorker:
    def __init__(self, *, depth: int = 2, name: str = "pbmsim-log"):
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        #: (what, exception) of the first call that failed, or None.
        self.failure: tuple[str, BaseException] | None = None
        self._discard = False
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def submit(self, what: str, fn: Callable[..., Any], *args: Any) -> None:
        """Run ``fn(*args)`` after everything submitted before; ``what`` names it in ``failure``.
        Blocks while ``depth`` calls are waiting."""
        self._put((what, fn, args))

    def wait(self) -> None:
        """Return when every call submitted so far has run (or been skipped)."""
        done = self._queue.all_tasks_done
        with done:
            while self._queue.unfinished_tasks:
                self._check_alive()
                done.wait(_POLL)  # a timeout, so a lost wake-up (Ctrl-C inside put) cannot hang

    def poll(self) -> None:
        """Nothing to take in: a failure is in ``failure`` as soon as it happens (the forked
        worker's ``poll`` reads it from the process)."""

    def flush(self) -> None:
        """Nothing is held: every call is queued when it is submitted."""

    def stop(self, *, discard: bool = False) -> None:
        """End the thread after the calls already submitted (skipping them with ``discard``)."""
        self._discard = self._discard or discard
        if self._thread.is_alive():
            self._put(_STOP)
            self._thread.join()

    def _put(self, item) -> None:
        while True:
            self._check_alive()
            try:
                self._queue.put(item, timeout=_POLL)
                return
            except queue.Full:
                continue

    def _check_alive(self) -> None:
        if not self._thread.is_alive():
            raise RuntimeError("the log's writing thread has ended unexpectedly")

    def _loop(self) -> None:
        while True:
            item = self._queue.get()
            try:
                if item is _STOP:
                    return
                what, fn, args = item
                if self.failure is None and not self._discard:
                    try:
                        fn(*args)
                    except BaseException as exc:  # kept for the simulating thread, which reports it
                        self.failure = (what, exc)
            finally:
                self._queue.task_done()
