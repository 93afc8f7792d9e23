"""The log layout that the writer writes and the reader expects: its names (profile, metadata,
topics, schemas), the header and channels every log starts with, the JSON Schemas of diagnostics
and events and their compact encoding (NaN and infinity as null, numpy values as plain numbers),
and the checks on times, counters and metadata made before anything is written."""

from __future__ import annotations

import json
import math
from importlib.metadata import PackageNotFoundError, version
from typing import Any

import numpy as np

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
    """Start the MCAP writer ``m`` (a ``pbmsim.log.mcap_file.McapFile``): header, ``pbmsim.run``
    metadata, the scene attachment, the schemas and channels; returns the channels' ids by topic."""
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
    """Simulated time ``t`` [s] as integer nanoseconds, the log's message times (a uint64)."""
    t = float(t)
    ns = round(t * 1e9) if 0.0 <= t < math.inf else -1  # NaN fails the comparison too
    if not 0 <= ns < 1 << 64:
        raise ValueError(f"simulated time must be finite, >= 0 and < 584 years [s], got {t!r}")
    return ns


def check_uint(name: str, value: int, bits: int) -> None:
    if not isinstance(value, (int, np.integer)) or not 0 <= value < 1 << bits:
        raise ValueError(f"{name} must be an integer in [0, 2**{bits}), got {value!r}")


def str_dict(name: str, d: dict[str, str]) -> dict[str, str]:
    if not all(isinstance(k, str) and isinstance(v, str) for k, v in d.items()):
        raise TypeError(f"{name} metadata must map str to str, got {d!r}")
    return dict(d)


def with_time(t: float, values: dict[str, Any], what: str) -> dict[str, Any]:
    """``values`` with ``t`` [s] as its first entry (ValueError for a different ``t`` in it)."""
    given = values.get("t", t)
    if given != t:
        raise ValueError(f"{what} has 't'={given!r} but is written at t={t!r}")
    if given is t and type(t) is float and next(iter(values), None) == "t":
        return values  # already so: no copy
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


#: Compact JSON that refuses NaN and infinity (which JSON cannot hold) and numpy values.
_JSON = json.JSONEncoder(separators=(",", ":"), allow_nan=False)


def encode(value: Any) -> bytes:
    """``value`` as compact JSON bytes, after :func:`plain` when it holds what JSON cannot: the
    common case of plain numbers is encoded at once (the same bytes, as plain() would keep them)."""
    try:
        return _JSON.encode(value).encode()
    except (ValueError, TypeError):  # a NaN or infinity, a numpy integer or array
        return _JSON.encode(plain(value)).encode()
