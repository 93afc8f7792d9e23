"""The compiled backend on one thread against all of numba's threads: the run loop and, apart,
its force evaluation, on the benchmark cloths at N = 32, 100, 316.

    python benchmarks/perf_threads.py            # prints the Markdown table
    python benchmarks/perf_threads.py --quick    # fewer steps and rounds

``threads_table`` is the table for benchmarks/performance.py. Both columns run the same bits
(tests/engine/test_compiled_threads.py); only the time differs. The load average printed under
the method note says how busy the machine was: another process on a core stalls every step of
the threaded loop at its joins.
"""

from __future__ import annotations

import os
import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from pbmsim.engine.backends import compiled  # noqa: E402
from pbmsim.run.loop import RunSettings, run  # noqa: E402

import doc_tables  # noqa: E402
from perf_runs import built_cloth, interleaved_best  # noqa: E402

#: The target (the project's issue): all cores at least this many times one thread's speed.
SPEEDUP = 1.6
SIZES = (32, 100, 316)
TARGET_SIZES = (100, 316)


def loop_on(n: int, steps: int, threads: int):
    """One run of ``pbmsim.run.loop.run`` of the n×n cloth over ``steps`` steps on the compiled
    backend's ``threads`` threads, without diagnostics or log (as ``perf_runs.run_loop``)."""
    built = built_cloth(n)
    settings = RunSettings.from_scene(built, backend="compiled")
    settings = replace(settings, duration=steps * settings.dt, diagnostics=False, threads=threads)
    return lambda: run(built, settings)


def forces_on(n: int, calls: int, threads: int):
    """``calls`` evaluations of the compiled forces alone (gravity, drag, springs) on ``threads``."""
    system = built_cloth(n).system
    compiled.attach(system, "compiled", threads=threads)
    x, v = (a.copy() for a in system.split(system.get_state()))
    f = system.particle_f
    return lambda: [system.compiled.accumulate(x, v, f) for _ in range(calls)]


def threads_row(n: int, quick: bool, rounds: int, most: int) -> tuple[str, float]:
    """One row of the table, and the run loop's speed-up on all threads."""
    springs = built_cloth(n).spring_count
    # Spring-steps per timing: enough that a run's set-up (the spring order, the parts: about
    # 15 ms at 316×316) is a few percent of it, as the table is about stepping.
    steps = max(4, int((2e7 if quick else 1e8) / springs))
    best = interleaved_best({"loop 1": loop_on(n, steps, 1), f"loop {most}": loop_on(n, steps, most),
                             "forces 1": forces_on(n, steps, 1), f"forces {most}": forces_on(n, steps, most)},
                            rounds)
    us = {name: seconds / steps * 1e6 for name, seconds in best.items()}
    loop_x, forces_x = us["loop 1"] / us[f"loop {most}"], us["forces 1"] / us[f"forces {most}"]
    rest = [us[f"loop {t}"] - us[f"forces {t}"] for t in (1, most)]  # the update and the loop around it
    row = (f"| {n} | {springs:,} | {us['loop 1']:.0f} | {us[f'loop {most}']:.0f} | {loop_x:.2f} | "
           f"{us['forces 1']:.0f} | {us[f'forces {most}']:.0f} | {forces_x:.2f} | {rest[0]:.0f} | {rest[1]:.0f} |")
    return row, loop_x


def threads_table(folder: Path, quick: bool) -> list[str]:
    """The Markdown lines of the threads table (``folder`` is unused: nothing is written)."""
    most = compiled.max_threads()
    rounds = 3 if quick else 7
    load = ", ".join(f"{value:.1f}" for value in os.getloadavg())
    lines = [f"### Compiled backend, 1 thread against {most} (numba's), µs per step (lower is better)", "",
             "Run loop: `pbmsim.run.loop.run` on the compiled backend, symplectic Euler, no diagnostics or log; "
             "forces: the compiled gravity, drag and springs alone; rest: the run loop less its forces (the "
             f"update and the loop). Best of {rounds} rounds, each timing every column once in turn; same bits in "
             f"every column. Load average before: {load}.", "",
             f"| N×N | springs | run loop, 1 thread | {most} threads | × | forces, 1 thread | {most} threads | × "
             f"| rest, 1 thread | {most} threads |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    speedups = {}
    for n in SIZES:
        row, speedups[n] = threads_row(n, quick, rounds, most)
        lines.append(row)
    reached = [speedups[n] for n in TARGET_SIZES]
    value = ", ".join(f"{speedups[n]:.2f}× at {n}×{n}" for n in TARGET_SIZES) + f", {most} threads"
    lines += ["", doc_tables.verdict(f"compiled on all cores ≥ {SPEEDUP}× one thread at 100×100 and 316×316",
                                     most > 1 and min(reached) >= SPEEDUP, value)]
    return lines


def main(argv: list[str] | None = None) -> None:
    doc_tables.table_main(threads_table, __doc__.splitlines()[0], "fewer steps and rounds", argv)


if __name__ == "__main__":
    main()
