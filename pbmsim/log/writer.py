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
import json
import math
import os
import time
from contextlib import contextmanager, suppress
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, BinaryIO, Iterable, Iterator

import numpy as np
from mcap.writer import CompressionType, Writer

from pbmsim.errors import LogError, Position
from pbmsim.log import destination, forked
from pbmsim.log.background import OrderedWorker
from pbmsim.log.cdr import STATE_SCHEMA, STATE_SCHEMA_NAME, state_parts

PROFILE = "pbmsim"
RUN_METADATA = "pbmsim.run"
RUN_END_METADATA = "pbmsim.run_end"
SCENE_MEDIA_TYPE = "application/yaml"
STATE_TOPIC = "/pbmsim/state"
DIAGNOSTICS_TOPIC = "/pbmsim/diagnostics"
EVENTS_TOPIC = "/pbmsim/events"
DIAGNOSTICS_SCHEMA_NAME = "pbmsim.Diagnostics"
EVENT_SCHEMA_NAME = "pbmsim.Event"

_TIME = {"type": "number", "description": "simulated time [s]"}
DIAGNOSTICS_SCHEMA = {
    "title": DIAGNOSTICS_SCHEMA_NAME,
    "description": "Diagnostics of one state frame (energies, momentum, solver statistics); "
    "non-finite numbers are written as null.",
    "type": "object",
    "properties": {"t": _TIME},
    "additionalProperties": True,
}
EVENT_SCHEMA = {
    "title": EVENT_SCHEMA_NAME,
    "description": "Something that happened during the run (a collision, a created particle, ...).",
    "type": "object",
    "properties": {"t": _TIME, "kind": {"type": "string"}},
    "required": ["t", "kind"],
    "additionalProperties": True,
}

#: No room for the log: a full disk, a quota, or a file-size limit (ulimit -f, a filesystem's
#: largest file). The partial log ends in a torn write, so it is removed (which frees the room).
_DISK_FULL = {errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC), errno.EFBIG}


def partial_path(path: Path) -> Path:
    """Where a log is written until it is finished: ``<path>.partial``."""
    return path.with_name(path.name + ".partial")


def _open_exclusive(path: Path) -> BinaryIO:
    """Create ``path``, failing if it exists (tests replace this to simulate a full disk)."""
    return open(path, "xb")


def _pbmsim_version() -> str:
    try:
        return version("pbmsim")
    except PackageNotFoundError:
        return "0+unknown"


#: Chunk compressions by name: ``lz4`` (the default), ``zstd``, ``none``.
COMPRESSIONS = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD, "none": CompressionType.NONE}

#: Who writes the messages after the first state frame: ``auto`` (a process for frames of
#: ``PROCESS_FRAME_BYTES`` or more where :mod:`pbmsim.log.forked` is available, else a thread),
#: ``process``, ``thread``, or ``calling`` (the calling thread, every message handed to the OS
#: before the call returns).
WRITES = ("auto", "process", "thread", "calling")
#: State frames from this size [bytes] on are written by a process with ``writes="auto"``: a
#: 100×100 cloth's frame is 480 kB, a 32×32 cloth's 49 kB (docs/performance.md, *Logging*).
PROCESS_FRAME_BYTES = 1 << 18
#: A writing process syncs the log to disk between calls once this much [bytes] is unsynced, so
#: that finish() waits for the fsync of the last few MB only (a 15 MB log's whole fsync took
#: 6–7 ms of a 1 s run's finish on this project's test machine).
SYNC_BYTES = 1 << 22


