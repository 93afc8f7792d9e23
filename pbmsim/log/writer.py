"""Writes one simulation run to an MCAP log, the layout that :mod:`pbmsim.log.reader` reads
(:mod:`pbmsim.log.layout` names its parts).

Layout (profile ``pbmsim``):
- metadata ``pbmsim.run`` and the scene file as an attachment (``application/yaml``), both
  written and flushed before any message, so that they survive a crash;
- ``/pbmsim/state``: one CDR ``pbmsim/msg/State`` message per output frame (see
  :mod:`pbmsim.log.cdr`), bit-exact positions [m] and velocities [m/s];
- ``/pbmsim/diagnostics``: one JSON ``pbmsim.Diagnostics`` message per frame;
- ``/pbmsim/events``: JSON ``pbmsim.Event`` messages, the timeline as it happened;
- metadata ``pbmsim.run_end`` when the run ends.
Every message has ``log_time = publish_time = round(t * 1e9)``: simulated time in integer
nanoseconds, never wall-clock time, and ``sequence`` counts the messages of its channel from 0.
"""

from __future__ import annotations

import errno
import os
import time
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any, BinaryIO, Callable, Iterable, Iterator

import numpy as np

from pbmsim import destination
from pbmsim.errors import LogError, Position
from pbmsim.interrupts import critical
from pbmsim.log.cdr import state_parts
from pbmsim.log.mcap_file import COMPRESSIONS, McapFile
from pbmsim.log.layout import (
    DIAGNOSTICS_TOPIC, EVENTS_TOPIC, RUN_END_METADATA, STATE_TOPIC, check_uint, encode, str_dict, time_ns,
    with_time, write_header)

#: No room for the log: a full disk, a quota, or a file-size limit (ulimit -f, a filesystem's
#: largest file). The partial log ends in a torn write, so it is removed (which frees the room).
_DISK_FULL = {errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC), errno.EFBIG}



def partial_path(path: Path) -> Path:
    """Where a log is written until it is finished: ``<path>.partial``."""
    return path.with_name(path.name + ".partial")


def open_exclusive(path: Path) -> BinaryIO:
    """Create ``path`` for writing, failing if it exists."""
    return open(path, "xb")


