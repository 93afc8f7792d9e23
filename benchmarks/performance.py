"""Issue 7's numbers, side by side in one run: the cloth at N = 32, 100, 316 on the numpy and
compiled backends against a C -O3 reference, warp-lang's CPU backend and the seed's design as
Python objects; the 10-particle chain; start-up; logging overhead; implicit Euler; cost against
size; peak memory.

    pip install -e ".[bench]"                 # numba and warp-lang (C needs a cc on PATH)
    python benchmarks/performance.py          # prints Markdown tables (the two logging ones take 6 minutes)
    python benchmarks/performance.py --quick  # smaller repeat counts
    python benchmarks/performance.py --only logging   # one table (repeat --only for more)
    python benchmarks/performance.py --only logging_ab   # the default log alone, 21 alternating rounds

Every scene comes from benchmarks/scenes/ in the project's own format. Timings are the best of
several repeats after a warm-up (on a shared machine the minimum is the most repeatable
statistic); the run loop is timed apart from start-up and the derivative evaluation apart from
the run loop. Nothing here is asserted by the test suite.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path

import numpy as np

import pbmsim
from pbmsim.engine import compiled
from pbmsim.engine.build import build
from pbmsim.runner import RunSettings, run

HERE = Path(__file__).parent
SCENES = HERE / "scenes"
sys.path.insert(0, str(HERE / "reference"))


def best_of(fn, repeats: int) -> float:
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
    """One run of ``pbmsim.runner.run`` over ``steps`` steps, landing on the scene's frame times,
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
    from pbmsim.solvers import SOLVERS

    solver = SOLVERS["symplectic_euler"](built.system)
    y = built.system.get_state()
    for k in range(steps):
        y = solver.step(k * h, y, h)
    return built.system.split(y)[0].copy()


def warp_steps(built, h: float, steps: int):
    """One run of ``steps`` steps of the warp-lang cloth, or None without warp-lang."""
    import contextlib
    import io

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
    from naive_objects import NaiveSystem

    system, springs, gravity, x, v = arrays(built)
    naive = NaiveSystem(x.tolist(), v.tolist(), system.particle_mass, system.particle_fixed, gravity.weight,
                        springs.spring_a.tolist(), springs.spring_b.tolist(), springs.spring_ks.tolist(),
                        springs.spring_kd.tolist(), springs.spring_rest.tolist())
    return best_of(lambda: [naive.step(h) for _ in range(steps)], 1) / steps


