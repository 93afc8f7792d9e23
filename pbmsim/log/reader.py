"""Reads a pbmsim MCAP log back: run metadata, scene, state frames, diagnostics and events.

A log is untrusted input: whatever the bytes, the result is a :class:`Log` or one
:class:`LogError`, quickly and in memory bounded by the file and the limits. Only a regular file
is opened. The container is read strictly by :mod:`pbmsim.log.container`: a finished log (footer
and closing magic present) with every CRC checked and its summary matching its data section; a
log whose run was killed (no footer) up to the last complete chunk, marked ``truncated``. Then
the messages must be what :mod:`pbmsim.log.writer` writes: per channel, sequence numbers that
increase; each message's log time equal to the time inside it; state frames at finite times that
strictly increase; JSON within :mod:`pbmsim.log.json_text`'s bounds.
"""

from __future__ import annotations

import math
import os
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from pbmsim.errors import LogError, Position, shown
from pbmsim.limits import current, how_to_raise
from pbmsim.log import container, json_text
from pbmsim.log.cdr import STATE_SCHEMA_NAME, CdrError, decode_state, encoded_size
from pbmsim.log.records import MAGIC, ContainerError, LimitExceeded, Message
from pbmsim.log.layout import (
    DIAGNOSTICS_TOPIC,
    EVENTS_TOPIC,
    PROFILE,
    RUN_END_METADATA,
    RUN_METADATA,
    SCENE_MEDIA_TYPE,
    STATE_TOPIC,
)

_RERUN = "run the scene again, or restore the log from a copy"
#: Room in a chunk besides its messages' payloads: record headers, schemas, channels [bytes].
_CHUNK_SLACK = 1 << 16
#: Log times are uint64 nanoseconds: no message is at or after 2**64 ns (584 years) [s].
_MAX_TIME = 2**64 / 1e9


@dataclass(frozen=True)
class StateFrame:
    """One state frame: time ``t`` [s], solver ``step``, particle ``layout`` id, and flat
    row-major (n, d) float64 positions ``x`` [m] and velocities ``v`` [m/s] (read-only views)."""

    t: float
    step: int
    layout: int
    x: np.ndarray
    v: np.ndarray


@dataclass
class Log:
    """Everything a pbmsim log holds, in simulated-time order."""

    path: Path
    run: dict[str, str]  # the pbmsim.run metadata
    run_end: dict[str, str] | None  # the pbmsim.run_end metadata; None if the run never wrote it
    scene_name: str
    scene_bytes: bytes
    frames: list[StateFrame] = field(default_factory=list)
    diagnostics: list[dict] = field(default_factory=list)  # each with its "t" [s]
    events: list[dict] = field(default_factory=list)  # each with "t" [s] and "kind"
    truncated: bool = False  # no valid footer (a killed run): read linearly up to the damage

    @property
    def status(self) -> str:
        """``ok``, ``failed``, ``interrupted`` (from ``pbmsim.run_end``), or ``truncated``."""
        if self.truncated or self.run_end is None:
            return "truncated"
        return self.run_end.get("status", "unknown")

    @property
    def truncated_after(self) -> float | None:
        """Simulated time [s] of the last frame of a truncated log (None if complete or empty)."""
        return self.frames[-1].t if self.truncated and self.frames else None


class _Refused(Exception):
    """The log is not what pbmsim writes; the message says where (without the file)."""


def read_log(path: str | Path, *, validate_crcs: bool = True) -> Log:
    """Read a log written by :class:`pbmsim.log.writer.LogWriter`; raise LogError if it isn't one."""
    path = Path(path)

    def error(message: str) -> LogError:
        return LogError.at(Position(str(path)), message)

    with _open_regular(path, error) as f:
        size = os.fstat(f.fileno()).st_size
        head = f.read(len(MAGIC))
        if not head:
            raise error("the file is empty: no log was written to it; run the scene again")
        if head != MAGIC:
            raise error(f"not an MCAP file (it starts with {head[:8]!r}); give a log written by `pbmsim run`")
        complete = container.has_footer(f, size)
        try:
            limit = current().chunk_bytes
            rec = container.read(f, size, complete=complete, validate=validate_crcs, bound=_chunk_bound(limit))
            return _assemble(path, rec, truncated=not complete, size=size)
        except LimitExceeded as exc:
            raise error(f"{exc}; if the log is genuine, {how_to_raise(exc.limit)}") from None
        except (ContainerError, _Refused) as exc:
            raise error(f"{exc}: the file is corrupt; {_RERUN}") from None
        except LogError:
            raise
        except MemoryError:
            raise error(f"not enough memory to read the log; {_RERUN}") from None
        except OSError as exc:
            raise error(f"cannot read the log ({exc.strerror}); check the file") from None


