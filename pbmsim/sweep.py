"""Parameter sweeps (``pbmsim sweep``): every combination of scene overrides and solvers, one log
each, run on a process pool or a Dask cluster, summarized in one CSV.

    plan(...)    the scene and every --set value checked, one ``Task`` per combination (nothing
                 runs before every combination is a valid scene)
    execute(...) runs the tasks (in this process, on a process pool, or on Dask); a run that
                 fails is a row with status ``failed``, never a crashed sweep
    write_csv    one row per run, in run order

A task carries the overridden scene as YAML text, and that text is what the run attaches to its
log, so each log replays (``pbmsim replay --verify``) without the sweep. Runs depend only on
their task: the pool's results are bit-identical to a sequential run's.
"""

from __future__ import annotations

import csv
import itertools
import math
import os
import re
import signal
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from pbmsim.errors import CommandError, Position, Problem, SceneError, SimulationFailure, Terminated, UserError

#: The summary file in the output directory.
CSV_NAME = "sweep.csv"
#: Columns after the parameters.
MEASURES = ["status", "reason", "frames", "steps", "nfev", "t_end", "wall_seconds",
            "energy_start", "energy_end", "energy_drift", "energy_drift_rel"]
_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]+")
_INTERRUPTED, _TERMINATED = "interrupted (Ctrl-C)", "terminated (SIGTERM)"
CLUSTER_MISSING = "pbmsim sweep --scheduler needs dask.distributed: pip install 'pbmsim[cluster]'"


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


def plan(scene_path: Path, sets: list[str], solvers: list[str], out_dir: Path, *, force: bool) -> list[Task]:
    """Every combination (cartesian product, last --set fastest, solvers last) as a Task, each
    checked as a whole scene now; UserError with every problem found otherwise."""
    from pbmsim.engine.build import build
    from pbmsim.scene import overrides as O
    from pbmsim.scene.load import load_scene

    base = load_scene(scene_path)
    build(base)  # the scene itself first: its own mistakes at its own positions
    axes: list[list[O.Override]] = []
    problems: list[Problem] = []
    seen: set[str] = set()
    for option in sets:
        try:
            key, texts = O.split_set(option)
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
    problems.extend(_check_solvers(solvers))
    if problems:
        raise CommandError(problems)
    methods = list(dict.fromkeys(solvers)) or [None]
    combos = list(itertools.product(*axes, methods))
    width = len(str(len(combos) - 1))
    tasks = []
    for index, (*chosen, method) in enumerate(combos):
        try:
            document = O.apply(base.document, chosen)
            text = O.scene_yaml(document.data, header=_header(base.path.name, chosen, index))
            scene = _validated(base, document, text.encode("utf-8"))
            build(scene)
        except UserError as error:
            problems.extend(error.problems)
            continue
        name = _log_name(base.spec.name, index, width, chosen, method)
        tasks.append(Task(
            index=index,
            params=tuple((o.key, o.text) for o in chosen),
            method=method,
            source=scene.source,
            scene_file=base.path.name,
            log=str(out_dir / name),
            force=force,
        ))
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


def _validated(base, document, source: bytes):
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
    again = parse_scene(source, base.path.name)
    if again.spec.model_dump_json() != spec.model_dump_json():
        raise RuntimeError(f"the overridden scene does not read back as written:\n{source.decode()}")
    return Scene(path=base.path, source=source, document=document, spec=spec)


def _header(file: str, chosen, index: int) -> str:
    changes = ", ".join(f"{o.key}={o.text}" for o in chosen) or "no overrides"
    return f"pbmsim sweep of {file}, run {index}: {changes}"


def _log_name(scene: str, index: int, width: int, chosen, method: str | None) -> str:
    """``<scene>-<index>_<key>=<value>...mcap``: the index makes it unique, the rest readable."""
    parts = [f"{o.key}={o.text}" for o in chosen] + ([method] if method else [])
    safe = [re.sub(r"_*=_*", "=", _UNSAFE.sub("_", part)).strip("_") for part in parts]
    tail = "_".join(safe)[:100].strip("_")
    return f"{scene}-{index:0{width}d}" + (f"_{tail}" if tail else "") + ".mcap"


def existing_outputs(tasks: list[Task], out_dir: Path) -> list[Path]:
    """The logs (or their partial files) and the CSV a sweep would overwrite."""
    from pbmsim.log.writer import partial_path

    paths = [out_dir / CSV_NAME] + [p for t in tasks for p in (Path(t.log), partial_path(Path(t.log)))]
    return [p for p in paths if p.exists()]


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
    try:
        built = build(parse_scene(task.source, task.scene_file, path=Path(task.scene_file)))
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


def execute(tasks: list[Task], *, jobs: int, scheduler: str = "pool", on_row: Callable[[Row], None] | None = None) -> list[Row]:
    """Run every task: here when ``jobs`` is 1, else on ``jobs`` processes, or with Dask
    (``scheduler`` "dask" for a local cluster, or a scheduler address such as tcp://host:8786).
    Returns the rows in task order."""
    done = on_row or (lambda row: None)
    rows: list[Row] = []

    def collect(row: Row) -> None:
        rows.append(row)
        done(row)

    if scheduler == "pool" and (jobs == 1 or len(tasks) <= 1):
        for task in tasks:
            row = run_task(task)
            collect(row)
            if row.status == "interrupted":  # Ctrl-C here stops the sweep, not only this run
                raise Terminated() if row.reason == _TERMINATED else KeyboardInterrupt()
    elif scheduler == "pool":
        _run_pool(tasks, jobs, collect)
    else:
        _run_dask(tasks, jobs, scheduler, collect)
    return sorted(rows, key=lambda r: r.task.index)


