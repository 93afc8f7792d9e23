"""What a sweep runs (``pbmsim sweep``, docs/sweep.md): the plan of every combination of scene
overrides and solvers, each a ``Task``, and the ``Row`` each run gives.

    prepare(...) the scene and every --set value checked, the number of runs bounded by the
                 ``runs`` limit before any combination is built, and each value checked in one
                 combination (the first values of the others); returns a ``Plan``
    Plan.tasks() one ``Task`` per combination, made and checked as a whole scene only when the
                 runs reach it, so the first runs start at once however large the sweep; a
                 combination that is no valid scene is an ``error`` row, never a crashed sweep

A task carries the overridden scene as YAML text, and that text is what the run attaches to its
log, so each log replays (``pbmsim replay --verify``) without the sweep.
"""

from __future__ import annotations

import itertools
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from pbmsim.errors import CommandError, Position, Problem, SceneError, UserError
from pbmsim.limits import Limits, current, how_to_raise

#: The summary file in the output directory.
CSV_NAME = "sweep.csv"
_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]+")


@dataclass(frozen=True)
class Task:
    """One run of a sweep, everything a worker needs (picklable, no open files)."""

    index: int
    params: tuple[tuple[str, str], ...]  # (key, value as written), the --set keys in order
    method: str | None  # --solver, or None for the scene's own
    source: bytes  # the overridden scene, as YAML
    scene_file: str  # the file name the log attaches the scene under
    log: str
    force: bool
    flush_seconds: float = math.inf
    limits: Limits | None = None  # the sweep's (--limit, PBMSIM_MAX_*); None: the worker's own
    backend: str | None = None  # --backend, or None for the scene's own
    #: Why this combination is no valid scene (found when its turn came); it then does not run.
    problems: tuple[Problem, ...] = ()


@dataclass
class Row:
    """The summary of one run (one CSV line); ``error_final`` [m] is set by ``compare_to``."""

    task: Task
    method: str
    status: str  # ok | failed | interrupted | error
    reason: str = ""
    frames: int = 0
    steps: int = 0
    nfev: int = 0
    t_end: float = 0.0
    wall_seconds: float = 0.0
    energy: list[float] = field(default_factory=list)  # [J] total energy of the first and last frames
    error_final: float | None = None

    @property
    def ok(self) -> bool:
        return self.status == "ok"


# -- planning ---------------------------------------------------------------------------------------


@dataclass
class Plan:
    """A checked sweep: the base scene, the values of each --set (``axes``) and the solvers;
    ``total`` runs, made one by one by :meth:`tasks`."""

    base: object  # the loaded scene
    axes: list[list]  # per --set, its Overrides
    methods: list[str | None]
    out_dir: Path
    force: bool
    limits: Limits
    keys: list[str] = field(default_factory=list)
    checked: dict = field(default_factory=dict)  # choice (value indices) -> scene bytes or problems

    @property
    def total(self) -> int:
        return math.prod(len(axis) for axis in self.axes) * len(self.methods)

    def _choices(self) -> Iterator[tuple[int, ...]]:
        return itertools.product(*(range(len(axis)) for axis in self.axes))

    def log_paths(self) -> Iterator[Path]:
        """Every run's log path, in run order, without building any scene."""
        width = len(str(self.total - 1))
        index = 0
        for choice in self._choices():
            chosen = [axis[i] for axis, i in zip(self.axes, choice)]
            for method in self.methods:
                yield self.out_dir / _log_name(self.base.spec.name, index, width, chosen, method)
                index += 1

    def tasks(self) -> Iterator[Task]:
        """One Task per run, in run order; each combination is made and checked as it comes."""
        width = len(str(self.total - 1))
        index = 0
        for choice in self._choices():
            chosen = [axis[i] for axis, i in zip(self.axes, choice)]
            scene = self.checked.pop(choice, None) or self._scene(chosen)
            for method in self.methods:
                source = _with_header(scene, _header(self.base.path.name, chosen, index)) if isinstance(scene, str) else b""
                yield Task(
                    index=index,
                    params=tuple((o.key, o.text) for o in chosen),
                    method=method,
                    source=source,
                    scene_file=self.base.path.name,
                    log=str(self.out_dir / _log_name(self.base.spec.name, index, width, chosen, method)),
                    force=self.force,
                    limits=self.limits,
                    problems=() if isinstance(scene, str) else tuple(scene),
                )
                index += 1

    def _scene(self, chosen: list) -> str | list[Problem]:
        """The overridden scene as YAML (without its header comment), checked as a whole scene,
        or its problems."""
        from pbmsim.model.build import build
        from pbmsim.scene import overrides as O

        try:
            document = O.apply(self.base.document, chosen)
            body = O.scene_yaml(document.data, header="")
            build(O.validated(self.base, document, body.encode("utf-8"), self.limits))
        except UserError as error:
            return error.problems
        return body

    def check_each_value(self) -> list[Problem]:
        """Check every value of every --set in one combination (the others at their first
        values), so a bad value stops the sweep before anything runs; each combination checked
        is one of the sweep's, so nothing valid is refused. One scene per value, not per run."""
        problems: list[Problem] = []
        crossing = {tuple(0 for _ in self.axes)}
        for k, axis in enumerate(self.axes):
            crossing.update(tuple(i if j == k else 0 for j in range(len(self.axes))) for i in range(1, len(axis)))
        for choice in sorted(crossing):
            scene = self._scene([axis[i] for axis, i in zip(self.axes, choice)])
            if isinstance(scene, str):
                self.checked[choice] = scene
            else:
                problems.extend(scene)
        return problems


def _with_header(body: str, header: str) -> bytes:
    """The scene's YAML after its header comment, as ``overrides.scene_yaml`` writes it."""
    return ("".join(f"# {line}\n" for line in header.splitlines()) + body).encode("utf-8")


