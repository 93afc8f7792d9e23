"""What :class:`pbmsim.log.writer.LogWriter` needs that holds none of its state: the log layout's
names, the header and channels every log starts with, the JSON Schemas of diagnostics and events
and their compact encoding (NaN and infinity as null, numpy values as plain numbers), the checks
on times, counters and metadata made before anything is written, and the rename that turns a
finished partial log into the log without overwriting what it must not."""

from __future__ import annotations

import json
import math
import os
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Callable

import numpy as np

from pbmsim.errors import LogError
from pbmsim.log import destination
from pbmsim.log.cdr import STATE_SCHEMA, STATE_SCHEMA_NAME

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


def package_version() -> str:
    """pbmsim's version, as the log's ``library`` names it."""
    try:
        return version("pbmsim")
    except PackageNotFoundError:
        return "0+unknown"


def write_header(m, run: dict[str, str], scene_name: str, scene_bytes: bytes) -> dict[str, int]:
    """Start the mcap writer ``m``: header, ``pbmsim.run`` metadata, the scene attachment, the
    schemas and channels; returns the channels' ids by topic."""
    m.start(profile=PROFILE, library=f"pbmsim {package_version()}")
    m.add_metadata(RUN_METADATA, run)
    # Times 0: the bytes must not depend on when the scene file was made or read.
    m.add_attachment(0, 0, scene_name, SCENE_MEDIA_TYPE, scene_bytes)
    schemas = {
        STATE_TOPIC: ("cdr", m.register_schema(STATE_SCHEMA_NAME, "ros2msg", STATE_SCHEMA.encode())),
        DIAGNOSTICS_TOPIC: ("json", m.register_schema(DIAGNOSTICS_SCHEMA_NAME, "jsonschema", encode(DIAGNOSTICS_SCHEMA))),
        EVENTS_TOPIC: ("json", m.register_schema(EVENT_SCHEMA_NAME, "jsonschema", encode(EVENT_SCHEMA))),
    }
    return {topic: m.register_channel(topic, encoding, schema) for topic, (encoding, schema) in schemas.items()}


def time_ns(t: float) -> int:
    t = float(t)
    if not math.isfinite(t) or t < 0 or round(t * 1e9) >= 1 << 64:
        raise ValueError(f"simulated time must be finite, >= 0 and < 584 years [s], got {t!r}")
    return round(t * 1e9)


def check_uint(name: str, value: int, bits: int) -> None:
    if not isinstance(value, (int, np.integer)) or not 0 <= value < 1 << bits:
        raise ValueError(f"{name} must be an integer in [0, 2**{bits}), got {value!r}")


def str_dict(name: str, d: dict[str, str]) -> dict[str, str]:
    if not all(isinstance(k, str) and isinstance(v, str) for k, v in d.items()):
        raise TypeError(f"{name} metadata must map str to str, got {d!r}")
    return dict(d)


def with_time(t: float, values: dict[str, Any], what: str) -> dict[str, Any]:
    if "t" in values and values["t"] != t:
        raise ValueError(f"{what} has 't'={values['t']!r} but is written at t={t!r}")
    return {"t": float(t), **{k: v for k, v in values.items() if k != "t"}}


def plain(value: Any) -> Any:
    """A JSON-ready copy: non-finite floats -> None, numpy scalars/arrays -> Python numbers/lists."""
    if isinstance(value, float):  # also np.float64
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, (np.generic, np.ndarray)):
        return plain(value.tolist())
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    raise TypeError(f"cannot write {type(value).__name__} {value!r} to a JSON log channel")


def encode(value: Any) -> bytes:
    # allow_nan=False double-checks that _plain left no NaN (which would not be valid JSON).
    return json.dumps(plain(value), separators=(",", ":"), allow_nan=False).encode()


def publish(partial: Path, path: Path, *, ours: Callable[[], bool], force: bool,
            error: Callable[[str], LogError]) -> None:
    """Rename the finished ``partial`` to ``path`` while ``ours()`` (the writer still holds it
    open and locked): over a regular file only with ``force``, else never over anything, then
    fsync the directory so that the rename itself is durable."""
    if not ours():
        raise error(f"{partial} was removed or replaced by something other than pbmsim while this run wrote "
                    "it; this run's log is lost; run again")
    where = f"the complete log is kept at {partial}"
    if force and not destination.replaceable(path):
        raise error(f"is no longer a regular file (it was replaced while this run was writing); --force replaces "
                    f"regular files only; {where}")
    try:
        if force:
            os.replace(partial, path)
        else:
            _link_without_overwriting(partial, path)
    except FileExistsError:
        raise error(f"the log appeared while this run was writing; {where}; move it, or run again with --force") from None
    except OSError as exc:
        kept = where if ours() else "the log could not be kept"
        raise error(f"cannot rename the log ({exc.strerror}); {kept}") from exc
    try:
        fd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _link_without_overwriting(partial: Path, path: Path) -> None:
    # A hard link fails if the target exists (even a dangling symbolic link), atomically;
    # os.replace would overwrite it.
    try:
        os.link(partial, path, follow_symlinks=False)
    except FileExistsError:
        raise
    except OSError:  # a filesystem without hard links: check, then rename
        if os.path.lexists(path):
            raise FileExistsError(str(path)) from None
        os.replace(partial, path)
    else:
        os.unlink(partial)