def _open_regular(path: Path, error) -> IO[bytes]:
    """Open ``path`` for reading if it is a regular file. Opened non-blocking and checked through
    the descriptor, so a FIFO, socket or device (even one swapped in after a check of the path)
    is refused at once instead of blocking."""
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise error("no such file; give the path of a log written by `pbmsim run`") from None
    except IsADirectoryError:
        raise error("is a directory, not a log; give the path of a .mcap file") from None
    except OSError as exc:
        raise error(f"cannot open the log ({exc.strerror}); check the path and its permissions") from None
    try:
        mode = os.fstat(fd).st_mode
        if stat.S_ISDIR(mode):
            raise error("is a directory, not a log; give the path of a .mcap file")
        if not stat.S_ISREG(mode):
            raise error("is not a regular file (a FIFO, socket or device?); give the path of a .mcap file")
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def _chunk_bound(limit: int):
    """The most a chunk may expand to [bytes]: ``limit`` beyond the largest state frame the log's
    particle tables (the pbmsim.run metadata and the layout events read so far) allow."""
    most = {"names": 0, "seen": 0}

    def bound(rec: container.Records) -> int:
        run = next((values for name, values in rec.metadata if name == RUN_METADATA), {})
        # A JSON list of n names holds n - 1 commas at least: a bound without parsing it.
        names = run.get("particle_names", "").count(",") + 1
        events = {c.id for c in rec.channels.values() if c.topic == EVENTS_TOPIC}
        for message in rec.messages[most["seen"] :]:
            if message.channel_id in events and b"particle_names" in message.data:
                names = max(names, bytes(message.data).count(b",") + 1)
        most["seen"] = len(rec.messages)
        most["names"] = max(most["names"], names)
        n = 3 * most["names"]  # values of a 3-D frame
        return limit + encoded_size(n, n) + _CHUNK_SLACK

    return bound


def _assemble(path: Path, rec: container.Records, *, truncated: bool, size: int) -> Log:
    def error(message: str) -> LogError:
        return LogError.at(Position(str(path)), message)

    def cut(what: str) -> str:
        why = rec.stopped_by or "no footer"
        return f"the log is cut off or damaged before {what} ({why}; {size} bytes): nothing to recover"

    ours = rec.profile is None or rec.profile == PROFILE
    metadata: dict[str, dict[str, str]] = {}
    for name, values in rec.metadata:
        if name in (RUN_METADATA, RUN_END_METADATA) and name in metadata:
            raise _Refused(f"the log holds the {name} metadata twice")
        metadata.setdefault(name, values)
    if RUN_METADATA not in metadata:
        if truncated and ours:
            raise error(f"{cut(f'its {RUN_METADATA} metadata')}; {_RERUN}")
        raise error(
            f"MCAP file written by another tool ({shown(rec.library or 'unknown')!r}): no {RUN_METADATA} "
            "metadata; give a log written by `pbmsim run`"
        )
    scenes = [a for a in rec.attachments if a.media_type == SCENE_MEDIA_TYPE]
    if not scenes:
        if truncated:
            raise error(f"{cut('the scene attachment')}; {_RERUN}")
        raise error(f"the log has no scene attachment ({SCENE_MEDIA_TYPE}); {_RERUN}")
    if len(scenes) > 1:
        raise _Refused(f"the log has {len(scenes)} scene attachments ({SCENE_MEDIA_TYPE}), not one")
    topics = _topics(rec, truncated, error)
    log = Log(
        path=path,
        run=metadata[RUN_METADATA],
        run_end=metadata.get(RUN_END_METADATA),
        scene_name=scenes[0].name,
        scene_bytes=scenes[0].data,
        truncated=truncated,
    )
    _add_messages(log, rec, topics)
    return log


