"""The summary of a sweep (``sweep.csv``, docs/sweep.md): one line per run, in run order, written
as runs finish, so that a long sweep's results are on disk long before its end and survive an
interrupted one; and each run's distance to a reference log (``--reference``)."""

from __future__ import annotations

import csv
import math
import os
import stat
from pathlib import Path
from typing import TYPE_CHECKING

from pbmsim.errors import CommandError, Position

if TYPE_CHECKING:
    from pbmsim.tools.sweep_plan import Row

#: Columns after the parameters.
MEASURES = ["status", "reason", "frames", "steps", "nfev", "t_end", "wall_seconds",
            "energy_start", "energy_end", "energy_drift", "energy_drift_rel"]


class Reference:
    """A reference log, read once; ``error_final(row)`` is the largest distance [m] between a
    particle's position in the row's run and in the reference at the last frame time both have
    (particles matched by name; None when they share no frame time or particle, or the run left
    no log)."""

    def __init__(self, path: Path):
        from pbmsim.log.arrays import read_log

        self.log = read_log(path)

    def error_final(self, row: "Row") -> float | None:
        import numpy as np

        from pbmsim.errors import LogError
        from pbmsim.log.arrays import read_log
        from pbmsim.log.frames import match_times

        ref = self.log
        try:
            run = read_log(row.task.log)
        except LogError:
            return None  # a run that could not start has no log
        pairs = match_times(list(run.times), list(ref.times))
        common = [(i, ref.names.index(name)) for i, name in enumerate(run.names) if name in ref.names]
        if not pairs or not common:
            return None
        k, j = pairs[-1]
        ours, theirs = zip(*common)
        d = run.x[k, list(ours)] - ref.x[j, list(theirs)]
        distances = np.sqrt((d * d).sum(axis=1))
        distances = distances[~np.isnan(distances)]  # particles not present at that frame
        return float(distances.max()) if distances.size else None


def compare_to(rows: list["Row"], reference: Path) -> None:
    """Set every row's ``error_final`` against the ``reference`` log."""
    ref = Reference(reference)
    for row in rows:
        row.error_final = ref.error_final(row)


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def header(keys: list[str], *, compared: bool) -> list[str]:
    """The CSV's first line: run, log, each --set key, method, ``MEASURES`` (and error_final)."""
    return ["run", "log", *keys, "method", *MEASURES, *(["error_final"] if compared else [])]


def line(row: "Row", *, compared: bool) -> list[str]:
    """One run's CSV line."""
    start, end = (row.energy[0], row.energy[-1]) if row.energy else (None, None)
    drift = end - start if start is not None and end is not None else None
    relative = drift / abs(start) if drift is not None and start else None
    wall = 0.0 if "SOURCE_DATE_EPOCH" in os.environ else row.wall_seconds
    measures = [row.status, row.reason, row.frames, row.steps, row.nfev, row.t_end, round(wall, 6),
                start, end, drift, relative, *([row.error_final] if compared else [])]
    return [str(row.task.index), Path(row.task.log).name, *(v for _, v in row.task.params), row.method,
            *(_cell(m) for m in measures)]


def csv_rows(rows: list["Row"]) -> list[list[str]]:
    """The header and one line per run (error_final when any row has one)."""
    keys = [k for k, _ in rows[0].task.params] if rows else []
    compared = any(r.error_final is not None for r in rows)
    return [header(keys, compared=compared), *(line(r, compared=compared) for r in rows)]


def write_csv(rows: list["Row"], path: Path, *, force: bool) -> Path:
    """Write the whole summary at once (for a sweep run from Python)."""
    with SummaryCsv(path, [k for k, _ in rows[0].task.params] if rows else [],
                    compared=any(r.error_final is not None for r in rows), force=force) as summary:
        for row in rows:
            summary.add(row)
    return path


class SummaryCsv:
    """``sweep.csv``, written as runs finish: a row is written (and flushed) once every run
    before it is; :meth:`close` writes the rows still waiting for an earlier one (after an
    interruption: the finished runs, in order, with gaps). Opened without following a link and
    without waiting on a FIFO; with ``force`` an existing regular file is replaced, nothing else."""

    def __init__(self, path: Path, keys: list[str], *, compared: bool, force: bool,
                 reference: Reference | None = None):
        self.path, self.compared, self.reference = path, compared, reference
        flags = os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | (0 if force else os.O_EXCL)
        try:
            fd = os.open(path, flags, 0o666)
        except FileExistsError:
            raise self._refuse("the file already exists; pass --force to overwrite it") from None
        except OSError as exc:
            raise self._refuse(f"cannot write the summary ({exc.strerror}); choose another -o") from None
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):  # swapped for something else since the checks
            os.close(fd)
            raise self._refuse("is not a regular file; --force replaces regular files only")
        os.set_blocking(fd, True)
        os.ftruncate(fd, 0)
        self.file = os.fdopen(fd, "w", newline="", encoding="utf-8")
        self.writer = csv.writer(self.file, lineterminator="\n")
        self.writer.writerow(header(keys, compared=compared))
        self.file.flush()
        self.next = 0  # the run whose line comes next
        self.waiting: dict[int, "Row"] = {}

    def _refuse(self, message: str) -> CommandError:
        return CommandError.at(Position(str(self.path)), message)

    def add(self, row: "Row") -> None:
        """Take a finished run's row; write it and those after it that were waiting for it."""
        self.waiting[row.task.index] = row
        while self.next in self.waiting:
            self._write(self.waiting.pop(self.next))
            self.next += 1
        self.file.flush()

    def _write(self, row: "Row") -> None:
        if self.reference is not None:
            row.error_final = self.reference.error_final(row)
        self.writer.writerow(line(row, compared=self.compared))

    def close(self) -> None:
        for index in sorted(self.waiting):
            self._write(self.waiting.pop(index))
        self.file.close()

    def __enter__(self) -> "SummaryCsv":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