def _run_pool(tasks: list[Task], jobs: int, collect) -> None:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    context = multiprocessing.get_context()
    stop = context.Event()
    pool = ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=context,
                               initializer=_start_worker, initargs=(stop,))
    try:
        futures = {pool.submit(_pool_task, task): task for task in tasks}
        for future in as_completed(futures):
            collect(_result(future, futures[future]))
    except BaseException:
        stop.set()  # runs in progress stop and finish their logs; queued ones do not start
        _stop_workers(pool, futures)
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


def _start_worker(stop) -> None:
    """A pool worker ignores Ctrl-C between runs (no traceback from an idle worker) and is
    interrupted, like Ctrl-C, when the sweep stops."""
    import threading

    global _stop
    _stop = stop
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)

    def watch() -> None:
        stop.wait()
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=watch, daemon=True).start()


def _interrupt_once(signum, frame):
    # Ctrl-C reaches a worker directly and again through the sweep's stop: only the first may
    # interrupt, or the second would cut short the finishing of the interrupted log.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise KeyboardInterrupt


def _pool_task(task: Task) -> Row:
    signal.signal(signal.SIGINT, _interrupt_once)  # first, so a stop now is not missed
    signal.signal(signal.SIGTERM, _terminate)  # during a run, SIGTERM finishes its log too
    try:
        if _stop is not None and _stop.is_set():
            return Row(task=task, method=task.method or "?", status="interrupted", reason="not started: the sweep was stopped")
        return run_task(task)
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # an idle worker just ends, without a traceback


def _terminate(signum, frame):
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    raise Terminated()


def _result(future, task: Task) -> Row:
    try:
        return future.result()
    except Exception as exc:  # the worker process itself died (killed, out of memory)
        return Row(task=task, method=task.method or "?", status="error", reason=f"the worker failed: {type(exc).__name__}: {exc}")


def _run_dask(tasks: list[Task], jobs: int, scheduler: str, collect) -> None:
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise CommandError.at(Position("--scheduler"), CLUSTER_MISSING) from None
    import logging

    cluster = None
    try:
        if scheduler == "dask":
            cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None, silence_logs=logging.ERROR)
            client = Client(cluster)
        else:
            client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as exc:
        if cluster is not None:
            cluster.close()
        raise CommandError.at(
            Position("--scheduler"),
            f"cannot reach the Dask scheduler at {scheduler} ({exc}); start one (`dask scheduler`) "
            "or use --scheduler dask for a local cluster",
        ) from None
    try:
        futures = {client.submit(run_task, task, key=f"pbmsim-sweep-{os.getpid()}-{task.index}", pure=False): task
                   for task in tasks}
        for future in as_completed(list(futures)):
            collect(_result(future, futures[future]))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


# -- the summary ------------------------------------------------------------------------------------


def compare_to(rows: list[Row], reference: Path) -> None:
    """Set each row's ``error_final``: the largest distance [m] between a particle's position in
    the run and in the ``reference`` log at the last frame time both have (particles matched by
    name; None when they share no frame time or particle)."""
    import numpy as np

    from pbmsim.errors import LogError
    from pbmsim.log.arrays import read_log
    from pbmsim.log.frames import match_times

    ref = read_log(reference)
    for row in rows:
        try:
            run = read_log(row.task.log)
        except LogError:
            continue  # a run that could not start has no log
        pairs = match_times(list(run.times), list(ref.times))
        common = [(i, ref.names.index(name)) for i, name in enumerate(run.names) if name in ref.names]
        if not pairs or not common:
            continue
        k, j = pairs[-1]
        ours, theirs = zip(*common)
        d = run.x[k, list(ours)] - ref.x[j, list(theirs)]
        distances = np.sqrt((d * d).sum(axis=1))
        distances = distances[~np.isnan(distances)]  # particles not present at that frame
        row.error_final = float(distances.max()) if distances.size else None


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def csv_rows(rows: list[Row]) -> list[list[str]]:
    """The header and one line per run: run, log, each --set key, method, then ``MEASURES``."""
    keys = [k for k, _ in rows[0].task.params] if rows else []
    compared = any(r.error_final is not None for r in rows)
    table = [["run", "log", *keys, "method", *MEASURES, *(["error_final"] if compared else [])]]
    reproducible = "SOURCE_DATE_EPOCH" in os.environ
    for row in rows:
        start, end = (row.energy[0], row.energy[-1]) if row.energy else (None, None)
        drift = end - start if start is not None and end is not None else None
        relative = drift / abs(start) if drift is not None and start else None
        wall = 0.0 if reproducible else row.wall_seconds
        measures = [row.status, row.reason, row.frames, row.steps, row.nfev, row.t_end, round(wall, 6),
                    start, end, drift, relative, *([row.error_final] if compared else [])]
        table.append([str(row.task.index), Path(row.task.log).name, *(v for _, v in row.task.params), row.method,
                      *(_cell(m) for m in measures)])
    return table


def write_csv(rows: list[Row], path: Path, *, force: bool) -> Path:
    with open(path, "w" if force else "x", newline="", encoding="utf-8") as f:
        csv.writer(f, lineterminator="\n").writerows(csv_rows(rows))
    return path
