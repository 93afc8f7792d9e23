"""Helpers shared by replay, diff and check: who the particles of a log are at each frame (its
layouts), matching frames by simulated time, finding the first differing value, and printing
numbers exactly.

A log has one particle table per *layout*. Layout 0 is the table of the ``pbmsim.run`` metadata
(``particle_names``, ``groups``, ``fixed``); each later layout k ≥ 1 is announced by a
``{"kind": "layout", "layout": k, "particle_names": …, "groups": …, "fixed": …}`` message on
``/pbmsim/events`` at the time t it takes effect. Layouts only append: layout k keeps the rows
of layout k − 1 (names and order) and adds its new particles after them, so a particle keeps its
row for the rest of the run. Every state frame names its layout; the frame at time t uses the
latest layout that took effect at or before t, and holds len(particle_names) × dim values in x
and in v.
"""

from __future__ import annotations

import json
import math
from bisect import bisect_right
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from pbmsim.errors import LogError, Position, shown
from pbmsim.log import json_text
from pbmsim.log.reader import Log, StateFrame
from pbmsim.log.tables import table_problem

#: Two frame times [s] are the same frame if they differ by at most this fraction of the larger.
#: Frame k is written at k·interval, so logs with intervals 0.05 and 0.1 s meet at 0.1, 0.2, …
#: up to a rounding of the last bits.
TIME_SLACK = 1e-9

#: The event kind that announces a new particle layout.
LAYOUT_EVENT = "layout"

_BITS = np.dtype("<u8")
_F8 = np.dtype("<f8")


