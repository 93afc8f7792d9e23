"""Work-precision tables for every built-in problem and every registered solver (HARD_CASES §4).

    python benchmarks/work_precision.py                          # Markdown to stdout
    python benchmarks/work_precision.py --write                  # and its tables into docs/bench.md
    python benchmarks/work_precision.py --md wp.md --csv wp.csv  # to files (refuses to overwrite)
    python benchmarks/work_precision.py --quick                  # 3 points per sweep, a smoke run
    python benchmarks/work_precision.py --md wp.md --plot wp.png # and the PNG (pip install "pbmsim[plot]")

The same sweep as ``pbmsim bench --markdown``, every registered solver (fixed-step and adaptive),
except that the adaptive sweeps of the slow problems (``SLOW``: the stiff chain) take one rtol per
2 decades (1e-3, 1e-5, …, 1e-11) instead of one per decade; ``--full-rtols`` turns that off. This
script adds files and a progress line per point on stderr. A full run takes about 5 minutes on a
2-core machine (the stiff chain dominates). Errors and force-evaluation counts are deterministic;
wall times depend on the machine and on what else it runs.

``--write`` replaces the generated section of docs/bench.md (benchmarks/doc_tables.py) with the
cheapest solver per target, the cost of every solver to reach each target, the Pareto front and
the observed orders of this run, headed by machine, versions, date and command; every point is
in the ``--md`` report and the ``--csv`` file.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from pbmsim.solvers import SOLVERS  # noqa: E402
from pbmsim.tools.bench import report  # noqa: E402
from pbmsim.tools.bench.problems import PROBLEMS  # noqa: E402
from pbmsim.tools.bench.sweep import COARSE_RTOLS, sweep  # noqa: E402

import doc_tables  # noqa: E402

#: Problems whose adaptive sweeps run at COARSE_RTOLS (their finest points take seconds each).
SLOW = ("stiff_chain",)
SCRIPT = "benchmarks/work_precision.py"
DOC = doc_tables.doc_path("bench.md")


def cheapest_table(rows) -> list[str]:
    """Per problem and target, the solver(s) with the least wall time and the fewest force
    evaluations, with that cost (``<=``: already met at the sweep's cheapest setting)."""
    found = report.costs(rows)
    best = report.cheapest(found, len(report.TARGETS))
    order = list(dict.fromkeys(s for _, s in found))
    header = ["problem"] + [f"{report.target_label(t)}: {kind}" for t in report.TARGETS
                            for kind in ("least time", "fewest fe")]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for problem in dict.fromkeys(p for p, _ in found):
        cells = [problem]
        for k in range(len(report.TARGETS)):
            for column in (1, 2):
                solvers = sorted(best.get((problem, k, column), ()), key=order.index)
                if not solvers:
                    cells.append("not reached")
                    continue
                qualifier, seconds, nfev = found[problem, solvers[0]][k]
                value = f"{seconds * 1e3:.2f} ms" if column == 1 else f"{nfev:.0f}"
                cells.append(f"{', '.join(solvers)} {'<= ' if qualifier else ''}{value}")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def doc_tables_of(rows, env: dict[str, str], argv: list[str] | None) -> list[str]:
    """The generated section of docs/bench.md: provenance, then the four tables."""
    star = report.MARK
    return [
        doc_tables.provenance(SCRIPT, argv),
        f"Load average at the start {env['load average at start']}; the run took {env['benchmark wall time']}.",
        "",
        "### Cost to reach a target L2 error: the cheapest solver",
        "",
        *cheapest_table(rows),
        "",
        f"### Cost to reach a target L2 error, every solver (`{star}` = cheapest of the problem, in that column)",
        "",
        report.costs_table(rows, markdown=True),
        "",
        "### Pareto front (per problem, fastest first)",
        "",
        report.front_table(rows, markdown=True),
        "",
        "### Observed order (L2 over frames / final time; finest 4 points above the error floor)",
        "",
        report.orders_table(rows, markdown=True),
    ]


def parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--problem", action="append", choices=list(PROBLEMS), help="default: all")
    parser.add_argument("--solver", action="append", choices=list(SOLVERS), help="default: all registered")
    parser.add_argument("--quick", action="store_true", help="3 points per sweep, 1 timed repeat")
    parser.add_argument("--md", type=Path, help="write the Markdown report here instead of stdout")
    parser.add_argument("--csv", type=Path, help="also write every point here")
    parser.add_argument("--plot", type=Path, help='also draw the work-precision PNG here (pip install "pbmsim[plot]")')
    parser.add_argument("--write", action="store_true",
                        help=f"also write the summary tables into the generated section of docs/{DOC.name}")
    parser.add_argument("--full-rtols", action="store_true",
                        help=f"one rtol per decade for every problem, {', '.join(SLOW)} included")
    parser.add_argument("--force", action="store_true", help="overwrite existing --md/--csv/--plot files")
    args = parser.parse_args(argv)
    for path in (args.md, args.csv, args.plot):
        if path is not None and path.exists() and not args.force:
            parser.error(f"{path} exists; pass --force to overwrite it")
    if args.plot is not None:
        from pbmsim.tools.bench.plot import PlotUnavailable, check_available

        try:
            check_available()
        except PlotUnavailable as missing:
            parser.error(str(missing))
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    problems = [PROBLEMS[name] for name in (args.problem or PROBLEMS)]
    solvers = args.solver or list(SOLVERS)
    env_before = report.environment()
    started = time.perf_counter()

    def progress(row) -> None:
        print(f"{time.perf_counter() - started:7.1f} s  {row.problem:18s} {row.solver:17s} "
              f"{row.knob}={row.value:<10.4g} {row.note}", file=sys.stderr, flush=True)

    rtols = None if args.quick or args.full_rtols else {name: COARSE_RTOLS for name in SLOW}
    rows = sweep(problems, solvers, quick=args.quick, on_row=progress, rtols=rtols)
    env = report.environment()
    env["load average at start"] = env_before.get("load average (1, 5, 15 min)", "n/a")
    env["benchmark wall time"] = f"{time.perf_counter() - started:.0f} s"
    text = report.text_report(rows, env, problems=problems, markdown=True)
    if args.md is None:
        sys.stdout.write(text)
    else:
        args.md.write_text(text, encoding="utf-8")
    if args.csv is not None:
        with open(args.csv, "w", encoding="utf-8", newline="") as out:
            report.write_csv(rows, out)
    if args.plot is not None:
        from pbmsim.tools.bench.plot import write_plot

        write_plot(rows, args.plot, force=True,
                   footer=f"{env['date']}; {env['machine']}; python {env['python']}, numpy {env['numpy']}, "
                          f"scipy {env['scipy']}; pbmsim {env['pbmsim']}")
    if args.write:
        doc_tables.replace_tables(DOC, SCRIPT, {"work-precision": doc_tables_of(rows, env, argv)}, whole=True)
        print(f"wrote the tables into docs/{DOC.name}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
