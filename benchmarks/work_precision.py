"""Work-precision tables for every built-in problem and every registered solver (HARD_CASES §4).

    python benchmarks/work_precision.py                          # Markdown to stdout
    python benchmarks/work_precision.py --md wp.md --csv wp.csv  # to files (refuses to overwrite)
    python benchmarks/work_precision.py --quick                  # 3 points per sweep, a smoke run
    python benchmarks/work_precision.py --md wp.md --plot wp.png # and the PNG (pip install "pbmsim[plot]")

The same sweep as ``pbmsim bench --markdown``, every registered solver (fixed-step and adaptive),
except that the adaptive sweeps of the slow problems (``SLOW``: the stiff chain) take one rtol per
2 decades (1e-3, 1e-5, …, 1e-11) instead of one per decade; ``--full-rtols`` turns that off. This
script adds files and a progress line per point on stderr. A full run takes about 5 minutes on a
2-core machine (the stiff chain dominates): results are in docs/bench.md. Timings are noisy on a
shared machine; errors and force-evaluation counts are deterministic.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from pbmsim.bench.problems import PROBLEMS
from pbmsim.bench.report import environment, text_report, write_csv
from pbmsim.bench.sweep import COARSE_RTOLS, sweep
from pbmsim.solvers import SOLVERS

#: Problems whose adaptive sweeps run at COARSE_RTOLS (their finest points take seconds each).
SLOW = ("stiff_chain",)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--problem", action="append", choices=list(PROBLEMS), help="default: all")
    parser.add_argument("--solver", action="append", choices=list(SOLVERS), help="default: all registered")
    parser.add_argument("--quick", action="store_true", help="3 points per sweep, 1 timed repeat")
    parser.add_argument("--md", type=Path, help="write the Markdown report here instead of stdout")
    parser.add_argument("--csv", type=Path, help="also write every point here")
    parser.add_argument("--plot", type=Path, help='also draw the work-precision PNG here (pip install "pbmsim[plot]")')
    parser.add_argument("--full-rtols", action="store_true",
                        help=f"one rtol per decade for every problem, {', '.join(SLOW)} included")
    parser.add_argument("--force", action="store_true", help="overwrite existing --md/--csv/--plot files")
    args = parser.parse_args(argv)
    for path in (args.md, args.csv, args.plot):
        if path is not None and path.exists() and not args.force:
            parser.error(f"{path} exists; pass --force to overwrite it")
    if args.plot is not None:
        from pbmsim.bench.plot import PlotUnavailable, check_available

        try:
            check_available()
        except PlotUnavailable as missing:
            parser.error(str(missing))

    problems = [PROBLEMS[name] for name in (args.problem or PROBLEMS)]
    solvers = args.solver or list(SOLVERS)
    env_before = environment()
    started = time.perf_counter()

    def progress(row) -> None:
        print(f"{time.perf_counter() - started:7.1f} s  {row.problem:18s} {row.solver:17s} "
              f"{row.knob}={row.value:<10.4g} {row.note}", file=sys.stderr, flush=True)

    rtols = None if args.quick or args.full_rtols else {name: COARSE_RTOLS for name in SLOW}
    rows = sweep(problems, solvers, quick=args.quick, on_row=progress, rtols=rtols)
    env = environment()
    env["load average at start"] = env_before.get("load average (1, 5, 15 min)", "n/a")
    env["benchmark wall time"] = f"{time.perf_counter() - started:.0f} s"
    report = text_report(rows, env, problems=problems, markdown=True)
    if args.md is None:
        sys.stdout.write(report)
    else:
        args.md.write_text(report, encoding="utf-8")
    if args.csv is not None:
        with open(args.csv, "w", encoding="utf-8", newline="") as out:
            write_csv(rows, out)
    if args.plot is not None:
        from pbmsim.bench.plot import write_plot

        write_plot(rows, args.plot, force=True,
                   footer=f"{env['date']}; {env['machine']}; python {env['python']}, numpy {env['numpy']}, "
                          f"scipy {env['scipy']}; pbmsim {env['pbmsim']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
