"""Adaptive runs against a plain ``scipy.integrate.solve_ivp`` script, side by side in one process.

    python benchmarks/perf_adaptive.py            # the table (about 2 minutes)
    python benchmarks/perf_adaptive.py --quick    # fewer networks and rounds

The problems: random spring networks (seeded: 5–60 particles in 2-D or 3-D, a random spanning
tree of springs plus random extra springs, gravity, one or two nails, light damping; written in
the project's scene format) and the reference problems (a projectile with drag, the Kepler orbit
and the spring pendulum from scenes/, the work-precision stiff chain for Radau and BDF). Each is
built once; pbmsim's run is ``pbmsim.run.loop.run(built, settings)`` with the settings of
``pbmsim.run.pipeline.settings`` (method, rtol, atol) and per-frame diagnostics off (the plain
script computes no energies). The plain script, written here, is

    solve_ivp(lambda t, y: system.derivative(t, y), (0, T), y0, method=M, rtol=rtol, atol=atol,
              t_eval=frame_times)

on the same built system (the same derivative function, so each evaluation costs the same), with
M scipy's own class (RK45, DOP853, Radau, BDF) and, for Radau and BDF, ``jac`` = the analytic
sparse Jacobian pbmsim gives them (without it scipy differentiates densely, ten times slower).
Both are timed in interleaved rounds, best of each. The fixed cost per run is pbmsim's time minus
solve_ivp's on a run so short (1 ms, frames at its start and end) that it takes one or two steps.
Nothing here is asserted by the test suite.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import pbmsim  # noqa: E402
from pbmsim.engine.time_grid import frame_times  # noqa: E402
from pbmsim.model.build import build  # noqa: E402
from pbmsim.run.loop import run  # noqa: E402
from pbmsim.run.pipeline import Overrides, settings  # noqa: E402

import doc_tables  # noqa: E402
from perf_runs import interleaved_best  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "scenes"
SCIPY_CLASS = {"rk45": "RK45", "dop853": "DOP853", "radau": "Radau", "bdf": "BDF"}
#: The targets: total time against the plain script, and the fixed cost per run [s].
TIME_RATIO, FIXED_COST = 1.1, 5e-3


@dataclass
class Case:
    """One problem: a scene text and the method and tolerances it runs at."""

    name: str
    text: str
    method: str
    rtol: float
    atol: float
    duration: float | None = None  # [s]; None: the scene's


def network_text(seed: int) -> str:
    """A random spring network: particles, springs (a spanning tree plus extra ones), gravity, nails."""
    rng = np.random.default_rng(seed)
    n, dim = int(rng.integers(5, 61)), int(rng.choice([2, 3]))
    nails = set(int(i) for i in rng.choice(n, size=int(rng.integers(1, 3)), replace=False))
    lines = ["version: 1", f"name: network_{seed}", f"dim: {dim}", "duration: 1.0",
             "solver: {method: dop853, rtol: 1e-6, atol: 1e-9}", "output: {interval: 0.02, diagnostics: false}",
             "particles:"]
    for i, x in enumerate(rng.uniform(-1.0, 1.0, (n, dim))):
        position = ", ".join(repr(float(c)) for c in x)
        tail = ", fixed: true" if i in nails else f", mass: {float(rng.uniform(0.2, 2.0))!r}"
        lines.append(f"  - {{name: p{i}, x: [{position}]{tail}}}")
    pairs = {(int(rng.integers(0, i)), i) for i in range(1, n)}
    for _ in range(n // 2):
        a, b = sorted(int(i) for i in rng.choice(n, size=2, replace=False))
        pairs.add((a, b))
    lines += ["forces:", "  - {type: gravity}"]
    for a, b in sorted(pairs):
        lines.append(f"  - {{type: spring, a: p{a}, b: p{b}, ks: {float(rng.uniform(20, 400))!r}, "
                     f"kd: {float(rng.uniform(0.0, 0.5))!r}}}")
    return "\n".join(lines) + "\n"


def cases(quick: bool) -> list[Case]:
    """The random networks (three in four DOP853 at rtol 1e-10, the rest RK45 at 1e-8), then the
    reference problems."""
    from pbmsim.tools.bench.closed_forms import chain_text

    found = []
    for seed in range(6 if quick else 24):
        method, rtol, atol = ("rk45", 1e-8, 1e-10) if seed % 4 == 3 else ("dop853", 1e-10, 1e-12)
        found.append(Case(f"network {seed}", network_text(seed), method, rtol, atol))
    example = lambda name: (EXAMPLES / f"{name}.yaml").read_text()  # noqa: E731
    found += [Case("projectile with drag (1 particle)", example("projectile_drag"), "dop853", 1e-10, 1e-12),
              Case("Kepler orbit e = 0.5", example("kepler_orbit"), "dop853", 1e-10, 1e-12),
              Case("spring pendulum", example("spring_pendulum"), "dop853", 1e-10, 1e-12),
              Case("spring pendulum", example("spring_pendulum"), "rk45", 1e-8, 1e-10),
              Case("stiff chain (30 masses)", chain_text(), "radau", 1e-6, 1e-8),
              Case("stiff chain (30 masses)", chain_text(), "bdf", 1e-6, 1e-8)]
    return found


def contenders(case: Case):
    """(pbmsim's run, the plain solve_ivp script) of one case, each a callable returning its result."""
    import scipy.integrate

    built = build(pbmsim.loads(case.text))
    chosen = settings(built, Overrides(method=case.method, rtol=case.rtol, atol=case.atol,
                                       duration=case.duration))[0]
    chosen = replace(chosen, diagnostics=False)
    system = built.system
    y0, times = system.get_state(), frame_times(chosen.duration, chosen.interval)
    extra = {"jac": system.jacobians().system_jacobian} if case.method in ("radau", "bdf") else {}

    def plain():
        return scipy.integrate.solve_ivp(lambda t, y: system.derivative(t, y), (0.0, chosen.duration), y0,
                                         method=SCIPY_CLASS[case.method], rtol=case.rtol, atol=case.atol,
                                         t_eval=times, **extra)

    return (lambda: run(built, chosen)), plain, system.n_particles, len(times)


def timed_row(case: Case, rounds: int) -> tuple[str, float, float, int, int]:
    """The table row of one case, both best times [s] and both evaluation counts."""
    ours, plain, particles, frames = contenders(case)
    results = {"pbmsim": ours(), "solve_ivp": plain()}
    best = interleaved_best({"pbmsim": ours, "solve_ivp": plain}, rounds)
    nfev, theirs = results["pbmsim"].nfev, results["solve_ivp"].nfev
    apart = float(np.abs(results["pbmsim"].state - results["solve_ivp"].y[:, -1]).max())
    row = (f"| {case.name} | {case.method} | {particles} | {case.rtol:g} | {frames} | {best['pbmsim'] * 1e3:.1f} | "
           f"{best['solve_ivp'] * 1e3:.1f} | {best['pbmsim'] / best['solve_ivp']:.2f} | {nfev} | {theirs} | "
           f"{apart:.1e} |")
    return row, best["pbmsim"], best["solve_ivp"], nfev, theirs


def fixed_costs(rounds: int) -> dict[str, float]:
    """pbmsim's time minus solve_ivp's [s] on a 1 ms run of a small, a large and a stiff problem."""
    picks = [c for c in cases(True) if c.name in ("projectile with drag (1 particle)", "network 2")]
    picks += [c for c in cases(True) if c.method == "radau"]
    found = {}
    for case in picks:
        ours, plain, _, _ = contenders(replace(case, duration=1e-3))
        best = interleaved_best({"pbmsim": ours, "solve_ivp": plain}, rounds)
        found[f"{case.name}, {case.method}"] = best["pbmsim"] - best["solve_ivp"]
    return found


def adaptive_table(folder: Path, quick: bool) -> list[str]:
    rounds = 3 if quick else 5
    lines = ["### Adaptive runs against a plain solve_ivp script (same method, rtol, atol and frame times)", "",
             "pbmsim: `pbmsim.run.loop.run` without diagnostics or log; solve_ivp: "
             "`solve_ivp(lambda t, y: system.derivative(t, y), (0, T), y0, method=M, rtol, atol, t_eval=frames)` "
             "on the same built system, with scipy's own M (for Radau and BDF `jac` = the analytic sparse Jacobian "
             f"pbmsim uses). Best of {rounds} interleaved rounds. *apart*: largest difference of the final states.",
             "", "| problem | method | particles | rtol | frames | pbmsim [ms] | solve_ivp [ms] | ratio "
             "| nfev pbmsim | nfev solve_ivp | apart |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    ours = theirs = 0.0
    explicit = [0.0, 0.0]  # RK45 and DOP853 alone: the stiff chain's long runs weigh much in the total
    ratios, more_fev = [], []
    for case in cases(quick):
        row, mine, plain, nfev, plain_nfev = timed_row(case, rounds)
        lines.append(row)
        ours, theirs = ours + mine, theirs + plain
        if case.method in ("rk45", "dop853"):
            explicit = [explicit[0] + mine, explicit[1] + plain]
        ratios.append(mine / plain)
        if nfev > plain_nfev:
            more_fev.append(f"{case.name} {case.method}: {nfev} > {plain_nfev}")
    fixed = fixed_costs(7 if quick else 21)
    total = ours / theirs
    lines += [f"| **total** | | | | | {ours * 1e3:.0f} | {theirs * 1e3:.0f} | {total:.2f} | | | |", "",
              "Fixed cost per run (1 ms runs, pbmsim minus solve_ivp): "
              + ", ".join(f"{name} {seconds * 1e3:.2f} ms" for name, seconds in fixed.items()), "",
              doc_tables.verdict(f"total time ≤ {TIME_RATIO}× solve_ivp's", total <= TIME_RATIO,
                                 f"{total:.2f}×; RK45 and DOP853 alone {explicit[0] / explicit[1]:.2f}×; "
                                 f"per problem {min(ratios):.2f}–{max(ratios):.2f}×"),
              doc_tables.verdict("force evaluations ≤ solve_ivp's on every problem", not more_fev,
                                 "; ".join(more_fev) or "every problem"),
              doc_tables.verdict(f"fixed cost per run ≤ {FIXED_COST * 1e3:g} ms", max(fixed.values()) <= FIXED_COST,
                                 f"at most {max(fixed.values()) * 1e3:.2f} ms")]
    return lines


def main(argv: list[str] | None = None) -> None:
    doc_tables.table_main(adaptive_table, __doc__.splitlines()[0], "6 networks instead of 24, 3 rounds instead of 5", argv)


if __name__ == "__main__":
    main()