class LogWriter:
    """Writes to ``<final>.partial`` and renames to ``final`` on finish, so a finished log is never
    half-written.

    Call :meth:`start` once, then the ``write_*`` methods, then :meth:`finish` (or :meth:`abort`).
    Every ``flush_seconds`` of wall time the open chunk is closed and handed to the OS, so a killed
    process loses at most that much; wall time decides only *when* chunks end, never what is in
    them. Files are byte-identical for identical calls as long as the flushes fall at the same
    calls: always with ``flush_seconds=math.inf`` (chunks end by size only) or ``0`` (one chunk per
    message). Used as a context manager, leaving the block without :meth:`finish` keeps what was
    written as a partial log (as a crash would), or removes it if no message was written.

    With ``force``, a stale ``.partial`` is removed at once, but an existing log at ``path`` is
    replaced only when :meth:`finish` renames the new one over it, and only a regular file
    (:mod:`pbmsim.log.destination` has the rules; ``inputs``: (path, "the scene file") pairs the
    log must not overwrite). The ``.partial`` is locked (``flock``) for the writer's life, so a
    second run on the same log is refused while this one writes.

    From the first state frame on, the messages are chunked, compressed and written elsewhere
    (``writes``, see :data:`WRITES`): by a forked process for large frames
    (:mod:`pbmsim.log.forked`), else by one background thread (:mod:`pbmsim.log.background`),
    in order, so the bytes are the same as on the calling thread. :meth:`prepare` forks the
    process earlier, before :meth:`start`, and it then writes the header too. A write that fails there is
    reported by the next ``write_*``, :meth:`finish` or ``add_json_channel`` call, with the same
    message and clean-up. A killed run then also loses the few messages still queued for the
    thread (at most three), or, with a process, the message being sent when it died (the process
    keeps the rest); ``flush_seconds=0`` writes on the calling thread, every message handed to
    the OS before the call returns.
    """

    def __init__(
        self,
        path: Path,
        *,
        force: bool = False,
        chunk_size: int = 1 << 20,
        flush_seconds: float = 2.0,
        compression: str = "lz4",
        writes: str = "auto",
        inputs: Iterable[tuple[Path, str]] = (),
    ):
        if writes not in WRITES:
            raise ValueError(f"writes must be one of {', '.join(WRITES)}, not {writes!r}")
        self.path = Path(path)
        self._force = force
        self._flush_seconds = flush_seconds
        self._pid = os.getpid()  # a forked writing process has another: it closes its copy of the file
        destination.check_target(self.path, force=force, refuse=lambda p, m: self._error(m), what="log",
                                 example="run.mcap", inputs=inputs, exists="the log already exists")
        self.partial = partial_path(self.path)  # after the checks: "." or "/" has no file name
        self._file = self._create_partial()
        # Data-section CRCs let the reader detect a flipped byte anywhere, not only inside chunks.
        # LZ4 by default, not zstd: it costs a fraction of zstd's time for most of its size saving
        # (the logging table of benchmarks/performance.py compares all three).
        self._mcap = Writer(
            self._file, chunk_size=chunk_size, compression=COMPRESSIONS[compression], enable_data_crcs=True
        )
        self._state = "open"  # -> started -> finished | aborted | failed | left
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._messages = 0
        self._last_flush = time.monotonic()
        self._synced = 0  # bytes of the file known to be on disk (see _sync_written)
        # flush_seconds = 0 asks for every message to reach the OS before the call returns.
        self._writes = writes if flush_seconds > 0 else "calling"
        #: The thread or process that writes messages from the first state frame on (None
        #: before, after, and without one). A process owns the mcap writer and the file: this
        #: process's copies of them are not touched again.
        self._worker: OrderedWorker | forked.ForkedWorker | None = None
        self._hand_over = False  # whether the first state frame still has to start the worker
        self._batching = 0  # depth of batch() blocks

    # -- public API -----------------------------------------------------------------------------

    def prepare(self, frame_bytes: int) -> None:
        """Start the writing process now, if frames of about ``frame_bytes`` [bytes] will go to
        one (``writes`` "process", or "auto" and frames of ``PROCESS_FRAME_BYTES`` or more), so
        that it is forked while this process is still small: call it before allocating a large
        scene. Forked at the first frame instead, as without this call, the child shares every
        page the simulation then writes, and each costs a copy-on-write fault (about 3 µs on
        this project's test machine; forked here instead, a 100×100 cloth run took about 1,250
        fewer faults, and one at 316×316 about 8,000), besides the fork's copy of the page
        tables. Otherwise it does nothing, and the first frame decides.
        The same bytes either way. Call before :meth:`start`; :meth:`abort` ends the process."""
        self._require("open", "prepare")
        if self._worker is None and self._writes != "calling" and self._process_for(frame_bytes):
            self._fork_worker(max(forked.RING_MIN, 2 * frame_bytes))

    def start(self, *, run: dict[str, str], scene_name: str, scene_bytes: bytes) -> None:
        """Write the header, ``pbmsim.run`` metadata and the scene attachment, and flush them."""
        self._require("open", "start")
        run = _str_dict("run", run)
        args = (run, scene_name, bytes(scene_bytes))
        if isinstance(self._worker, forked.ForkedWorker):  # prepared: the process owns the file
            self._channels = self._on_owner("starting the log", "_start_file", *args)
        else:
            with self._io("starting the log"):
                self._channels = self._start_file(*args)
        self._sequence = dict.fromkeys(self._channels, 0)
        self._state = "started"
        self._hand_over = self._writes != "calling" and self._worker is None

    def _start_file(self, run: dict[str, str], scene_name: str, scene_bytes: bytes) -> dict[str, int]:
        """Where the mcap writer lives: the header, metadata, attachment, schemas and channels;
        returns the channels' ids by topic."""
        m = self._mcap
        m.start(profile=PROFILE, library=f"pbmsim {_pbmsim_version()}")
        m.add_metadata(RUN_METADATA, run)
        # Times 0: the bytes must not depend on when the scene file was made or read.
        m.add_attachment(0, 0, scene_name, SCENE_MEDIA_TYPE, scene_bytes)
        state = m.register_schema(STATE_SCHEMA_NAME, "ros2msg", STATE_SCHEMA.encode())
        diagnostics = m.register_schema(DIAGNOSTICS_SCHEMA_NAME, "jsonschema", _json(DIAGNOSTICS_SCHEMA))
        event = m.register_schema(EVENT_SCHEMA_NAME, "jsonschema", _json(EVENT_SCHEMA))
        channels = {
            topic: m.register_channel(topic, encoding, schema)
            for topic, encoding, schema in (
                (STATE_TOPIC, "cdr", state),
                (DIAGNOSTICS_TOPIC, "json", diagnostics),
                (EVENTS_TOPIC, "json", event),
            )
        }
        self._flush()
        return channels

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
        x = np.asarray(x, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        if x.shape != v.shape:
            raise ValueError(f"positions {x.shape} and velocities {v.shape} must have the same shape")
        _check_uint("step", step, 64)
        _check_uint("layout", layout, 32)
        self._add(STATE_TOPIC, t, state_parts(t, step, layout, x, v))

    def write_diagnostics(self, t: float, values: dict[str, Any]) -> None:
        """Write the diagnostics of the frame at ``t`` [s]: numbers, lists or nested dicts (numpy
        scalars and arrays are fine); NaN and inf become null, since JSON cannot hold them."""
        self._add(DIAGNOSTICS_TOPIC, t, [_json(_with_time(t, values, "diagnostics"))])

    def write_event(self, t: float, event: dict[str, Any]) -> None:
        """Write an event at ``t`` [s]; ``event`` needs a string ``kind``; ``t`` is added to it."""
        if not isinstance(event.get("kind"), str) or not event["kind"]:
            raise ValueError(f"an event needs a non-empty string 'kind', got {event!r}")
        self._add(EVENTS_TOPIC, t, [_json(_with_time(t, event, "event"))])

    def finish(self, run_end: dict[str, str]) -> Path:
        """Write ``pbmsim.run_end`` and the summary, fsync, rename the partial file to the final
        path and return it. If the final path appeared meanwhile (and not ``force``) raise
        :class:`LogError` and keep the complete log at the partial path."""
        self._require("started", "finish")
        run_end = _str_dict("run_end", run_end)
        self._on_owner("finishing the log", "_finish_file", run_end)
        self._stop_worker()
        self._state = "failed"  # until the rename has worked; abort() must not delete a whole log
        try:
            self._publish()  # still holding the lock: this process's copy of the file is open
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
        if self._state not in ("open", "started"):  # finished, aborted, failed: no worker left
            return
        try:
            if exc_info[0] is None:
                self._drain()  # leaving normally: a failed background write is reported here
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

    def _create_partial(self) -> BinaryIO:
        """Create ``<path>.partial``, locked for as long as this process keeps it open (until the
        rename is done) and a forked writing process keeps its copy (``destination.create_partial``)."""
        return destination.create_partial(self.partial, force=self._force, create=_open_exclusive,
                                          refuse=lambda m: self._error(m))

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
            raise self._error(
                f"the process writing the log ended unexpectedly while {doing} (killed?); what was "
                f"written so far is in {self.partial}; run again"
            ) from None
        except OSError as exc:
            self._state = "failed"
            reason = exc.strerror or str(exc)
            if exc.errno in _DISK_FULL:
                self._remove_partial()
                raise self._error(
                    f"disk full or file too large while {doing} ({reason}); the partial log was removed; "
                    "free some space or choose another place (-o), then run again"
                ) from exc
            self._close_quietly()
            raise self._error(
                f"cannot write the log while {doing} ({reason}); what was written so far is in "
                f"{self.partial}; fix the cause and run again"
            ) from exc

    def _add(self, topic: str, t: float, parts: list) -> None:
        """Write one message; ``parts``: its bytes as buffers, one after another (not copied
        before this call returns, so they may be views of arrays that change later)."""
        self._require("started", "write")
        ns = _time_ns(t)
        doing = f"writing {topic}"
        channel, sequence = self._channels[topic], self._sequence[topic]
        if self._hand_over and topic == STATE_TOPIC:
            self._start_worker(sum(memoryview(p).nbytes for p in parts))
        worker = self._worker
        if worker is None:
            with self._io(doing):
                self._write_message(channel, ns, sequence, _joined(parts))
        else:
            self._report_background_failure(doing)  # a frame that failed to write stops the run here
            if isinstance(worker, forked.ForkedWorker):
                with self._io(doing):
                    worker.submit(doing, "_write_message", channel, ns, sequence, payload=parts,
                                  hold=self._batching > 0)
            else:
                worker.submit(doing, self._write_message, channel, ns, sequence, _joined(parts))
        # MCAP sequence numbers are uint32: wrap rather than fail after 4 billion messages.
        self._sequence[topic] = (self._sequence[topic] + 1) % (1 << 32)
        self._messages += 1

    def _start_worker(self, frame_bytes: int) -> None:
        """Hand the writes over to a process or a thread, as ``writes`` says, at the first frame
        (``frame_bytes`` [bytes]: its message's size)."""
        self._hand_over = False
        # Two frames of shared memory: the child reads one while the next is placed. Each page of
        # it costs a page fault on the first lap (2.7 µs each on this project's test machine:
        # 4,700 of them at 316×316 with four frames, paid for by the run).
        if not (self._process_for(frame_bytes) and self._fork_worker(max(forked.RING_MIN, 2 * frame_bytes))):
            self._worker = OrderedWorker()  # also when no process was to be had: the same bytes

    def _process_for(self, frame_bytes: int) -> bool:
        """Whether frames of ``frame_bytes`` go to a writing process (else to the thread)."""
        writes = self._writes
        if writes == "auto":
            writes = "process" if frame_bytes >= PROCESS_FRAME_BYTES else "thread"
        return writes == "process" and forked.AVAILABLE

    def _fork_worker(self, ring: int) -> bool:
        """Hand the mcap writer and the file to a forked process with a ring of ``ring`` bytes;
        False if no process was to be had."""
        with self._io("handing the log to its writing process"):
            self._file.flush()  # nothing buffered here may be written twice, here and there
        try:
            self._worker = forked.ForkedWorker(self, on_eof="_leave_file", on_idle="_sync_written", ring_bytes=ring)
        except OSError:
            return False
        self._mcap = None  # the process's copy is the live one from now on
        return True

    def _on_owner(self, doing: str, name: str, *args: Any) -> Any:
        """``self.<name>(*args)`` where the mcap writer lives, after the writes sent before: in
        the writing process if there is one (which runs calls in order), else here once the
        thread, if any, is idle."""
        worker = self._worker
        if not isinstance(worker, forked.ForkedWorker):
            self._drain()
            with self._io(doing):
                return getattr(self, name)(*args)
        with self._io(doing):
            result = worker.call(doing, name, *args)
        self._report_background_failure()  # the call was skipped after an earlier failure
        return result

    def _write_message(self, channel: int, ns: int, sequence: int, data: bytes | bytearray) -> None:
        """Where the mcap writer lives (a process, a thread or here); ``data`` is not used by
        anyone else."""
        self._mcap.add_message(channel, ns, data, ns, sequence)
        if time.monotonic() - self._last_flush >= self._flush_seconds:
            self._flush()

    def _register_json(self, topic: str, schema_name: str, schema: bytes) -> int:
        registered = self._mcap.register_schema(schema_name, "jsonschema", schema)
        return self._mcap.register_channel(topic, "json", registered)

    def _finish_file(self, run_end: dict[str, str]) -> None:
        # Close the open chunk first, so that a run_end on disk means every frame is there.
        self._mcap.flush()
        self._mcap.add_metadata(RUN_END_METADATA, run_end)
        self._mcap.finish()
        self._file.flush()
        os.fsync(self._file.fileno())
        if os.getpid() != self._pid:  # a writing process; here the file stays open, locked, until renamed
            self._file.close()

    def _sync_written(self) -> None:
        """In a writing process, between calls: fdatasync the file once ``SYNC_BYTES`` more have
        been written since the last time. The bytes are those they would be anyway; the fsync
        of :meth:`_finish_file` then has little left to do."""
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
        """Wait for the background writes; report one that failed as if it had failed here."""
        if self._worker is not None:
            with self._io("waiting for the log's writes"):
                self._worker.wait()
            self._report_background_failure()

    def _report_background_failure(self, checking: str = "writing the log") -> None:
        worker = self._worker
        if worker is None:
            return
        with self._io(checking):  # a process may have died
            worker.poll()
        if worker.failure is None:
            return
        doing, exc = worker.failure
        if isinstance(exc, OSError):
            with self._io(doing):  # the same message and clean-up as a write on this thread
                raise exc
        # Anything else (a bug, MemoryError) is raised once, as on this thread. A process goes
        # on with the next call; without a process the writer goes on without its thread. Either
        # way finish(), abort() or leaving a with-block still work.
        if isinstance(worker, forked.ForkedWorker):
            worker.resume()
        else:
            self._stop_worker(discard=True)
        raise exc

    def _stop_worker(self, *, discard: bool = False) -> None:
        if self._worker is not None:
            self._worker.stop(discard=discard)
            self._worker = None  # only once it has stopped: an interrupted stop is retried

    def _flush(self) -> None:
        if hasattr(self._mcap, "flush"):  # mcap >= 1.6: also closes the open chunk
            self._mcap.flush()
        else:  # older mcap: only the chunks already closed reach the OS
            self._file.flush()
        self._last_flush = time.monotonic()

    def _publish(self) -> None:
        """Rename the finished partial file to the log's path, if it is still ours."""
        if not self._ours():
            raise self._error(
                f"{self.partial} was removed or replaced by something other than pbmsim while this run wrote "
                "it; this run's log is lost; run again"
            )
        where = f"the complete log is kept at {self.partial}"
        if self._force and not destination.replaceable(self.path):
            raise self._error(
                f"is no longer a regular file (it was replaced while this run was writing); --force replaces "
                f"regular files only; {where}"
            )
        try:
            if self._force:
                os.replace(self.partial, self.path)
            else:
                self._link_without_overwriting()
        except FileExistsError:
            raise self._error(
                f"the log appeared while this run was writing; {where}; move it, "
                "or run again with --force"
            ) from None
        except OSError as exc:
            kept = where if self._ours() else "the log could not be kept"
            raise self._error(f"cannot rename the log ({exc.strerror}); {kept}") from exc
        with suppress(OSError):  # make the rename itself durable
            fd = os.open(self.path.parent, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)

    def _link_without_overwriting(self) -> None:
        # A hard link fails if the target exists (even a dangling symbolic link), atomically;
        # os.replace would overwrite it.
        try:
            os.link(self.partial, self.path, follow_symlinks=False)
        except FileExistsError:
            raise
        except OSError:  # a filesystem without hard links: check, then rename
            if os.path.lexists(self.path):
                raise FileExistsError(str(self.path)) from None
            os.replace(self.partial, self.path)
        else:
            os.unlink(self.partial)

    def _close_quietly(self) -> None:
        # After ENOSPC the buffered writer may fail again while closing: that is already reported.
        self._stop_worker(discard=True)
        with suppress(OSError):
            self._file.close()


def _joined(parts: list) -> bytes:
    """One message's bytes from its parts: the one copy of its arrays this process makes."""
    return parts[0] if len(parts) == 1 else b"".join(parts)


def _time_ns(t: float) -> int:
    t = float(t)
    if not math.isfinite(t) or t < 0 or round(t * 1e9) >= 1 << 64:
        raise ValueError(f"simulated time must be finite, >= 0 and < 584 years [s], got {t!r}")
    return round(t * 1e9)


def _check_uint(name: str, value: int, bits: int) -> None:
    if not isinstance(value, (int, np.integer)) or not 0 <= value < 1 << bits:
        raise ValueError(f"{name} must be an integer in [0, 2**{bits}), got {value!r}")


def _str_dict(name: str, d: dict[str, str]) -> dict[str, str]:
    if not all(isinstance(k, str) and isinstance(v, str) for k, v in d.items()):
        raise TypeError(f"{name} metadata must map str to str, got {d!r}")
    return dict(d)


def _with_time(t: float, values: dict[str, Any], what: str) -> dict[str, Any]:
    if "t" in values and values["t"] != t:
        raise ValueError(f"{what} has 't'={values['t']!r} but is written at t={t!r}")
    return {"t": float(t), **{k: v for k, v in values.items() if k != "t"}}


def _plain(value: Any) -> Any:
    """A JSON-ready copy: non-finite floats -> None, numpy scalars/arrays -> Python numbers/lists."""
    if isinstance(value, float):  # also np.float64
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, (np.generic, np.ndarray)):
        return _plain(value.tolist())
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    raise TypeError(f"cannot write {type(value).__name__} {value!r} to a JSON log channel")


def _json(value: Any) -> bytes:
    # allow_nan=False double-checks that _plain left no NaN (which would not be valid JSON).
    return json.dumps(_plain(value), separators=(",", ":"), allow_nan=False).encode()
