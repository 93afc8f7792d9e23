"""Writes one simulation run to an MCAP log, the layout that :mod:`pbmsim.log.reader` reads.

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
from typing import Any, BinaryIO, Iterable, Iterator

import numpy as np
from mcap.writer import CompressionType, Writer

from pbmsim.errors import LogError, Position
from pbmsim.interrupts import critical
from pbmsim.log import destination, forked
from pbmsim.log.cdr import state_parts
from pbmsim.log.writer_support import (
    DIAGNOSTICS_TOPIC, EVENTS_TOPIC, RUN_END_METADATA, STATE_TOPIC,
    check_uint, encode, publish, str_dict, time_ns, with_time, write_header)

#: No room for the log: a full disk, a quota, or a file-size limit (ulimit -f, a filesystem's
#: largest file). The partial log ends in a torn write, so it is removed (which frees the room).
_DISK_FULL = {errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC), errno.EFBIG}


def partial_path(path: Path) -> Path:
    """Where a log is written until it is finished: ``<path>.partial``."""
    return path.with_name(path.name + ".partial")


def _open_exclusive(path: Path) -> BinaryIO:
    """Create ``path``, failing if it exists (tests replace this to simulate a full disk)."""
    return open(path, "xb")


#: Chunk compressions by name: ``lz4`` (the default), ``zstd``, ``none``.
COMPRESSIONS = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD, "none": CompressionType.NONE}

#: State frames from this size [bytes] on are written by a forked process where
#: :mod:`pbmsim.log.forked` is available: a 100×100 cloth's frame is 480 kB, a 32×32 cloth's 49 kB.
PROCESS_FRAME_BYTES = 1 << 18
#: A writing process syncs the log to disk between calls once this much [bytes] is unsynced, so
#: that finish() has only the last few MB left to fsync.
SYNC_BYTES = 1 << 22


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
    the rename of :meth:`finish`, and only a regular file (the rules: :mod:`pbmsim.log.destination`;
    ``inputs``: (path, "the scene file") pairs never to overwrite). The ``.partial`` is locked
    (``flock``) for the writer's life, so a second run on the same log is refused meanwhile.

    A first state frame of ``PROCESS_FRAME_BYTES`` or more (unless ``flush_seconds=0``) hands the
    mcap writer and the file to a forked process (:mod:`pbmsim.log.forked`) that writes it and every
    later message in order, with the same bytes, while the simulation goes on; smaller frames are
    written here. A write that fails there is reported by the next ``write_*``, ``finish`` or
    ``add_json_channel`` call with the same message and clean-up; the process outlives a killed run
    and closes the log with every message it was sent.
    """

    def __init__(self, path: Path, *, force: bool = False, chunk_size: int = 1 << 20, flush_seconds: float = 2.0,
                 compression: str = "lz4", inputs: Iterable[tuple[Path, str]] = ()):
        self.path = Path(path)
        self._force = force
        self._flush_seconds = flush_seconds
        self._pid = os.getpid()  # a forked writing process has another: it closes its copy of the file
        destination.check_target(self.path, force=force, refuse=lambda p, m: self._error(m), what="log",
                                 example="run.mcap", inputs=inputs, exists="the log already exists")
        self.partial = partial_path(self.path)  # after the checks: "." or "/" has no file name
        self._file = destination.create_partial(self.partial, force=force, create=_open_exclusive,
                                                refuse=lambda m: self._error(m))
        # Data-section CRCs let the reader detect a flipped byte anywhere, not only inside chunks.
        # LZ4 by default, not zstd: it costs a fraction of zstd's time for most of its size saving.
        self._mcap = Writer(self._file, chunk_size=chunk_size, compression=COMPRESSIONS[compression],
                            enable_data_crcs=True)
        self._state = "open"  # -> started -> finished | aborted | failed | left
        self._channels: dict[str, int] = {}  # topic -> channel id
        self._sequence: dict[str, int] = {}  # topic -> the next message's sequence number
        self._messages = 0
        self._last_flush = time.monotonic()
        self._synced = 0  # bytes of the file known to be on disk (see _sync_written)
        # The process that owns the mcap writer and the file from a large first frame on (None before,
        # after and without one): this process's copies of them are not touched again.
        self._worker: forked.ForkedWorker | None = None
        self._hand_over = False  # whether the first state frame may still start the process
        self._batching = 0  # depth of batch() blocks

    def start(self, *, run: dict[str, str], scene_name: str, scene_bytes: bytes) -> None:
        """Write the header, ``pbmsim.run`` metadata and the scene attachment, and flush them."""
        self._require("open", "start")
        run = str_dict("run", run)
        with self._io("starting the log"):
            self._channels = write_header(self._mcap, run, scene_name, bytes(scene_bytes))
            self._flush()
        self._sequence = dict.fromkeys(self._channels, 0)
        self._state = "started"
        self._hand_over = self._flush_seconds > 0 and forked.AVAILABLE

    def add_json_channel(self, topic: str, schema_name: str, schema: bytes) -> None:
        """Register one more JSON channel (e.g. a Foxglove visualization) on a started log;
        ``schema`` is its JSON Schema as bytes (schema encoding ``jsonschema``)."""
        self._require("started", "add a channel to")
        if topic in self._channels:
            raise ValueError(f"the channel {topic!r} is already registered")
        self._channels[topic] = self._on_owner(f"registering {topic}", "_register_json", topic, schema_name,
                                               bytes(schema))
        self._sequence[topic] = 0

    def write_json(self, topic: str, t: float, data: bytes) -> None:
        """Write an already encoded JSON message on a channel of ``add_json_channel`` at ``t`` [s]."""
        if topic not in self._channels:
            raise ValueError(f"no channel {topic!r}; register it with add_json_channel first")
        self._add(topic, t, [data if isinstance(data, bytes) else bytes(data)])  # written later: a copy

    @contextmanager
    def batch(self) -> Iterator[None]:
        """Messages written inside the block (e.g. one frame's state, diagnostics and viz) reach a
        writing process together at its end: one wake-up of the process instead of one per
        message. The same bytes either way; without a process it changes nothing."""
        self._batching += 1
        try:
            yield
        finally:
            self._batching -= 1
        # Not on an exception: what is held goes first with the next message, or with finish().
        if not self._batching and self._worker is not None:
            with self._io("writing the log"):
                self._worker.flush()

    def write_state(self, t: float, step: int, layout: int, x: np.ndarray, v: np.ndarray) -> None:
        """Write one frame at simulated time ``t`` [s]: positions ``x`` [m] and velocities ``v``
        [m/s], float64 arrays of the same shape (n, d), stored flat row-major and bit-exact."""
        x, v = np.asarray(x, dtype=np.float64), np.asarray(v, dtype=np.float64)
        if x.shape != v.shape:
            raise ValueError(f"positions {x.shape} and velocities {v.shape} must have the same shape")
        check_uint("step", step, 64)
        check_uint("layout", layout, 32)
        self._add(STATE_TOPIC, t, state_parts(t, step, layout, x, v))

    def write_diagnostics(self, t: float, values: dict[str, Any]) -> None:
        """Write the diagnostics of the frame at ``t`` [s]: numbers, lists or nested dicts (numpy
        scalars and arrays are fine); NaN and inf become null, since JSON cannot hold them."""
        self._add(DIAGNOSTICS_TOPIC, t, [encode(with_time(t, values, "diagnostics"))])

    def write_event(self, t: float, event: dict[str, Any]) -> None:
        """Write an event at ``t`` [s]; ``event`` needs a string ``kind``; ``t`` is added to it."""
        if not isinstance(event.get("kind"), str) or not event["kind"]:
            raise ValueError(f"an event needs a non-empty string 'kind', got {event!r}")
        self._add(EVENTS_TOPIC, t, [encode(with_time(t, event, "event"))])

    def finish(self, run_end: dict[str, str]) -> Path:
        """Write ``pbmsim.run_end`` and the summary, fsync, rename the partial file to the final
        path and return it. If the final path appeared meanwhile (and not ``force``) raise
        :class:`LogError` and keep the complete log at the partial path."""
        self._require("started", "finish")
        run_end = str_dict("run_end", run_end)
        self._on_owner("finishing the log", "_finish_file", run_end)
        self._stop_worker()
        self._state = "failed"  # until the rename has worked; abort() must not delete a whole log
        try:
            # Still holding the lock: this process's copy of the file is open.
            publish(self.partial, self.path, ours=self._ours, force=self._force, error=self._error)
        finally:
            self._file.close()  # (when a process wrote the log, this copy holds no bytes)
        self._state = "finished"
        return self.path

    def abort(self) -> None:
        """Close and delete the partial file. Does nothing once the log was finished (even if the
        rename failed: a complete log is never deleted)."""
        self._stop_worker(discard=True)
        if self._state in ("open", "started", "left"):
            self._remove_partial()
            self._state = "aborted"

    def __enter__(self) -> "LogWriter":
        return self

    def __exit__(self, *exc_info: object) -> None:
        if self._state not in ("open", "started"):  # finished, aborted, failed: no process left
            return
        try:
            if exc_info[0] is None:
                self._drain()  # leaving normally: a failed write in the process is reported here
            else:
                with suppress(Exception):  # already failing: clean up, do not mask that error
                    self._drain()
        except BaseException:
            self._stop_worker(discard=True)
            raise
        if self._state not in ("open", "started"):
            return
        if self._messages == 0:
            self.abort()
            return
        # Keep the frames: close the open chunk so the partial log reads like a killed run's.
        with suppress(OSError, LogError):
            self._on_owner("leaving the log", "_leave_file")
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
        self._stop_worker(discard=True)
        if self._ours():
            with suppress(OSError):
                self.partial.unlink()
        self._close_quietly()

    def _require(self, state: str, action: str) -> None:
        if self._state != state:
            raise RuntimeError(f"LogWriter.{action}() called when the writer is {self._state}")

    @contextmanager
    def _io(self, doing: str) -> Iterator[None]:
        """Turn an OSError into a LogError; on a full disk remove the partial file too."""
        try:
            yield
        except forked.WorkerGone:
            self._state = "failed"
            self._close_quietly()
            raise self._error(f"the process writing the log ended unexpectedly while {doing} (killed?); what was "
                              f"written so far is in {self.partial}; run again") from None
        except OSError as exc:
            self._state = "failed"
            reason = exc.strerror or str(exc)
            if exc.errno in _DISK_FULL:
                self._remove_partial()
                raise self._error(f"disk full or file too large while {doing} ({reason}); the partial log was "
                                  "removed; free some space or choose another place (-o), then run again") from exc
            self._close_quietly()
            raise self._error(f"cannot write the log while {doing} ({reason}); what was written so far is in "
                              f"{self.partial}; fix the cause and run again") from exc

    def _add(self, topic: str, t: float, parts: list) -> None:
        """Write one message; ``parts``: its bytes as buffers, one after another (not copied
        before this call returns, so they may be views of arrays that change later)."""
        self._require("started", "write")
        ns = time_ns(t)
        doing = f"writing {topic}"
        channel, sequence = self._channels[topic], self._sequence[topic]
        if self._hand_over and topic == STATE_TOPIC:
            self._hand_over = False
            size = sum(memoryview(p).nbytes for p in parts)
            if size >= PROCESS_FRAME_BYTES:
                self._fork_worker(max(forked.RING_MIN, 2 * size))
        if self._worker is None:
            with self._io(doing):
                self._write_message(channel, ns, sequence, _joined(parts))
        else:
            self._report_failure(doing)  # a frame that failed to write stops the run here
            with self._io(doing):
                self._worker.submit(doing, "_write_message", channel, ns, sequence, payload=parts,
                                    hold=self._batching > 0)
        # MCAP sequence numbers are uint32: wrap rather than fail after 4 billion messages.
        self._sequence[topic] = (self._sequence[topic] + 1) % (1 << 32)
        self._messages += 1

    def _fork_worker(self, ring: int) -> None:
        """Hand the mcap writer and the file to a forked process with a ring of ``ring`` bytes
        (two frames: the child reads one while the next is placed); without a process to be had
        the writes stay here, with the same bytes."""
        with self._io("handing the log to its writing process"):
            self._file.flush()  # nothing buffered here may be written twice, here and there
        try:
            self._worker = forked.ForkedWorker(self, on_eof="_leave_file", on_idle="_sync_written", ring_bytes=ring)
        except OSError:
            return
        self._mcap = None  # the process's copy is the live one from now on

    def _on_owner(self, doing: str, name: str, *args: Any) -> Any:
        """``self.<name>(*args)`` where the mcap writer lives, after the writes sent before."""
        if self._worker is None:
            with self._io(doing):
                return getattr(self, name)(*args)
        with self._io(doing):
            result = self._worker.call(doing, name, *args)
        self._report_failure()  # the call was skipped after an earlier failure
        return result

    def _write_message(self, channel: int, ns: int, sequence: int, data: bytes | bytearray | memoryview) -> None:
        # Where the mcap writer lives (the process or here): one message, and the chunk it may end, whole.
        with critical():
            self._mcap.add_message(channel, ns, data, ns, sequence)
            if time.monotonic() - self._last_flush >= self._flush_seconds:
                self._flush()

    def _register_json(self, topic: str, schema_name: str, schema: bytes) -> int:
        registered = self._mcap.register_schema(schema_name, "jsonschema", schema)
        return self._mcap.register_channel(topic, "json", registered)

    def _finish_file(self, run_end: dict[str, str]) -> None:
        # Close the open chunk first, so that a run_end on disk means every frame is there.
        with critical():
            self._mcap.flush()
            self._mcap.add_metadata(RUN_END_METADATA, run_end)
            self._mcap.finish()
        self._file.flush()
        os.fsync(self._file.fileno())
        if os.getpid() != self._pid:  # a writing process; here the file stays open, locked, until renamed
            self._file.close()

    def _sync_written(self) -> None:
        """In a writing process, between calls: fdatasync the file once ``SYNC_BYTES`` more have
        been written since the last time, so that the fsync of :meth:`_finish_file` has little
        left to do. The bytes are those they would be anyway."""
        if self._file.closed or self._file.tell() - self._synced < SYNC_BYTES:
            return
        self._file.flush()
        os.fdatasync(self._file.fileno())
        self._synced = self._file.tell()

    def _leave_file(self) -> None:
        """Close the open chunk and the file, keeping every message written so far."""
        if self._file.closed:
            return
        try:
            self._mcap.flush()
        finally:
            self._file.close()

    def _drain(self) -> None:
        """Wait for the process's writes; report one that failed as if it had failed here."""
        if self._worker is not None:
            with self._io("waiting for the log's writes"):
                self._worker.wait()
            self._report_failure()

    def _report_failure(self, checking: str = "writing the log") -> None:
        """Raise the first failure of a write in the process, if any, as it would be raised here."""
        worker = self._worker
        if worker is None:
            return
        with self._io(checking):  # the process may have died
            worker.poll()
        if worker.failure is None:
            return
        doing, exc = worker.failure
        if isinstance(exc, OSError):
            with self._io(doing):  # the same message and clean-up as a write on this thread
                raise exc
        # Anything else (a bug, MemoryError) is raised once, as here, and the process goes on
        # with the next call, so finish(), abort() or leaving a with-block still work.
        worker.resume()
        raise exc

    def _stop_worker(self, *, discard: bool = False) -> None:
        if self._worker is not None:
            self._worker.stop(discard=discard)
            self._worker = None  # only once it has stopped: an interrupted stop is retried

    def _flush(self) -> None:
        with critical():  # ends the open chunk and hands everything to the OS
            self._mcap.flush()
        self._last_flush = time.monotonic()

    def _close_quietly(self) -> None:
        # After ENOSPC the buffered writer may fail again while closing: that is already reported.
        self._stop_worker(discard=True)
        with suppress(OSError):
            self._file.close()


def _joined(parts: list) -> bytes:
    """One message's bytes from its parts: the one copy of its arrays this process makes."""
    return parts[0] if len(parts) == 1 else b"".join(parts)