class LogWriter:
    """Writes to ``<final>.partial`` and renames it to ``final`` on finish, so a finished log is
    never half-written: :meth:`start` once, the ``write_*`` methods, then :meth:`finish` (or
    :meth:`abort`). As a context manager, leaving the block without :meth:`finish` keeps what was
    written as a partial log (as a crash would), or removes it if no message was written.

    Every ``flush_seconds`` of wall time the open chunk is closed and handed to the OS, so a killed
    run loses at most that much; wall time decides only *when* chunks end, never what is in them,
    so identical calls give identical files with ``flush_seconds=math.inf`` (chunks end by size
    only) or ``0`` (one chunk per message, each handed to the OS before the call returns).

    With ``force`` a stale ``.partial`` is removed at once, but an existing log is replaced only by
    the rename of :meth:`finish`, and only a regular file (the rules: :mod:`pbmsim.destination`;
    ``inputs``: (path, "the scene file") pairs never to overwrite). The ``.partial`` is locked
    (``flock``) for the writer's life, so a second run on the same log is refused meanwhile.
    ``open_file`` creates the partial file (``open_exclusive``; tests give one whose disk fills).
    """

    def __init__(self, path: Path, *, force: bool = False, chunk_size: int = 1 << 20, flush_seconds: float = 2.0,
                 compression: str = "lz4", inputs: Iterable[tuple[Path, str]] = (),
                 open_file: Callable[[Path], BinaryIO] = open_exclusive):
        if compression not in COMPRESSIONS:
            raise ValueError(f"unknown compression {compression!r}; choose one of {', '.join(COMPRESSIONS)}")
        self.path = Path(path)
        self._force = force
        self._flush_seconds = flush_seconds
        destination.check_target(self.path, force=force, refuse=lambda p, m: self._error(m), what="log",
                                 example="run.mcap", inputs=inputs, exists="the log already exists")
        self.partial = partial_path(self.path)  # after the checks: "." or "/" has no file name
        self._file = destination.create_partial(self.partial, force=force, create=open_file,
                                                refuse=lambda m: self._error(m))
        # LZ4 by default, not zstd: it costs a fraction of zstd's time for most of its size saving.
        self._mcap = McapFile(self._file, chunk_size=chunk_size, compression=compression)
        self._state = "open"  # -> started -> finished | aborted | failed | left
        self._channels: dict[str, int] = {}  # topic -> channel id
        self._sequence: dict[str, int] = {}  # topic -> the next message's sequence number
        self._messages = 0
        self._last_flush = time.monotonic()

    def start(self, *, run: dict[str, str], scene_name: str, scene_bytes: bytes) -> None:
        """Write the header, ``pbmsim.run`` metadata and the scene attachment, and flush them."""
        self._require("open", "start")
        run = str_dict("run", run)
        with self._io("starting the log"), critical():
            self._channels = write_header(self._mcap, run, scene_name, bytes(scene_bytes))
            self._flush()
        self._sequence = dict.fromkeys(self._channels, 0)
        self._state = "started"

    def add_json_channel(self, topic: str, schema_name: str, schema: bytes) -> None:
        """Register one more JSON channel (e.g. a Foxglove visualization) on a started log;
        ``schema`` is its JSON Schema as bytes (schema encoding ``jsonschema``)."""
        self._require("started", "add a channel to")
        if topic in self._channels:
            raise ValueError(f"the channel {topic!r} is already registered")
        with self._io(f"registering {topic}"), critical():
            registered = self._mcap.register_schema(schema_name, "jsonschema", bytes(schema))
            self._channels[topic] = self._mcap.register_channel(topic, "json", registered)
        self._sequence[topic] = 0

    def write_json(self, topic: str, t: float, data: bytes) -> None:
        """Write an already encoded JSON message on a channel of ``add_json_channel`` at ``t`` [s]."""
        if topic not in self._channels:
            raise ValueError(f"no channel {topic!r}; register it with add_json_channel first")
        self._add(topic, t, bytes(data))

    def write_state(self, t: float, step: int, layout: int, x: np.ndarray, v: np.ndarray) -> None:
        """Write one frame at simulated time ``t`` [s]: positions ``x`` [m] and velocities ``v``
        [m/s], float64 arrays of the same shape (n, d), stored flat row-major and bit-exact."""
        x, v = np.asarray(x, dtype=np.float64), np.asarray(v, dtype=np.float64)
        if x.shape != v.shape:
            raise ValueError(f"positions {x.shape} and velocities {v.shape} must have the same shape")
        check_uint("step", step, 64)
        check_uint("layout", layout, 32)
        self._add(STATE_TOPIC, t, b"".join(state_parts(t, step, layout, x, v)))

    def write_diagnostics(self, t: float, values: dict[str, Any]) -> None:
        """Write the diagnostics of the frame at ``t`` [s]: numbers, lists or nested dicts (numpy
        scalars and arrays are fine); NaN and inf become null, since JSON cannot hold them."""
        self._add(DIAGNOSTICS_TOPIC, t, encode(with_time(t, values, "diagnostics")))

    def write_event(self, t: float, event: dict[str, Any]) -> None:
        """Write an event at ``t`` [s]; ``event`` needs a string ``kind``; ``t`` is added to it."""
        if not isinstance(event.get("kind"), str) or not event["kind"]:
            raise ValueError(f"an event needs a non-empty string 'kind', got {event!r}")
        self._add(EVENTS_TOPIC, t, encode(with_time(t, event, "event")))

    def finish(self, run_end: dict[str, str]) -> Path:
        """Write ``pbmsim.run_end`` and the summary, fsync, rename the partial file to the final
        path and return it. If the final path appeared meanwhile (and not ``force``) raise
        :class:`LogError` and keep the complete log at the partial path."""
        self._require("started", "finish")
        run_end = str_dict("run_end", run_end)
        with self._io("finishing the log"):
            with critical():  # the open chunk first, so that a run_end on disk means every frame is there
                self._mcap.flush()
                self._mcap.add_metadata(RUN_END_METADATA, run_end)
                self._mcap.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        self._state = "failed"  # until the rename has worked; abort() must not delete a whole log
        try:
            # Still holding the lock: the file is open.
            destination.publish(self.partial, self.path, ours=self._ours, force=self._force, error=self._error)
        finally:
            self._file.close()
        self._state = "finished"
        return self.path

    def abort(self) -> None:
        """Close and delete the partial file. Does nothing once the log was finished (even if the
        rename failed: a complete log is never deleted)."""
        if self._state in ("open", "started", "left"):
            self._remove_partial()
            self._state = "aborted"

    def __enter__(self) -> "LogWriter":
        return self

    def __exit__(self, *exc_info: object) -> None:
        if self._state not in ("open", "started"):  # finished, aborted, failed: nothing to do
            return
        if self._messages == 0:
            self.abort()
            return
        # Keep the frames: close the open chunk so the partial log reads like a killed run's.
        with suppress(OSError), critical():
            self._mcap.flush()
        self._close_quietly()
        self._state = "left"

    # -- internals ------------------------------------------------------------------------------

    def _error(self, message: str) -> LogError:
        return LogError.at(Position(str(self.path)), message)

    def _ours(self) -> bool:
        """Whether the partial file is still the one this writer holds open and locked."""
        return not self._file.closed and destination.is_ours(self.partial, self._file.fileno())

    def _remove_partial(self) -> None:
        """Remove the partial file while it is still locked and ours (never another run's), then
        close it."""
        if self._ours():
            with suppress(OSError):
                self.partial.unlink()
        self._close_quietly()

    def _require(self, state: str, action: str) -> None:
        if self._state != state:
            raise RuntimeError(f"LogWriter.{action}() called when the writer is {self._state}")

    @contextmanager
    def _io(self, doing: str) -> Iterator[None]:
        """Turn an OSError into a LogError (see :meth:`_failed`)."""
        try:
            yield
        except OSError as exc:
            raise self._failed(exc, doing) from exc

    def _failed(self, exc: OSError, doing: str) -> LogError:
        """The LogError for an OSError while ``doing``; the writer fails, and on a full disk the
        partial file is removed too."""
        self._state = "failed"
        reason = exc.strerror or str(exc)
        if exc.errno in _DISK_FULL:
            self._remove_partial()
            return self._error(f"disk full or file too large while {doing} ({reason}); the partial log was "
                               "removed; free some space or choose another place (-o), then run again")
        self._close_quietly()
        return self._error(f"cannot write the log while {doing} ({reason}); what was written so far is in "
                           f"{self.partial}; fix the cause and run again")

    def _add(self, topic: str, t: float, data: bytes) -> None:
        """Write one message, and end the open chunk if ``flush_seconds`` have passed."""
        if self._state != "started":
            self._require("started", "write")
        ns = time_ns(t)
        # One message, and the chunk it may end, whole: a stop waits for the section to end.
        try:
            with critical():
                self._mcap.add_message(self._channels[topic], ns, data, ns, self._sequence[topic])
                if time.monotonic() - self._last_flush >= self._flush_seconds:
                    self._flush()
        except OSError as exc:
            raise self._failed(exc, f"writing {topic}") from exc
        # MCAP sequence numbers are uint32: wrap rather than fail after 4 billion messages.
        self._sequence[topic] = (self._sequence[topic] + 1) % (1 << 32)
        self._messages += 1

    def _flush(self) -> None:
        self._mcap.flush()  # ends the open chunk and hands everything to the OS
        self._last_flush = time.monotonic()

    def _close_quietly(self) -> None:
        # After ENOSPC the buffered writer may fail again while closing: that is already reported.
        with suppress(OSError):
            self._file.close()