def _topics(rec: container.Records, truncated: bool, error) -> dict[int, str]:
    """The channel id of each pbmsim topic, after checking the state channel is pbmsim's."""
    ours: dict[int, str] = {}
    for channel in rec.channels.values():
        if channel.topic in (STATE_TOPIC, DIAGNOSTICS_TOPIC, EVENTS_TOPIC):
            if channel.topic in ours.values():
                raise _Refused(f"the log has two channels for {channel.topic}")
            ours[channel.id] = channel.topic
    state = next((rec.channels[i] for i, topic in ours.items() if topic == STATE_TOPIC), None)
    if state is None and not truncated:
        raise error(f"MCAP file written by another tool: no {STATE_TOPIC} channel")
    if state is not None:
        schema = rec.schemas.get(state.schema_id)
        name = schema.name if schema else "none"
        if name != STATE_SCHEMA_NAME or state.message_encoding != "cdr":
            raise error(
                f"MCAP file written by another tool: {STATE_TOPIC} is {shown(state.message_encoding)!r} "
                f"with schema {shown(name)!r}, not 'cdr' with {STATE_SCHEMA_NAME!r}"
            )
    return ours


def _add_messages(log: Log, rec: container.Records, topics: dict[int, str]) -> None:
    """Decode the messages of the pbmsim topics into ``log``, checking each against the others
    of its channel; messages of other topics (later versions, other tools) are skipped."""
    last: dict[int, Message] = {}
    kept: list[Message] = []
    for message in rec.messages:
        before = last.get(message.channel_id)
        last[message.channel_id] = message
        if before is not None and message.sequence <= before.sequence:
            raise _Refused(
                f"{_where(message, topics)} has sequence number {message.sequence} after {before.sequence}: "
                "messages are repeated or out of order"
            )
        if before is not None and message.log_time < before.log_time:
            raise _Refused(f"{_where(message, topics)} is earlier than the message before it: out of order")
        if message.channel_id in topics:
            kept.append(message)
    # Frames, diagnostics and events of one time come in the order written.
    kept.sort(key=lambda m: m.log_time)
    previous = -math.inf
    for message in kept:
        topic = topics[message.channel_id]
        try:
            if topic == STATE_TOPIC:
                frame = StateFrame(*decode_state(message.data))
                _check_time(frame.t, message)
                if not frame.t > previous:
                    raise ValueError(f"its time {frame.t!r} s does not come after the frame before ({previous!r} s)")
                previous = frame.t
                log.frames.append(frame)
            else:
                value = _json_object(message.data, topic)
                _check_time(value.get("t"), message)
                (log.diagnostics if topic == DIAGNOSTICS_TOPIC else log.events).append(value)
        except (CdrError, ValueError) as exc:
            raise _Refused(f"{_where(message, topics)} is malformed ({exc})") from None


def _where(message: Message, topics: dict[int, str]) -> str:
    topic = topics.get(message.channel_id, f"channel {message.channel_id}")
    return f"{topic} message {message.sequence} (at {message.log_time} ns, in the record at byte {message.at})"


def _check_time(t: Any, message: Message) -> None:
    """The time [s] inside a message must be finite, >= 0, and its log time in whole ns."""
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or not 0 <= t < _MAX_TIME:
        raise ValueError(f"its time t = {t!r} is not a finite number of seconds >= 0")
    if round(t * 1e9) != message.log_time:
        raise ValueError(f"its time t = {t!r} s disagrees with its log time {message.log_time} ns")


def _json_object(data, topic: str) -> dict[str, Any]:
    value = json_text.loads(bytes(data))
    if not isinstance(value, dict):
        raise ValueError(f"expected a JSON object, got {type(value).__name__}")
    if topic == EVENTS_TOPIC and not isinstance(value.get("kind"), str):
        raise ValueError("an event without a string 'kind'")
    return value