@dataclass(frozen=True)
class Particles:
    """The particle table of one layout of a log: names in row order, the number of spatial
    dimensions, the groups (name -> start row and shape) and the nailed rows, as they were when
    the layout took effect (``since`` [s]; None for layout 0, which holds from the start)."""

    names: list[str]
    dim: int
    groups: dict[str, dict]
    fixed: list[int]
    layout: int = 0
    since: float | None = None
    row_of: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        # A dict, so that matching 10 000 names by name stays linear.
        object.__setattr__(self, "row_of", {name: i for i, name in enumerate(self.names)})

    @property
    def count(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int | None:
        return self.row_of.get(name)


@dataclass(frozen=True)
class Layouts:
    """Every particle layout of a log, checked against its frames by :func:`layouts_of`.

    ``tables[k]`` is layout k. ``first_seen`` maps each particle that some frame holds to the
    time [s] of the first such frame; ``end`` is the layout of the last frame (0 without frames).
    """

    dim: int
    tables: list[Particles]
    first_seen: dict[str, float]
    end: int = 0

    @property
    def initial(self) -> Particles:
        """Layout 0: the particles at the start of the run."""
        return self.tables[0]

    @property
    def last(self) -> Particles:
        """The last layout announced: every particle the log ever names (layouts only append)."""
        return self.tables[-1]

    @property
    def at_end(self) -> Particles:
        """The layout of the last frame: the particles at the end of the logged run."""
        return self.tables[self.end]

    def of(self, frame: StateFrame) -> Particles:
        """The table the rows of ``frame`` follow."""
        return self.tables[frame.layout]

    def names_at(self, frame: StateFrame) -> list[str]:
        """The particles present in ``frame``, in row order."""
        return self.of(frame).names

    def all_names(self) -> list[str]:
        """Every particle the log names, in row order (those of the last layout)."""
        return self.last.names

    def layout_of(self, name: str) -> Particles | None:
        """The first layout that holds particle ``name`` (None if no layout does)."""
        row = self.last.index(name)
        if row is None:
            return None
        # Layouts only append: the first one with more than ``row`` rows is where it appears.
        counts = [t.count for t in self.tables]
        return self.tables[bisect_right(counts, row)]


def _corrupt(log: Log, message: str) -> LogError:
    return LogError.at(Position(str(log.path)), f"{message}; the log is corrupt")


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _initial(log: Log) -> Particles:
    """Layout 0, from the ``pbmsim.run`` metadata, its JSON bounded and its shape checked."""

    def error(message: str) -> LogError:
        return LogError.at(Position(str(log.path)), message)

    run = log.run
    try:
        names = json_text.loads(run["particle_names"])
        dim = run["dim"].strip()
        groups = json_text.loads(run.get("groups", "{}"))
        fixed = json_text.loads(run.get("fixed", "[]"))
    except KeyError as exc:
        raise error(f"the pbmsim.run metadata has no {exc.args[0]!r}; the log was not written by `pbmsim run`") from None
    except ValueError as exc:
        raise error(f"the pbmsim.run metadata is malformed ({exc}); the log is corrupt") from None
    problem = table_problem(names, groups, fixed) or (None if dim in ("2", "3") else f"dim is {shown(dim)!r}, not 2 or 3")
    if problem:
        raise error(f"the pbmsim.run metadata has a malformed particle table ({problem}); the log is corrupt")
    return Particles(names, int(dim), groups, fixed)


def _announced(log: Log, base: Particles) -> list[Particles]:
    """Layout 0 and every layout announced on the events channel, checked to append."""
    records: dict[int, dict] = {}
    for event in log.events:
        if event.get("kind") != LAYOUT_EVENT:
            continue
        t, k = event.get("t"), event.get("layout")
        if not _is_number(t):
            raise _corrupt(log, f"a layout event has no valid time (t = {t!r})")
        where = f"the layout event at t = {format_time(t)} s"
        if not isinstance(k, int) or isinstance(k, bool) or k < 1:
            raise _corrupt(log, f"{where} announces layout {k!r}, not a whole number ≥ 1")
        if k in records:
            raise _corrupt(log, f"{where} announces layout {k} again (first at t = {format_time(records[k]['t'])} s)")
        problem = table_problem(event.get("particle_names"), event.get("groups", {}), event.get("fixed", []), distinct=False)
        if problem:
            raise _corrupt(log, f"{where} (layout {k}) has a malformed particle table ({problem})")
        records[k] = event
    tables = [base]
    for k in sorted(records):
        event = records[k]
        t = float(event["t"])
        where = f"the layout event at t = {format_time(t)} s"
        if k != len(tables):
            raise _corrupt(log, f"{where} announces layout {k}, but layout {len(tables)} is never announced")
        before = tables[-1]
        if before.since is not None and t < before.since and not same_time(t, before.since):
            raise _corrupt(
                log, f"{where} announces layout {k}, earlier than layout {k - 1} (t = {format_time(before.since)} s)"
            )
        names = event["particle_names"]
        kept = names[: before.count]
        if kept != before.names:
            if len(names) < before.count:
                what = f"it has {len(names)} particles, layout {k - 1} has {before.count}"
            else:
                row = next(i for i, (a, b) in enumerate(zip(kept, before.names)) if a != b)
                what = f"row {row} is '{shown(before.names[row])}' in layout {k - 1} but '{shown(kept[row])}' in layout {k}"
            raise _corrupt(
                log,
                f"{where}: layout {k} does not append to layout {k - 1} ({what}); layouts keep every "
                "particle in its row and add new ones after them",
            )
        added = names[before.count :]
        counts = Counter(added)
        repeated = sorted({n for n in added if n in before.row_of or counts[n] > 1})
        if repeated:
            raise _corrupt(log, f"{where}: layout {k} names {_quoted(repeated)} twice")
        groups, fixed = event.get("groups", {}), event.get("fixed", [])
        tables.append(Particles(list(names), base.dim, groups, fixed, layout=k, since=t))
    return tables


def _quoted(names: list[str], limit: int = 5) -> str:
    listed = ", ".join(f"'{shown(n)}'" for n in names[:limit])
    return listed + (f" and {len(names) - limit} more" if len(names) > limit else "")


def layouts_of(log: Log) -> Layouts:
    """Read the particle layouts of ``log`` and check every frame against them; LogError ("the
    log is corrupt", with the time) for a frame whose layout was never announced or is not the
    one in effect at its time, a frame whose size does not fit its layout, or layouts that do not
    append."""
    base = _initial(log)
    tables = _announced(log, base)
    dim = base.dim
    announced = "only layout 0" if len(tables) == 1 else f"layouts 0 to {len(tables) - 1}"
    first_seen: dict[str, float] = {}
    seen = 0  # rows already present in an earlier frame
    effective = 0  # the latest layout that took effect at or before the current frame's time
    end = 0
    for frame in log.frames:
        at = f"the frame at t = {format_time(frame.t)} s"
        while effective + 1 < len(tables) and _taken_effect(tables[effective + 1], frame.t):
            effective += 1
        k = frame.layout
        if k >= len(tables):
            raise _corrupt(log, f"{at} uses layout {k}, which no layout event announces (the log has {announced})")
        if k > effective:
            raise _corrupt(log, f"{at} uses layout {k}, which takes effect only at t = {format_time(tables[k].since)} s")
        if k < effective:
            raise _corrupt(
                log, f"{at} uses layout {k}, but layout {effective} took effect at t = {format_time(tables[effective].since)} s"
            )
        table = tables[k]
        expected = table.count * dim
        if frame.x.size != expected or frame.v.size != expected:
            whose = "the log has" if len(tables) == 1 else f"its layout {k} has"
            raise _corrupt(
                log,
                f"{at} holds {frame.x.size} position and {frame.v.size} velocity values, but {whose} "
                f"{table.count} particles in {dim}-D ({expected} each)",
            )
        if table.count > seen:
            for name in table.names[seen:]:
                first_seen[name] = frame.t
            seen = table.count
        end = k
    return Layouts(dim, tables, first_seen, end)


def _taken_effect(table: Particles, t: float) -> bool:
    return table.since is not None and (table.since <= t or same_time(table.since, t))


def particles_of(log: Log) -> Particles:
    """Every particle of ``log`` (its last layout, which holds all the others' rows), after
    checking every frame against the log's layouts; LogError if a frame does not fit."""
    return layouts_of(log).last


def rows(frame: StateFrame, particles: Particles | Layouts) -> tuple[np.ndarray, np.ndarray]:
    """Positions [m] and velocities [m/s] of a frame as (n, d) arrays (views, no copy), n the
    particles of the frame's own layout (checked by :func:`layouts_of`)."""
    shape = (-1, particles.dim)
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
