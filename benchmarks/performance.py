"""How fast pbmsim steps, side by side in one run: the cloth at N = 32, 100, 316 on the numpy and
compiled backends against a C -O3 reference, warp-lang's CPU backend and the seed's design as
Python objects; the compiled backend on one thread and on all; the 10-particle chain; what a frame
costs on small scenes; adaptive runs against a plain solve_ivp script; start-up; logging overhead;
implicit Euler; cost against size; peak memory. Each table ends with its targets.

    pip install -e ".[bench]"                          # numba and warp-lang (C needs a cc on PATH)
    python benchmarks/performance.py                   # prints Markdown tables (the two logging ones take 6 minutes)
    python benchmarks/performance.py --write           # and writes them into docs/performance.md
    python benchmarks/performance.py --quick           # smaller repeat counts
    python benchmarks/performance.py --only logging    # one table (repeat --only for more)
    python benchmarks/performance.py --only logging_ab # the default log alone, 21 alternating rounds

Every scene comes from benchmarks/scenes/ in the project's own format. Timings are the best of
several repeats after a warm-up (on a shared machine the minimum is the most repeatable
statistic); the run loop is timed apart from start-up and the derivative evaluation apart from
the run loop. ``--write`` replaces the tables it ran in docs/performance.md's generated section
(benchmarks/doc_tables.py) and leaves the rest of the doc alone. Nothing here is asserted by the
test suite.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import tracemalloc
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import pbmsim  # noqa: E402
from pbmsim.model.build import build  # noqa: E402
from pbmsim.run.loop import RunSettings, run  # noqa: E402

import doc_tables  # noqa: E402
from perf_adaptive import adaptive_table  # noqa: E402
from perf_frames import frames_table  # noqa: E402
from perf_startup import startup_table  # noqa: E402
from perf_threads import threads_table  # noqa: E402
from perf_runs import (SCENES, CReference, best_of, built_cloth, cloth_text, derivatives,  # noqa: E402
                       interleaved_best, logged_run, naive_cost, numpy_positions, run_loop, run_loop_cost,
                       warp_steps)

SCRIPT = "benchmarks/performance.py"
DOC = doc_tables.doc_path("performance.md")

#: The targets the tables are checked against (docs/performance.md, *Targets*).
NUMPY_X_C, COMPILED_X_C = 3.5, 1.3
CHAIN_NUMPY_US, CHAIN_COMPILED_US = 20.0, 1.0
LOG_SHARE, IMPLICIT_MS, SLOPE_SPREAD, BYTES_PER_SPRING = 0.05, 30.0, 0.1, 250


def span(values: list[float], fmt: str) -> str:
    """"a–b" over ``values`` (or one value), each formatted with ``fmt``."""
    low, high = min(values), max(values)
    return format(low, fmt) if format(low, fmt) == format(high, fmt) else f"{low:{fmt}}–{high:{fmt}}"


def cloth_row(n: int, quick: bool, rounds: int, c: CReference | None) -> tuple[str, float, float]:
    """One row of the cloth table, and the numpy and compiled paths' ratios to C."""
    built = built_cloth(n)
    m, h = built.spring_count, built.scene.spec.solver.dt
    steps = max(4, int((4e6 if quick else 2e7) / m))  # spring-steps per timing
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
    row = (f"| {n} | {m:,} | {ns(c_cost)} | {ns(fast)} | {fast / c_cost:.2f} | "
           f"{ns(per_step['warp']) if warp else 'not installed'} | {ns(slow)} | {slow / c_cost:.2f} | "
           f"{ns(naive)} | {ns(per_step['numpy derivative'])} | {ns(per_step['compiled derivative'])} | "
           f"{agreement} |")
    return row, slow / c_cost, fast / c_cost


