"""Parameter sweeps (``pbmsim sweep``): every combination of scene overrides and solvers, one log
each, run on a process pool or a Dask cluster, summarized in one CSV.

    prepare(...) the scene and every --set value checked, the number of runs bounded by the
                 ``runs`` limit before any combination is built, and each value checked in one
                 combination (the first values of the others); returns a ``Plan``
    Plan.tasks() one ``Task`` per combination, made and checked as a whole scene only when the
                 runs reach it, so the first runs start at once however large the sweep; a
                 combination that is no valid scene is an ``error`` row, never a crashed sweep
    execute(...) runs the tasks (in this process, on a process pool, or on Dask); a run that
                 fails is a row with status ``failed``
    sweep_summary one CSV line per run, in run order, written as runs finish

A task carries the overridden scene as YAML text, and that text is what the run attaches to its
log, so each log replays (``pbmsim replay --verify``) without the sweep. Runs depend only on
their task: the pool's results are bit-identical to a sequential run's.
"""

from __future__ import annotations

import itertools
import math
import os
import re
import signal
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator

from pbmsim.errors import CommandError, Position, Problem, SceneError, SimulationFailure, Terminated, UserError
from pbmsim.limits import Limits, current, how_to_raise
from pbmsim.sweep_cluster import CLUSTER_MISSING  # noqa: F401  (part of this module's interface)
from pbmsim.sweep_summary import MEASURES, Reference, SummaryCsv, compare_to, csv_rows, write_csv  # noqa: F401

#: The summary file in the output directory.
CSV_NAME = "sweep.csv"
_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]+")
_INTERRUPTED, _TERMINATED = "interrupted (Ctrl-C)", "terminated (SIGTERM)"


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
        from pbmsim.engine.build import build
        from pbmsim.scene import overrides as O

        try:
            document = O.apply(self.base.document, chosen)
            body = O.scene_yaml(document.data, header="")
            build(_validated(self.base, document, body.encode("utf-8"), self.limits))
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
    from pbmsim.engine.build import build
    from pbmsim.scene import overrides as O
    from pbmsim.scene.load import load_scene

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
    from pbmsim.scene.messages import did_you_mean
    from pbmsim.solvers import SOLVERS

    return [Problem(Position("--solver"), f"unknown solver '{s}'{did_you_mean(s, SOLVERS)}; choose one of: {', '.join(SOLVERS)}")
            for s in solvers if s not in SOLVERS]


def _validated(base, document, source: bytes, limits: Limits):
    """The overridden scene, validated with the positions of ``document`` (the file's, and the
    options' for the values they set)."""
    from pydantic import ValidationError

    from pbmsim.scene.load import Scene, parse_scene
    from pbmsim.scene.messages import problems_from_validation
    from pbmsim.scene.spec import SceneSpec

    try:
        spec = SceneSpec.model_validate(document.data)
    except ValidationError as exc:
        raise SceneError(problems_from_validation(exc, document, SceneSpec)) from None
    # The YAML the log will carry must read back as the same scene, or --verify would differ.
    again = parse_scene(source, base.path.name, limits=limits)
    if again.spec.model_dump_json() != spec.model_dump_json():
        raise RuntimeError(f"the overridden scene does not read back as written:\n{source.decode()}")
    return Scene(path=base.path, source=source, document=document, spec=spec, limits=limits)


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


# -- running ----------------------------------------------------------------------------------------


class _Energies:
    """Keeps the total energy of the first and the last frame."""

    def __init__(self):
        self.first = self.last = None

    def frame(self, t, step, y, diagnostics):
        if diagnostics is not None:
            total = diagnostics.get("total")
            self.first = total if self.first is None else self.first
            self.last = total


def run_task(task: Task) -> Row:
    """Run one task and write its log; whatever happens, return its row (in a worker process)."""
    from pbmsim.engine.build import build
    from pbmsim.log.run_log import record_run
    from pbmsim.log.writer import LogWriter
    from pbmsim.runner import RunSettings
    from pbmsim.scene.load import parse_scene

    energies = _Energies()
    method = task.method or "?"
    if task.problems:  # no valid scene: nothing to run
        return Row(task=task, method=method, status="error", reason="; ".join(str(p) for p in task.problems))
    try:
        built = build(parse_scene(task.source, task.scene_file, path=Path(task.scene_file), limits=task.limits))
        settings = RunSettings.from_scene(built, method=task.method)
        method = settings.method
        writer = LogWriter(Path(task.log), force=task.force, flush_seconds=task.flush_seconds)
        changes = " ".join(f"{k}={v}" for k, v in task.params)
        command = ["pbmsim", "sweep", task.scene_file, f"(run {task.index}: {changes or 'no overrides'}"
                   + (f", --solver {task.method}" if task.method else "") + ")"]
        result, _ = record_run(built, settings, writer, command=command, sinks=[energies])
        status, reason = "ok", ""
    except SimulationFailure as failure:
        result, status, reason = failure.result, "failed", failure.reason
    except (KeyboardInterrupt, Terminated) as stop:
        result, status = getattr(stop, "result", None), "interrupted"
        reason = _TERMINATED if isinstance(stop, Terminated) else _INTERRUPTED
    except UserError as error:
        result, status, reason = None, "error", str(error)
    except Exception as exc:  # a bug in one run must not lose the others
        result, status, reason = None, "error", f"{type(exc).__name__}: {exc}"
    row = Row(task=task, method=method, status=status, reason=reason)
    if result is not None:
        row.frames, row.steps, row.nfev = result.frames, result.steps, result.nfev
        row.t_end, row.wall_seconds = float(result.t_end), result.wall_seconds
    row.energy = [e for e in (energies.first, energies.last) if e is not None]
    return row