def prepare(scene_path: Path, sets: list[str], solvers: list[str], out_dir: Path, *, force: bool,
            limits: Limits | None = None) -> Plan:
    """The sweep of ``sets`` (``KEY=V1,V2,...``) and ``solvers`` over the scene: UserError with
    every problem found if a key, a value or a solver is wrong, or if there are more runs than
    ``limits.runs`` (counted from the values, before any scene is made)."""
    from pbmsim.model.build import build
    from pbmsim.scene import overrides as O
    from pbmsim.scene.scene_file import load_scene

    limits = current() if limits is None else limits
    base = load_scene(scene_path, limits=limits)
    build(base)  # the scene itself first: its own mistakes at its own positions
    split: list[tuple[str, list[str]]] = []
    problems: list[Problem] = []
    for option in sets:
        try:
            split.append(O.split_set(option))
        except UserError as error:
            problems.extend(error.problems)
    problems.extend(_check_solvers(solvers))
    if problems:
        raise CommandError(problems)
    methods = list(dict.fromkeys(solvers)) or [None]
    _check_runs([len(texts) for _, texts in split], len(methods), limits, where="--set" if sets else "--solver")
    axes: list[list[O.Override]] = []
    seen: set[str] = set()
    for key, texts in split:
        try:
            if key in seen:
                raise CommandError.at(Position(f"--set {key}"), "is given twice; give all its values in one --set KEY=V1,V2,...")
            seen.add(key)
            path = O.resolve(base.document.data, key)
            other = next((a[0] for a in axes if _nested(a[0].path, path) or _nested(path, a[0].path)), None)
            if other is not None:
                how = "names the same field as" if other.path == path else "overlaps (one is inside the other)"
                raise CommandError.at(Position(f"--set {key}"), f"{how} --set {other.key}; set only one of them")
            axes.append([O.Override(key, path, text, O.parse_value(key, text)) for text in texts])
        except UserError as error:
            problems.extend(error.problems)
    if problems:
        raise CommandError(problems)
    sweep = Plan(base=base, axes=axes, methods=methods, out_dir=out_dir, force=force, limits=limits,
                 keys=[key for key, _ in split])
    problems = sweep.check_each_value()
    if problems:
        raise SceneError(_merged(problems))
    return sweep


def _check_runs(counts: list[int], methods: int, limits: Limits, *, where: str) -> None:
    total = math.prod(counts) * methods
    if total > limits.runs:
        factors = " × ".join(f"{n:,}" for n in [*counts, *([methods] if methods > 1 else [])])
        raise CommandError.at(Position(where), (
            f"the sweep would make {total:,} runs ({factors}); the limit is {limits.runs:,}: "
            f"give fewer values, or {how_to_raise('runs')}"
        ))


def plan(scene_path: Path, sets: list[str], solvers: list[str], out_dir: Path, *, force: bool,
         limits: Limits | None = None) -> list[Task]:
    """Every task of the sweep, each combination checked as a whole scene now; UserError with
    every problem found otherwise (for small sweeps from Python; the CLI runs ``prepare``'s
    tasks as they are made)."""
    tasks = list(prepare(scene_path, sets, solvers, out_dir, force=force, limits=limits).tasks())
    problems = [p for t in tasks for p in t.problems]
    if problems:
        raise SceneError(_merged(problems))
    return tasks


def _nested(outer: tuple, inner: tuple) -> bool:
    return inner[: len(outer)] == outer


def _merged(problems: list[Problem]) -> list[Problem]:
    """One problem per mistake: the same message for several values of one --set key (an unknown
    field, say) is reported once, at the key; repeats across combinations go."""
    groups: dict[tuple, list[Problem]] = {}
    for p in problems:
        option = p.position.file.partition("=")[0] if p.position.file.startswith("--set ") else None
        groups.setdefault((option or p.position, p.message), []).append(p)
    merged = []
    for (where, message), group in groups.items():
        distinct = set(p.position for p in group)
        merged.append(Problem(Position(where), message) if isinstance(where, str) and len(distinct) > 1 else group[0])
    return merged


def _check_solvers(solvers: list[str]) -> list[Problem]:
    from pbmsim.errors import did_you_mean
    from pbmsim.solvers import SOLVERS

    return [Problem(Position("--solver"), f"unknown solver '{s}'{did_you_mean(s, SOLVERS)}; choose one of: {', '.join(SOLVERS)}")
            for s in solvers if s not in SOLVERS]


def _header(file: str, chosen, index: int) -> str:
    changes = ", ".join(f"{o.key}={o.text}" for o in chosen) or "no overrides"
    return f"pbmsim sweep of {file}, run {index}: {changes}"


def _log_name(scene: str, index: int, width: int, chosen, method: str | None) -> str:
    """``<scene>-<index>_<key>=<value>...mcap``: the index makes it unique, the rest readable."""
    parts = [f"{o.key}={o.text}" for o in chosen] + ([method] if method else [])
    safe = [re.sub(r"_*=_*", "=", _UNSAFE.sub("_", part)).strip("_") for part in parts]
    tail = "_".join(safe)[:100].strip("_")
    return f"{scene}-{index:0{width}d}" + (f"_{tail}" if tail else "") + ".mcap"


def existing_outputs(sweep: Plan | list[Task], out_dir: Path) -> list[Path]:
    """The logs (or their partial files) and the CSV a sweep would overwrite."""
    from pbmsim.log.writer import partial_path

    logs = sweep.log_paths() if isinstance(sweep, Plan) else (Path(t.log) for t in sweep)
    paths = itertools.chain([out_dir / CSV_NAME], (p for log in logs for p in (log, partial_path(log))))
    return [p for p in paths if os.path.lexists(p)]