def cloth_table(folder: Path, quick: bool) -> list[str]:
    lines = ["### Cloth, symplectic Euler, ns per spring per step (lower is better)", ""]
    try:
        c = CReference(folder)
    except (RuntimeError, subprocess.CalledProcessError) as exc:
        c = None
        lines += [f"(no C reference: {exc})", ""]
    rounds = 3 if quick else 7
    lines += ["Run loop: `pbmsim.run.loop.run` landing on the scene's frame times, without diagnostics or log "
              "(the C, warp and Python-object loops have neither); derivative: one `acceleration` call. "
              f"Best of {rounds} rounds, each timing every column once in turn.", "",
              "| N×N | springs | C -O3 | compiled (numba) | ×C | warp CPU | numpy | ×C | Python objects (seed) "
              "| numpy derivative | compiled derivative | C vs numpy positions, 200 steps |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    slow, fast = [], []
    for n in (32, 100, 316):
        row, numpy_x, compiled_x = cloth_row(n, quick, rounds, c)
        lines.append(row)
        slow.append(numpy_x)
        fast.append(compiled_x)
    if c:
        lines += ["", doc_tables.verdict(f"numpy ≤ {NUMPY_X_C}× C at every size", max(slow) <= NUMPY_X_C,
                                         span(slow, ".2f") + "×"),
                  doc_tables.verdict(f"compiled ≤ {COMPILED_X_C}× C at every size", max(fast) <= COMPILED_X_C,
                                     span(fast, ".2f") + "×")]
    return lines


def chain_table(folder: Path, quick: bool) -> list[str]:
    from pbmsim.solvers import FIXED_STEP

    text = (SCENES / "chain_10.yaml").read_text()
    steps = 2000 if quick else 20000
    lines = ["### 10-particle chain, µs per step of the run loop (1000 steps between frames)", "",
             "Only symplectic Euler runs whole frames in one compiled call; the other methods step in "
             "Python around the compiled derivative.", "", "| solver | numpy | compiled |", "|---|---|---|"]
    found = {}
    for method in FIXED_STEP:
        scene = text.replace("method: symplectic_euler", f"method: {method}")
        n = steps if method == "symplectic_euler" else steps // 10
        found[method] = [run_loop_cost(scene, backend, n)[0] * 1e6 for backend in ("numpy", "compiled")]
        lines.append(f"| {method} | {found[method][0]:.2f} | {found[method][1]:.2f} |")
    numpy_us, compiled_us = found["symplectic_euler"]
    return lines + ["", doc_tables.verdict(
        f"symplectic Euler ≤ {CHAIN_NUMPY_US:g} µs per step on numpy, ≤ {CHAIN_COMPILED_US:g} µs compiled",
        numpy_us <= CHAIN_NUMPY_US and compiled_us <= CHAIN_COMPILED_US, f"{numpy_us:.2f} and {compiled_us:.2f} µs")]


#: The logging tables' cloths: (N, simulated seconds, interleaved rounds).
LOGGED_CLOTHS = ((100, 0.5, 11), (316, 0.1, 7))
#: The logging table's compressions, the default first.
LOG_CASES = ["lz4", "zstd", "none"]


def logging_best(folder: Path, n: int, duration: float, rounds: int, cases: list) -> dict:
    """The best (run, in sink, frames, bytes) of each case over ``rounds`` interleaved rounds, with
    "bare" (no log, no diagnostics) and "diagnosed" (no log) among the cases."""
    logged_run(folder, n, duration)  # warm-up
    best: dict = {}
    for _ in range(rounds):
        for key in ["bare", "diagnosed", *cases]:
            if key == "bare":
                measured = logged_run(folder, n, duration, diagnostics=False)
            elif key == "diagnosed":
                measured = logged_run(folder, n, duration)
            else:
                measured = logged_run(folder, n, duration, key)
            if key not in best or measured[0] < best[key][0]:
                best[key] = measured
    return best


def logging_overhead(folder: Path, quick: bool) -> list[str]:
    """What a log adds to a run's wall time: the same run (diagnostics on, the scene's output
    interval) without a log and with a log of each compression, interleaved and best of several
    (a shared machine varies by more than the logging costs between single runs). The time spent
    in the log sink is shown too."""
    counts = ", ".join(f"{3 if quick else rounds} rounds at {n}×{n}" for n, _, rounds in LOGGED_CLOTHS)
    lines = ["### Logging overhead (numpy, the scene's output interval: a frame every 20 steps)", "",
             "Wall time of the same run with and without a log, the best of interleaved rounds (each runs "
             f"every column once; {counts}). *log*: against the run without a log "
             "but with the per-frame diagnostics (energies, momentum) a log records; *log + diagnostics*: "
             "against the bare simulation, i.e. all that `pbmsim run` adds. *in sink*: the time inside the "
             "log sink.", "",
             "| cloth | compression | frames | bare run [s] | run with diagnostics [s] | with log [s] "
             "| log | log + diagnostics | in sink [s] | log [MB] |", "|---|---|---|---|---|---|---|---|---|---|"]
    for n, duration, rounds in LOGGED_CLOTHS:
        cases = LOG_CASES if n == 100 else LOG_CASES[:2]  # a 316×316 run is long: lz4 and zstd
        best = logging_best(folder, n, duration, 3 if quick else rounds, cases)
        bare, diagnosed = best["bare"][0], best["diagnosed"][0]
        for key in cases:
            total, in_sink, frames, size = best[key]
            lines.append(f"| {n}×{n} | {key}{' (default)' if key == LOG_CASES[0] else ''} | {frames} | {bare:.3f} | {diagnosed:.3f} | {total:.3f} | "
                         f"{(total - diagnosed) / diagnosed * 100:+.1f} % | {(total - bare) / bare * 100:+.1f} % | "
                         f"{in_sink:.3f} | {size / 1e6:.1f} |")
    return lines


def logging_ab(folder: Path, quick: bool) -> list[str]:
    """The default log's cost alone, measured more finely than in the logging table: the run
    with diagnostics and the same run with the default log, alternating for many rounds, so that
    each column's best and each round's ratio come from runs seconds apart."""
    rounds = 5 if quick else 21
    lines = [f"### Logging overhead, A/B ({rounds} rounds alternating the run with diagnostics and the same run "
             "with the default log)", "",
             "*best*: the best logged run against the best unlogged one; *median*: the median over the rounds "
             "of each round's own ratio; *in sink*: median over the rounds.", "",
             "| cloth | run with diagnostics, best [s] | with log, best [s] | log, best | log, median | in sink [s] |",
             "|---|---|---|---|---|---|"]
    shares = []
    for n, duration, _ in LOGGED_CLOTHS:
        logged_run(folder, n, duration, LOG_CASES[0])  # warm-up
        plain, logged = [], []
        for _ in range(rounds):
            plain.append(logged_run(folder, n, duration))
            logged.append(logged_run(folder, n, duration, LOG_CASES[0]))
        best_plain, best_logged = min(r[0] for r in plain), min(r[0] for r in logged)
        ratios = [b[0] / a[0] - 1 for a, b in zip(plain, logged)]
        in_sink = float(np.median([r[1] for r in logged]))
        shares.append(best_logged / best_plain - 1)
        lines.append(f"| {n}×{n} | {best_plain:.3f} | {best_logged:.3f} | {shares[-1] * 100:+.1f} % | "
                     f"{float(np.median(ratios)) * 100:+.1f} % | {in_sink:.3f} |")
    return lines + ["", doc_tables.verdict(f"the default log ≤ {LOG_SHARE * 100:g} % of a run, best against best",
                                           max(shares) <= LOG_SHARE, span([s * 100 for s in shares], "+.1f") + " %")]


def implicit_table(folder: Path, quick: bool) -> list[str]:
    from pbmsim.solvers import make_solver

    built = built_cloth(100)
    solver = make_solver("implicit_euler", built.system)
    y0 = built.system.get_state()
    steps = 3 if quick else 10

    def go():
        y = y0
        for k in range(steps):
            y = solver.step(k * 0.005, y, 0.005)

    ms = best_of(go, 3) / steps * 1e3
    stats = solver.stats()
    return ["### Implicit Euler (BW98, Jacobi-PCG), cloth 100×100, h = 5 ms (10× the scene's explicit dt)", "",
            "| ms/step | CG iterations/step |", "|---|---|",
            f"| {ms:.1f} | {stats['cg_iterations'] / stats['linear_solves']:.1f} |", "",
            doc_tables.verdict(f"≤ {IMPLICIT_MS:g} ms per step", ms <= IMPLICIT_MS, f"{ms:.1f} ms")]


def scaling_table(folder: Path, quick: bool) -> list[str]:
    sizes = (16, 23, 32, 45, 64, 90, 128, 180, 256, 316)
    rounds = 3 if quick else 7
    lines = [f"### Cost against size (numpy run loop; a slope of 1.0 is linear; best of {rounds} interleaved rounds)",
             "", "| N×N | springs | ms/step | ns/spring/step |", "|---|---|---|---|"]
    # Every size once per round, best of the rounds: a slow spell of a shared machine then slows
    # all sizes of a round alike instead of tilting the slope.
    loops, steps = {}, {}
    for n in sizes:
        m = built_cloth(n).spring_count
        steps[n] = max(4, int((2e6 if quick else 8e6) / m))
        loops[n] = run_loop(cloth_text(n), "numpy", steps[n])
    best = interleaved_best(loops, rounds)
    springs, costs = [], []
    for n in sizes:
        m, cost = loops[n].built.spring_count, best[n] / steps[n]
        springs.append(m)
        costs.append(cost)
        lines.append(f"| {n} | {m:,} | {cost * 1e3:.3f} | {cost / m * 1e9:.1f} |")
    slope = np.polyfit(np.log(springs), np.log(costs), 1)[0]
    return lines + ["", f"slope of log(time per step) against log(springs), {springs[0]:,} to {springs[-1]:,}: "
                    f"**{slope:.2f}**", "",
                    doc_tables.verdict(f"slope 1.0 ± {SLOPE_SPREAD}", abs(slope - 1.0) <= SLOPE_SPREAD, f"{slope:.2f}")]


def memory_table(folder: Path, quick: bool) -> list[str]:
    lines = ["### Peak memory (tracemalloc: every numpy and Python allocation from loading the scene to the end of "
             "the run)", "", "| cloth | backend | springs | peak [MB] | bytes per spring |", "|---|---|---|---|---|"]
    per_spring = []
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
        per_spring.append(peak / m)
        lines.append(f"| 316×316 | {backend} | {m:,} | {peak / 1e6:.1f} | {peak / m:.0f} |")
    return lines + ["", doc_tables.verdict(f"≤ {BYTES_PER_SPRING} bytes per spring at peak",
                                           max(per_spring) <= BYTES_PER_SPRING, span(per_spring, ".0f"))]


#: The tables in the order they are printed and written, each called as (folder for scratch files, quick).
TABLES = {
    "cloth": cloth_table,
    "threads": threads_table,
    "chain": chain_table,
    "frames": frames_table,
    "adaptive": adaptive_table,
    "startup": startup_table,
    "logging": logging_overhead,
    "logging_ab": logging_ab,
    "implicit": implicit_table,
    "scaling": scaling_table,
    "memory": memory_table,
}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a minute instead of several)")
    parser.add_argument("--only", choices=list(TABLES), action="append",
                        help="print only this table (repeatable); all of them by default")
    parser.add_argument("--write", action="store_true",
                        help=f"also write the tables into the generated section of docs/{DOC.name}")
    args = parser.parse_args(argv)
    print(f"machine: {doc_tables.machine()}\n", flush=True)
    stamp = doc_tables.provenance(SCRIPT, argv)
    written = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, table in TABLES.items():
            if args.only is None or name in args.only:
                lines = table(Path(tmp), args.quick)
                print("\n".join(lines) + "\n", flush=True)
                written[name] = [lines[0], "", stamp, "", *lines[2:]]
    if args.write:
        doc_tables.replace_tables(DOC, SCRIPT, written, whole=args.only is None)
        print(f"wrote {len(written)} table(s) into docs/{DOC.name}", file=sys.stderr)


if __name__ == "__main__":
    main()