def cloth_table(quick: bool, folder: Path) -> None:
    try:
        c = CReference(folder)
    except (RuntimeError, subprocess.CalledProcessError) as exc:
        c = None
        print(f"(no C reference: {exc})\n")
    rounds = 3 if quick else 7
    print("### Cloth, symplectic Euler, ns per spring per step (lower is better)\n")
    print("Run loop: `pbmsim.runner.run` landing on the scene's frame times, without diagnostics or log "
          "(the C, warp and Python-object loops have neither); derivative: one `acceleration` call. "
          f"Best of {rounds} rounds, each timing every column once in turn.\n")
    print("| N×N | springs | C -O3 | compiled (numba) | ×C | warp CPU | numpy | ×C | Python objects (seed) "
          "| numpy derivative | compiled derivative | C vs numpy positions, 200 steps |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n in (32, 100, 316):
        built = built_cloth(n)
        m = built.spring_count
        h = built.scene.spec.solver.dt
        budget = 4e6 if quick else 2e7  # spring-steps per timing
        steps = max(4, int(budget / m))
        calls = max(3, steps // 2)
        runs = {"compiled": run_loop(cloth_text(n), "compiled", steps), "numpy": run_loop(cloth_text(n), "numpy", steps),
                "numpy derivative": derivatives(built_cloth(n), "numpy", calls),
                "compiled derivative": derivatives(built_cloth(n), "compiled", calls)}
        if c:
            runs["C"] = c.steps(built, h, steps)[0]
        warp = warp_steps(built_cloth(n), h, steps)
        if warp:
            runs["warp"] = warp
        best = interleaved_best(runs, rounds)
        per_step = {name: seconds / (calls if "derivative" in name else steps) for name, seconds in best.items()}
        c_cost = per_step.get("C", float("nan"))
        agreement = "—"
        if c:  # after 200 steps: a longer run lets a buckling cloth amplify round-off
            c_x = c.cost(built_cloth(n), h, 200)[1]
            agreement = f"{np.abs(numpy_positions(built_cloth(n), h, 200) - c_x).max():.1e} m"
        naive = naive_cost(built_cloth(n), h, max(1, int(4e5 / m)))
        fast, slow = per_step["compiled"], per_step["numpy"]
        ns = lambda s: f"{s / m * 1e9:.1f}"  # noqa: E731
        print(f"| {n} | {m:,} | {ns(c_cost)} | {ns(fast)} | {fast / c_cost:.2f} | "
              f"{ns(per_step['warp']) if warp else 'not installed'} | {ns(slow)} | {slow / c_cost:.2f} | "
              f"{ns(naive)} | {ns(per_step['numpy derivative'])} | {ns(per_step['compiled derivative'])} | "
              f"{agreement} |")
    print()


def chain_table(quick: bool) -> None:
    from pbmsim.solvers import FIXED_STEP

    text = (SCENES / "chain_10.yaml").read_text()
    steps = 2000 if quick else 20000
    print("### 10-particle chain, µs per step of the run loop (1000 steps between frames)\n")
    print("Only symplectic Euler runs whole frames in one compiled call; the other methods step in "
          "Python around the compiled derivative.\n")
    print("| solver | numpy | compiled |\n|---|---|---|")
    for method in FIXED_STEP:
        scene = text.replace("method: symplectic_euler", f"method: {method}")
        n = steps if method == "symplectic_euler" else steps // 10
        costs = [run_loop_cost(scene, backend, n)[0] for backend in ("numpy", "compiled")]
        print(f"| {method} | {costs[0] * 1e6:.2f} | {costs[1] * 1e6:.2f} |")
    print()


def startup(folder: Path) -> None:
    scene = SCENES / "chain_10.yaml"
    out = folder / "chain.mcap"
    command = [sys.executable, "-m", "pbmsim", "run", str(scene), "-o", str(out), "--force", "-q", "--duration", "0.1"]
    wall = best_of(lambda: subprocess.run(command, check=True), 5)
    imports = subprocess.run(
        [sys.executable, "-c", "import sys, pbmsim.cli, pbmsim.runner; "
         "print(','.join(m for m in ('scipy', 'scipy.sparse', 'matplotlib', 'numba') if m in sys.modules))"],
        capture_output=True, text=True, check=True).stdout.strip()
    print("### Start-up\n")
    print("| measurement | value |\n|---|---|")
    print(f"| `pbmsim run benchmarks/scenes/chain_10.yaml --duration 0.1` (1000 steps, 2 frames), whole process "
          f"| {wall * 1e3:.0f} ms |")
    print(f"| heavy modules imported by the CLI and run loop before a scene asks | {imports or 'none'} |\n")


#: The benchmark's names for LogWriter's ``writes``.
LOG_WRITES = {"process (default)": "auto", "thread": "thread", "calling thread": "calling"}


def logged_run(folder: Path, n: int, duration: float, writes: str | None = None, compression: str = "lz4",
               diagnostics: bool = True) -> tuple[float, float, int, int]:
    """(run seconds, seconds in the log sink on the simulating thread, frames, log bytes) of one
    run of the n×n cloth for ``duration`` [s] of simulated time on numpy; ``writes``: None (no
    log) or a key of LOG_WRITES. The log goes to a new file, as ``pbmsim run`` does."""
    from pbmsim.log import run_log
    from pbmsim.log.writer import LogWriter

    scene = pbmsim.loads(cloth_text(n))
    if writes is None:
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

    path = folder / f"logging_{n}_{LOG_WRITES[writes]}_{compression}.mcap"
    writer = LogWriter(path, flush_seconds=2.0, compression=compression, writes=LOG_WRITES[writes])
    # As pbmsim run does: the writing process (if any) is forked before the scene is built, and
    # that fork counts as the run's.
    started = time.perf_counter()
    writer.prepare(run_log.frame_bytes_estimate(scene.spec))
    forked_in = time.perf_counter() - started
    built = build(scene)
    settings = replace(RunSettings.from_scene(built, backend="numpy"), duration=duration, diagnostics=diagnostics)
    writer.finish = timed(writer.finish)
    sink_frame, sink_event = run_log.LogSink.frame, run_log.LogSink.event
    run_log.LogSink.frame, run_log.LogSink.event = timed(sink_frame), timed(sink_event)
    try:
        started = time.perf_counter()
        result = run_log.record_run(built, settings, writer, command=["benchmark"])[0]
        total = time.perf_counter() - started + forked_in
    finally:
        run_log.LogSink.frame, run_log.LogSink.event = sink_frame, sink_event
    size = path.stat().st_size
    path.unlink()  # outside the timing: the next run writes a new file, as pbmsim run does
    return total, spent[0] + forked_in, result.frames, size


#: The logging tables' cloths: (N, simulated seconds, interleaved rounds).
LOGGED_CLOTHS = ((100, 0.5, 11), (316, 0.1, 7))


def logging_overhead(folder: Path, quick: bool) -> None:
    """What a log adds to a run's wall time: the same run (diagnostics on, the scene's output
    interval) without a log, with the default log (``writes="auto"``: a forked writing process
    for these frames), with a background thread instead, and with every write on the simulating
    thread, interleaved and best of several (a shared machine varies by more than the logging
    costs between single runs). The time the simulating thread spends in the log sink is shown
    too."""
    print("### Logging overhead (numpy, the scene's output interval: a frame every 20 steps)\n")
    counts = ", ".join(f"{3 if quick else rounds} rounds at {n}×{n}" for n, _, rounds in LOGGED_CLOTHS)
    print("Wall time of the same run with and without a log, the best of interleaved rounds (each runs "
          f"every column once; {counts}). *log*: against the run without a log "
          "but with the per-frame diagnostics (energies, momentum) a log records; *log + diagnostics*: "
          "against the bare simulation, i.e. all that `pbmsim run` adds. *in sink*: the simulating "
          "thread's time inside the log sink.\n")
    print("| cloth | log writes | compression | frames | bare run [s] | run with diagnostics [s] | with log [s] "
          "| log | log + diagnostics | in sink [s] | log [MB] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    cases = [("process (default)", "lz4"), ("thread", "lz4"), ("calling thread", "lz4"),
             ("process (default)", "zstd"), ("thread", "zstd"), ("process (default)", "none")]
    for n, duration, rounds in LOGGED_CLOTHS:
        rounds = 3 if quick else rounds
        sized = cases if n == 100 else cases[:4]  # a 316×316 run is long: lz4 three ways, and zstd
        logged_run(folder, n, duration)  # warm-up
        best: dict = {}
        for _ in range(rounds):
            for key in ["bare", "diagnosed", *sized]:
                if key == "bare":
                    measured = logged_run(folder, n, duration, diagnostics=False)
                elif key == "diagnosed":
                    measured = logged_run(folder, n, duration)
                else:
                    measured = logged_run(folder, n, duration, *key)
                if key not in best or measured[0] < best[key][0]:
                    best[key] = measured
        bare, diagnosed = best["bare"][0], best["diagnosed"][0]
        for key in sized:
            total, in_sink, frames, size = best[key]
            print(f"| {n}×{n} | {key[0]} | {key[1]} | {frames} | {bare:.3f} | {diagnosed:.3f} | {total:.3f} | "
                  f"{(total - diagnosed) / diagnosed * 100:+.1f} % | {(total - bare) / bare * 100:+.1f} % | "
                  f"{in_sink:.3f} | {size / 1e6:.1f} |")
    print()


def logging_ab(folder: Path, quick: bool) -> None:
    """The default log's cost alone, measured more finely than in the logging table: the run
    with diagnostics and the same run with the default log, alternating for many rounds, so that
    each column's best and each round's ratio come from runs seconds apart."""
    rounds = 5 if quick else 21
    print(f"### Logging overhead, A/B ({rounds} rounds alternating the run with diagnostics and the same run "
          "with the default log)\n")
    print("*best*: the best logged run against the best unlogged one; *median*: the median over the rounds "
          "of each round's own ratio; *in sink*: median over the rounds.\n")
    print("| cloth | run with diagnostics, best [s] | with log, best [s] | log, best | log, median | in sink [s] |")
    print("|---|---|---|---|---|---|")
    for n, duration, _ in LOGGED_CLOTHS:
        logged_run(folder, n, duration, "process (default)")  # warm-up
        plain, logged = [], []
        for _ in range(rounds):
            plain.append(logged_run(folder, n, duration))
            logged.append(logged_run(folder, n, duration, "process (default)"))
        best_plain, best_logged = min(r[0] for r in plain), min(r[0] for r in logged)
        ratios = [b[0] / a[0] - 1 for a, b in zip(plain, logged)]
        in_sink = float(np.median([r[1] for r in logged]))
        print(f"| {n}×{n} | {best_plain:.3f} | {best_logged:.3f} | {(best_logged / best_plain - 1) * 100:+.1f} % | "
              f"{float(np.median(ratios)) * 100:+.1f} % | {in_sink:.3f} |")
    print()


def implicit_table(quick: bool) -> None:
    from pbmsim.solvers import make_solver

    print("### Implicit Euler (BW98, Jacobi-PCG), cloth 100×100, h = 5 ms (10× the scene's explicit dt)\n")
    built = built_cloth(100)
    solver = make_solver("implicit_euler", built.system)
    y0 = built.system.get_state()
    steps = 3 if quick else 10

    def go():
        y = y0
        for k in range(steps):
            y = solver.step(k * 0.005, y, 0.005)

    seconds = best_of(go, 3) / steps
    stats = solver.stats()
    print("| ms/step | CG iterations/step |\n|---|---|")
    print(f"| {seconds * 1e3:.1f} | {stats['cg_iterations'] / stats['linear_solves']:.1f} |\n")


def scaling_table(quick: bool) -> None:
    sizes = (16, 23, 32, 45, 64, 90, 128, 180, 256, 316)
    print("### Cost against size (numpy run loop; a slope of 1.0 is linear; best of interleaved rounds)\n")
    print("| N×N | springs | ms/step | ns/spring/step |\n|---|---|---|---|")
    # Every size once per round, best of the rounds: a slow spell of this shared machine then
    # slows all sizes of a round alike instead of tilting the slope (sizes run one after another
    # gave 0.85 and 0.96 on the same code).
    loops, steps = {}, {}
    for n in sizes:
        m = built_cloth(n).spring_count
        steps[n] = max(4, int((2e6 if quick else 8e6) / m))
        loops[n] = run_loop(cloth_text(n), "numpy", steps[n])
    best = interleaved_best(loops, 3 if quick else 7)
    springs, costs = [], []
    for n in sizes:
        m, cost = loops[n].built.spring_count, best[n] / steps[n]
        springs.append(m)
        costs.append(cost)
        print(f"| {n} | {m:,} | {cost * 1e3:.3f} | {cost / m * 1e9:.1f} |")
    slope = np.polyfit(np.log(springs), np.log(costs), 1)[0]
    print(f"\nslope of log(time per step) against log(springs), {springs[0]:,} to {springs[-1]:,}: **{slope:.2f}**\n")


def memory_table() -> None:
    print("### Peak memory (tracemalloc: every numpy and Python allocation from loading the scene to the end of "
          "the run)\n")
    print("| cloth | backend | springs | peak [MB] | bytes per spring |\n|---|---|---|---|---|")
    for backend in ("numpy", "compiled"):
        text = cloth_text(316)
        if backend == "compiled":
            run_loop_cost(cloth_text(32), "compiled", 4)  # compile outside the measurement
        tracemalloc.start()
        built = build(pbmsim.loads(text))
        settings = replace(RunSettings.from_scene(built, backend=backend), duration=0.005)
        run(built, settings)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        m = built.spring_count
        print(f"| 316×316 | {backend} | {m:,} | {peak / 1e6:.1f} | {peak / m:.0f} |")
    print()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a minute instead of several)")
    parser.add_argument("--only", choices=sorted(TABLES), action="append",
                        help="print only this table (repeatable); all of them by default")
    args = parser.parse_args()
    cpu = platform.processor() or platform.machine()
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                   if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    versions = f"numpy {np.__version__}"
    if compiled.available():
        import numba

        versions += f", numba {numba.__version__}"
    print(f"machine: {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, {versions}\n")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for name, table in TABLES.items():
            if args.only is None or name in args.only:
                table(folder, args.quick)


#: The tables in the order they are printed, each as (folder for scratch files, quick).
TABLES = {
    "cloth": lambda folder, quick: cloth_table(quick, folder),
    "chain": lambda folder, quick: chain_table(quick),
    "startup": lambda folder, quick: startup(folder),
    "logging": lambda folder, quick: logging_overhead(folder, quick),
    "logging_ab": lambda folder, quick: logging_ab(folder, quick),
    "implicit": lambda folder, quick: implicit_table(quick),
    "scaling": lambda folder, quick: scaling_table(quick),
    "memory": lambda folder, quick: memory_table(),
}


if __name__ == "__main__":
    main()
