"""Running a sweep (``pbmsim sweep``, docs/sweep.md): each ``Task`` of a plan
(:mod:`pbmsim.tools.sweep_plan`) in this process, on a process pool or on Dask, one log each,
every run a ``Row`` whatever happens (a run that fails is a row with status ``failed``). Runs
depend only on their task: the pool's results are bit-identical to a sequential run's.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path
from typing import Callable, Iterable

from pbmsim.errors import SimulationFailure, Terminated, UserError
from pbmsim.run.loop import Sink
from pbmsim.tools.sweep_plan import Row, Task

_INTERRUPTED, _TERMINATED = "interrupted (Ctrl-C)", "terminated (SIGTERM)"


# -- running ----------------------------------------------------------------------------------------


class _Energies(Sink):
    """Keeps the total energy of the first and the last frame."""

    def __init__(self):
        self.first = self.last = None

    def frame(self, t, step, y, diagnostics, layout):
        if diagnostics is not None:
            total = diagnostics.get("total")
            self.first = total if self.first is None else self.first
            self.last = total


def run_task(task: Task) -> Row:
    """Run one task and write its log; whatever happens, return its row (in a worker process)."""
    from pbmsim.model.build import build
    from pbmsim.log.writer import LogWriter
    from pbmsim.run import pipeline
    from pbmsim.scene.scene_file import parse_scene

    energies = _Energies()
    method = task.method or "?"
    if task.problems:  # no valid scene: nothing to run
        return Row(task=task, method=method, status="error", reason="; ".join(str(p) for p in task.problems))
    try:
        built = build(parse_scene(task.source, task.scene_file, path=Path(task.scene_file), limits=task.limits))
        settings, _ = pipeline.settings(built, pipeline.Overrides(method=task.method, backend=task.backend))
        method = settings.method
        changes = " ".join(f"{k}={v}" for k, v in task.params)
        command = ["pbmsim", "sweep", task.scene_file, f"(run {task.index}: {changes or 'no overrides'}"
                   + (f", --solver {task.method}" if task.method else "") + ")"]
        # As a context: a stop before the run starts the log removes the empty partial file.
        with LogWriter(Path(task.log), force=task.force, flush_seconds=task.flush_seconds) as writer:
            result = pipeline.execute(built, settings, log=writer, command=command, sinks=[energies])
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
    from pbmsim.tools import sweep_cluster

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
        _stop_workers(list(futures))
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


#: Seconds an interrupted run may take to finish its log before its worker is terminated.
STOP_GRACE = 10.0


def _stop_workers(futures, grace: float = STOP_GRACE) -> None:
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
    import multiprocessing

    processes = multiprocessing.active_children()  # the pool's workers: the sweep starts no other process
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
