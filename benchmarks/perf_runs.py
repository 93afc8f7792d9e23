"""What benchmarks/performance.py times: the runs, the baselines and the logged run.

Each helper builds its run once and returns a callable (or its cost), so that the tables can time
the callables side by side. The scenes come from benchmarks/scenes/, the baselines from
benchmarks/reference/ (C -O3 through ctypes, warp-lang kernels, the seed's Python objects).
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import shutil
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

import pbmsim
from pbmsim.engine.backends import compiled
from pbmsim.model.build import build
from pbmsim.run.loop import RunSettings, run

HERE = Path(__file__).resolve().parent
SCENES = HERE / "scenes"
sys.path.insert(0, str(HERE / "reference"))


def best_of(fn, repeats: int) -> float:
    """Seconds of the fastest of ``repeats`` calls of ``fn``, after one warm-up call."""
    fn()  # warm-up (and numba's compilation)
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        fn()
        times.append(time.perf_counter() - started)
    return min(times)


def cloth_text(n: int) -> str:
    """The benchmark cloth at size n×n (cloth_32.yaml with its grid resized)."""
    text = (SCENES / "cloth_32.yaml").read_text()
    return text.replace("nx: 32", f"nx: {n}").replace("ny: 32", f"ny: {n}").replace("cloth_32", f"cloth_{n}")


def built_cloth(n: int):
    """The benchmark cloth at size n×n, built."""
    return build(pbmsim.loads(cloth_text(n)))


def interleaved_best(runs: dict[str, object], rounds: int) -> dict[str, float]:
    """The best time of each callable over ``rounds`` rounds that call each once in turn, after
    a warm-up (and numba's compilation). Interleaved, so that a slow spell of a shared machine
    slows every contender of a round alike instead of one ratio's numerator."""
    for go in runs.values():
        go()
    best = dict.fromkeys(runs, float("inf"))
    for _ in range(rounds):
        for name, go in runs.items():
            started = time.perf_counter()
            go()
            best[name] = min(best[name], time.perf_counter() - started)
    return best


def run_loop(text: str, backend: str, steps: int, *, diagnostics: bool = False):
    """One run of ``pbmsim.run.loop.run`` over ``steps`` steps, landing on the scene's frame times,
    no log, and (unless ``diagnostics``) no energy bookkeeping per frame, as the C loop has none."""
    built = build(pbmsim.loads(text))
    settings = RunSettings.from_scene(built, backend=backend)
    settings = replace(settings, duration=steps * settings.dt, diagnostics=diagnostics)

    def go():
        return run(built, settings)

    go.built = built
    return go


def run_loop_cost(text: str, backend: str, steps: int, *, diagnostics: bool = False) -> tuple[float, int]:
    """Seconds per step of ``run_loop``, best of 3, and the scene's spring count."""
    go = run_loop(text, backend, steps, diagnostics=diagnostics)
    return best_of(go, 3) / steps, go.built.spring_count


def derivatives(built, backend: str, calls: int):
    """``calls`` evaluations of the system's acceleration (clear, add in, gather f/m) on
    ``backend``, into one output array as the run loop's solvers do."""
    system = built.system
    compiled.attach(system, backend)
    y = system.get_state()
    out = np.empty(y.size // 2)
    return lambda: [system.acceleration(0.0, y, out=out) for _ in range(calls)]


def arrays(built):
    """(system, its springs, its gravity, contiguous x, contiguous v) for the baselines."""
    system = built.system
    springs = next(f for f in system.forces if f.kind == "spring")
    gravity = next(f for f in system.forces if f.kind == "gravity")
    x, v = (np.ascontiguousarray(a) for a in system.split(system.get_state()))
    return system, springs, gravity, x, v


class CReference:
    """benchmarks/reference/cloth.c, compiled with -O3 into a temporary shared library."""

    def __init__(self, folder: Path):
        cc = shutil.which(os.environ.get("CC", "cc"))
        if cc is None:
            raise RuntimeError("no C compiler")
        self.library = folder / "cloth_c.so"
        subprocess.run([cc, "-O3", "-shared", "-fPIC", "-o", str(self.library), str(HERE / "reference" / "cloth.c"), "-lm"],
                       check=True)
        self.lib = ctypes.CDLL(str(self.library))
        self.lib.symplectic_euler_steps.argtypes = [ctypes.c_long] * 2 + [ctypes.c_void_p] * 11 + [ctypes.c_double,
                                                                                                     ctypes.c_long]

    def cost(self, built, h: float, steps: int) -> tuple[float, np.ndarray]:
        go, x = self.steps(built, h, steps)
        seconds = best_of(go, 3)
        return seconds / steps, x.copy()

    def steps(self, built, h: float, steps: int):
        """(one run of ``steps`` steps from the scene's initial state, the positions it leaves)."""
        system, springs, gravity, x, v = arrays(built)
        f = np.zeros_like(x)
        keep = [x, v, f, np.ascontiguousarray(gravity.weight), system.particle_inv_mass,
                system.particle_fixed.astype(np.uint8), springs.spring_a, springs.spring_b, springs.spring_ks,
                springs.spring_kd, springs.spring_rest]
        pointers = [a.ctypes.data for a in keep]
        x0, v0 = x.copy(), v.copy()

        def go():
            x[:], v[:] = x0, v0
            self.lib.symplectic_euler_steps(system.n_particles, len(springs.spring_a), *pointers, h, steps)

        go.keep = keep  # the arrays the pointers point into must live as long as go
        return go, x


def numpy_positions(built, h: float, steps: int) -> np.ndarray:
    """The positions after ``steps`` symplectic Euler steps of the numpy path, stepped one by one."""
    from pbmsim.solvers import SOLVERS

    solver = SOLVERS["symplectic_euler"](built.system)
    y = built.system.get_state()
    for k in range(steps):
        y = solver.step(k * h, y, h)
    return built.system.split(y)[0].copy()


def warp_steps(built, h: float, steps: int):
    """One run of ``steps`` steps of the warp-lang cloth, or None without warp-lang."""
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # warp's start-up banner
            from warp_cloth import WarpCloth
            import warp

            warp.init()
    except ImportError:
        return None
    system, springs, gravity, x, v = arrays(built)
    cloth = WarpCloth(x, v, system.particle_inv_mass, gravity.weight, springs.spring_a, springs.spring_b,
                      springs.spring_ks, springs.spring_kd, springs.spring_rest)
    with contextlib.redirect_stdout(io.StringIO()):  # and its module-load line
        cloth.steps(h, 1)
    return lambda: cloth.steps(h, steps)


def naive_cost(built, h: float, steps: int) -> float:
    """Seconds per step of the seed's design: a Python object per particle and per spring."""
    from naive_objects import NaiveSystem

    system, springs, gravity, x, v = arrays(built)
    naive = NaiveSystem(x.tolist(), v.tolist(), system.particle_mass, system.particle_fixed, gravity.weight,
                        springs.spring_a.tolist(), springs.spring_b.tolist(), springs.spring_ks.tolist(),
                        springs.spring_kd.tolist(), springs.spring_rest.tolist())
    return best_of(lambda: [naive.step(h) for _ in range(steps)], 1) / steps


def logged_run(folder: Path, n: int, duration: float, compression: str | None = None,
               diagnostics: bool = True) -> tuple[float, float, int, int]:
    """(run seconds, seconds in the log sink on the simulating thread, frames, log bytes) of one
    run of the n×n cloth for ``duration`` [s] of simulated time on numpy; ``compression``: None (no
    log) or the log's compression. The log goes to a new file, as ``pbmsim run`` does."""
    from pbmsim.log.writer import LogWriter
    from pbmsim.run import log_sink as run_log

    scene = pbmsim.loads(cloth_text(n))
    if compression is None:
        built = build(scene)
        settings = replace(RunSettings.from_scene(built, backend="numpy"), duration=duration, diagnostics=diagnostics)
        started = time.perf_counter()
        result = run(built, settings)
        return time.perf_counter() - started, 0.0, result.frames, 0
    spent = [0.0]

    def timed(method):
        def wrapper(*args, **kwargs):
            started = time.perf_counter()
            try:
                return method(*args, **kwargs)
            finally:
                spent[0] += time.perf_counter() - started
        return wrapper

    path = folder / f"logging_{n}_{compression}.mcap"
    writer = LogWriter(path, flush_seconds=2.0, compression=compression)
    built = build(scene)
    settings = replace(RunSettings.from_scene(built, backend="numpy"), duration=duration, diagnostics=diagnostics)
    writer.finish = timed(writer.finish)
    sink_frame, sink_event = run_log.LogSink.frame, run_log.LogSink.event
    run_log.LogSink.frame, run_log.LogSink.event = timed(sink_frame), timed(sink_event)
    try:
        started = time.perf_counter()
        result = run_log.record_run(built, settings, writer, command=["benchmark"])[0]
        total = time.perf_counter() - started
    finally:
        run_log.LogSink.frame, run_log.LogSink.event = sink_frame, sink_event
    size = path.stat().st_size
    path.unlink()  # outside the timing: the next run writes a new file, as pbmsim run does
    return total, spent[0], result.frames, size


#: The logging tables' cloths: (N, simulated seconds, interleaved rounds).
LOGGED_CLOTHS = ((100, 0.5, 11), (316, 0.1, 7))
