"""Helpers shared by replay, diff and check: who the particles of a log are, matching frames by
simulated time, finding the first differing value, and printing numbers exactly."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from pbmsim.errors import LogError, Position
from pbmsim.log.reader import Log, StateFrame

#: Two frame times [s] are the same frame if they differ by at most this fraction of the larger.
#: Frame k is written at k·interval, so logs with intervals 0.05 and 0.1 s meet at 0.1, 0.2, …
#: up to a rounding of the last bits.
TIME_SLACK = 1e-9

_BITS = np.dtype("<u8")
_F8 = np.dtype("<f8")


@dataclass(frozen=True)
class Particles:
    """The particle table of a log, from its ``pbmsim.run`` metadata: names in row order, the
    number of spatial dimensions, the groups (name -> start row and shape) and the nailed rows."""

    names: list[str]
    dim: int
    groups: dict[str, dict]
    fixed: list[int]
    row_of: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        # A dict, so that matching 10 000 names by name stays linear.
        object.__setattr__(self, "row_of", {name: i for i, name in enumerate(self.names)})

    @property
    def count(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int | None:
        return self.row_of.get(name)


def particles_of(log: Log) -> Particles:
    """Read the particle table of ``log`` and check that every frame fits it; LogError if not."""

    def error(message: str) -> LogError:
        return LogError.at(Position(str(log.path)), message)

    run = log.run
    try:
        names = json.loads(run["particle_names"])
        dim = int(run["dim"])
        groups = json.loads(run.get("groups", "{}"))
        fixed = json.loads(run.get("fixed", "[]"))
    except KeyError as exc:
        raise error(f"the pbmsim.run metadata has no {exc.args[0]!r}; the log was not written by `pbmsim run`") from None
    except ValueError as exc:
        raise error(f"the pbmsim.run metadata is malformed ({exc}); the log is corrupt") from None
    if not (isinstance(names, list) and all(isinstance(n, str) for n in names)) or dim not in (2, 3):
        raise error("the pbmsim.run metadata has a malformed particle table; the log is corrupt")
    expected = len(names) * dim
    for frame in log.frames:
        if frame.x.size != expected or frame.v.size != expected:
            raise error(
                f"the frame at t = {format_time(frame.t)} s holds {frame.x.size} position and "
                f"{frame.v.size} velocity values, but the log has {len(names)} particles in {dim}-D "
                f"({expected} each); the log is corrupt"
            )
    return Particles(names, dim, groups if isinstance(groups, dict) else {}, fixed if isinstance(fixed, list) else [])


def rows(frame: StateFrame, particles: Particles) -> tuple[np.ndarray, np.ndarray]:
    """Positions [m] and velocities [m/s] of a frame as (n, d) arrays (views, no copy)."""
    shape = (particles.count, particles.dim)
    return frame.x.reshape(shape), frame.v.reshape(shape)


def same_time(a: float, b: float) -> bool:
    """Whether two frame times [s] are the same frame (exactly, or within TIME_SLACK relative)."""
    return a == b or abs(a - b) <= TIME_SLACK * max(abs(a), abs(b))


def match_times(a: list[float], b: list[float]) -> list[tuple[int, int]]:
    """Index pairs (i, j) with ``same_time(a[i], b[j])``; both lists ascending, as in a log."""
    pairs: list[tuple[int, int]] = []
    i = j = 0
    while i < len(a) and j < len(b):
        if same_time(a[i], b[j]):
            pairs.append((i, j))
            i += 1
            j += 1
        elif a[i] < b[j]:
            i += 1
        else:
            j += 1
    return pairs


def find_time(times: list[float], t: float) -> int | None:
    """The index of the frame at time ``t`` [s], or None."""
    k = int(np.searchsorted(times, t))
    for i in (k - 1, k):
        if 0 <= i < len(times) and same_time(times[i], t):
            return i
    return None


def nearest_times(times: list[float], t: float) -> list[float]:
    """The frame times just below and just above ``t`` [s] (one at the ends of the run)."""
    k = int(np.searchsorted(times, t))
    return [times[i] for i in (k - 1, k) if 0 <= i < len(times)]


def bits(a: np.ndarray) -> np.ndarray:
    """The IEEE-754 bit patterns of a float64 array, so NaN payloads and -0.0 compare exactly."""
    return np.ascontiguousarray(a, dtype=_F8).view(_BITS)


def first_flagged(x_flags: np.ndarray, v_flags: np.ndarray) -> tuple[int, str, int] | None:
    """The first flagged value of a frame as (particle row, "x" or "v", component), in particle
    order and, within a particle, positions before velocities; None if nothing is flagged.
    Both arguments are boolean (n, d) arrays."""
    both = np.concatenate([x_flags, v_flags], axis=1)
    flat = np.flatnonzero(both)
    if flat.size == 0:
        return None
    d = x_flags.shape[1]
    row, column = divmod(int(flat[0]), 2 * d)
    return (row, "x", column) if column < d else (row, "v", column - d)


def component(quantity: str, k: int) -> str:
    """How a component is named in reports: ``x[1]`` (position) or ``v[0]`` (velocity)."""
    return f"{quantity}[{k}]"


def format_time(t: float) -> str:
    """A frame time [s] for people: 12 significant digits hide the last-bit noise of k·interval."""
    return f"{t:.12g}"


def format_value(value: float) -> str:
    """A state value, exactly: repr is the shortest text that reads back to the same float."""
    return repr(float(value))


def json_value(value: float) -> float | str:
    """A state value for JSON: finite numbers as numbers (exact), others as "nan", "inf", "-inf"
    (JSON has no non-finite numbers)."""
    value = float(value)
    return value if math.isfinite(value) else repr(value)


def time_range(times: list[float]) -> str:
    """``t = 0 … 2 s``, ``t = 0.5 s`` or ``no frames``."""
    if not times:
        return "no frames"
    if len(times) == 1:
        return f"t = {format_time(times[0])} s"
    return f"t = {format_time(times[0])} … {format_time(times[-1])} s"


def pretty_json(value) -> str:
    """Indented JSON with one line per particle or frame record (records hold only numbers,
    strings and lists of numbers), so a long trajectory stays readable and greppable."""
    return _pretty(value, "") + "\n"


def _pretty(value, indent: str) -> str:
    if _is_record(value):
        return json.dumps(value, separators=(", ", ": "))
    inner = indent + "  "
    if isinstance(value, dict):
        items = [f"{inner}{json.dumps(k)}: {_pretty(v, inner)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + f"\n{indent}}}"
    return "[\n" + ",\n".join(inner + _pretty(v, inner) for v in value) + f"\n{indent}]"


def _is_record(value) -> bool:
    """A scalar, a list of scalars, or a dict of those: printed on one line."""

    def plain(v) -> bool:
        return not isinstance(v, dict) and not (isinstance(v, list) and any(isinstance(w, (dict, list)) for w in v))

    return all(plain(v) for v in value.values()) if isinstance(value, dict) else plain(value)