def execute(tasks: Iterable[Task], *, jobs: int, scheduler: str = "pool", on_row: Callable[[Row], None] | None = None,
            total: int | None = None) -> list[Row]:
    """Run every task: here when ``jobs`` is 1, else on ``jobs`` processes, or with Dask
    (``scheduler`` "dask" for a local cluster, or a scheduler address such as tcp://host:8786).
    ``tasks`` may be a generator: it is read as runs are handed out, so the first runs start
    before the last tasks are made (``total``: how many there are, if not ``len(tasks)``).
    Returns the rows in task order."""
    from pbmsim import sweep_cluster

    done = on_row or (lambda row: None)
    rows: list[Row] = []
    total = len(tasks) if total is None else total

    def collect(row: Row) -> None:
        rows.append(row)
        done(row)

    if scheduler == "pool" and (jobs == 1 or total <= 1):
        for task in tasks:
            row = run_task(task)
            collect(row)
            if row.status == "interrupted":  # Ctrl-C here stops the sweep, not only this run
                raise Terminated() if row.reason == _TERMINATED else KeyboardInterrupt()
    elif scheduler == "pool":
        _run_pool(tasks, min(jobs, total), collect)
    else:
        sweep_cluster.run_dask(tasks, jobs, scheduler, run_task, collect, _result)
    return sorted(rows, key=lambda r: r.task.index)


def _run_pool(tasks: Iterable[Task], jobs: int, collect) -> None:
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    context = multiprocessing.get_context()
    stop = context.Event()
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=context, initializer=_start_worker, initargs=(stop,))
    pending = iter(tasks)
    futures: dict = {}

    def submit() -> None:  # two per worker in flight: none idles, and planning keeps pace
        for task in pending:
            futures[pool.submit(_pool_task, task)] = task
            if len(futures) >= 2 * jobs:
                return

    try:
        submit()
        while futures:
            finished, _ = wait(list(futures), return_when=FIRST_COMPLETED)
            for future in finished:
                collect(_result(future, futures.pop(future)))
            submit()
    except BaseException:
        stop.set()  # runs in progress stop and finish their logs; queued ones do not start
        _stop_workers(pool, list(futures))
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


#: Seconds an interrupted run may take to finish its log before its worker is terminated.
STOP_GRACE = 10.0


def _stop_workers(pool, futures, grace: float = STOP_GRACE) -> None:
    """After a Ctrl-C: wait for the running runs to finish their logs; SIGTERM the workers still
    busy after ``grace`` seconds (a run finishes its log on SIGTERM too), then SIGKILL what is
    left, so that Ctrl-C always ends the sweep. (A worker was seen to keep running after its
    Ctrl-C, about once in a few dozen sweeps; the second signal stops it.)"""
    from concurrent.futures import wait

    for future in futures:
        future.cancel()  # not started yet: never will
    running = [f for f in futures if not f.done()]
    if not running or not wait(running, timeout=grace).not_done:
        return
    # The executor offers no handle on its processes but this private mapping.
    processes = [p for p in getattr(pool, "_processes", {}).values() if p.is_alive()]
    for process in processes:
        os.kill(process.pid, signal.SIGTERM)
    if wait(running, timeout=grace).not_done:
        for process in processes:
            if process.is_alive():
                process.kill()


_stop = None  # in a pool worker: set when the sweep is interrupted
_interrupted = False  # in a pool worker: a Ctrl-C reached it (it then starts no more runs)


def _note_interrupt(signum, frame):
    """Between runs, Ctrl-C only marks the worker: a run already queued to it must not start
    (it would be a fresh log, interrupted at once) before the sweep's stop reaches it."""
    global _interrupted
    _interrupted = True


def _start_worker(stop) -> None:
    """A pool worker only notes a Ctrl-C between runs (no traceback from an idle worker) and is
    interrupted, like Ctrl-C, when the sweep stops."""
    import threading

    global _stop
    _stop = stop
    signal.signal(signal.SIGINT, _note_interrupt)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)

    def watch() -> None:
        stop.wait()
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=watch, daemon=True).start()


def _interrupt_once(signum, frame):
    # Ctrl-C reaches a worker directly and again through the sweep's stop: only the first may
    # interrupt, or the second would cut short the finishing of the interrupted log.
    signal.signal(signal.SIGINT, _note_interrupt)
    _note_interrupt(signum, frame)
    raise KeyboardInterrupt


def _pool_task(task: Task) -> Row:
    signal.signal(signal.SIGINT, _interrupt_once)  # first, so a stop now is not missed
    signal.signal(signal.SIGTERM, _terminate)  # during a run, SIGTERM finishes its log too
    try:
        if _interrupted or (_stop is not None and _stop.is_set()):
            return Row(task=task, method=task.method or "?", status="interrupted", reason="not started: the sweep was stopped")
        return run_task(task)
    finally:
        signal.signal(signal.SIGINT, _note_interrupt)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # an idle worker just ends, without a traceback


def _terminate(signum, frame):
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    raise Terminated()


def _result(future, task: Task) -> Row:
    try:
        return future.result()
    except Exception as exc:  # the worker process itself died (killed, out of memory)
        return Row(task=task, method=task.method or "?", status="error", reason=f"the worker failed: {type(exc).__name__}: {exc}")
