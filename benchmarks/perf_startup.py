"""Start-up of the command line, whole processes: ``pbmsim --help`` and a run of the 10-particle
chain, the imports that cost the most, and whether a heavy module is imported before a scene asks.

    python benchmarks/perf_startup.py            # prints the Markdown table
    python benchmarks/perf_startup.py --quick    # fewer repeats

Each command is timed as the best of several processes after a warm-up. Python's bytecode is
cached (in the benchmark's temporary folder, as an installed package has it); the table also
gives the times with every module compiled at each start (``PYTHONDONTWRITEBYTECODE=1``).
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import doc_tables  # noqa: E402
from perf_runs import SCENES, best_of  # noqa: E402

#: The targets (docs/performance.md, *Targets*) [s].
RUN_S, HELP_S = 0.4, 0.25
#: Modules a run of springs and gravity must not import, and what help must not.
HEAVY = ("scipy", "numba", "matplotlib")
NOT_FOR_HELP = ("numpy", "pydantic", "yaml", "mcap", "scipy")
#: Imports listed in the table.
BIGGEST = 6


def pbmsim_command() -> list[str]:
    """The ``pbmsim`` console script next to this Python, else ``python -m pbmsim``."""
    script = Path(sys.executable).with_name("pbmsim")
    return [str(script)] if script.exists() else [sys.executable, "-m", "pbmsim"]


def environment(folder: Path, *, cached: bool) -> dict[str, str]:
    """This process's environment with Python's bytecode cached under ``folder`` or not written."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONDONTWRITEBYTECODE", "PYTHONPYCACHEPREFIX")}
    if cached:
        env["PYTHONPYCACHEPREFIX"] = str(folder / "pycache")
    else:
        env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def wall(command: list[str], env: dict[str, str], cwd: Path, repeats: int) -> float:
    """Seconds of the fastest of ``repeats`` runs of ``command`` (after a warm-up)."""
    return best_of(lambda: subprocess.run(command, env=env, cwd=cwd, check=True, capture_output=True), repeats)


def import_costs(args: list[str], env: dict[str, str], cwd: Path, repeats: int) -> tuple[Counter, set[str]]:
    """Milliseconds of import per package in ``python -X importtime -m pbmsim ARGS``: the self time
    of each module (the least of ``repeats`` processes) summed by top-level package, pbmsim's by
    subpackage, so that what a package imports of another counts to that one; and every module
    imported."""
    least: dict[str, int] = {}
    for _ in range(repeats):
        result = subprocess.run([sys.executable, "-X", "importtime", "-m", "pbmsim", *args], env=env, cwd=cwd,
                                capture_output=True, text=True, check=True)
        for line in result.stderr.splitlines():
            fields = line[len("import time:"):].split("|") if line.startswith("import time:") else []
            if len(fields) == 3 and fields[0].strip().isdigit():  # not the header line
                name = fields[2].strip()
                least[name] = min(least.get(name, int(fields[0])), int(fields[0]))
    costs: Counter = Counter()
    for name, microseconds in least.items():
        parts = name.split(".")
        costs[".".join(parts[:2] if parts[0] == "pbmsim" else parts[:1])] += microseconds / 1000
    return costs, set(least)


def startup_table(folder: Path, quick: bool) -> list[str]:
    """The start-up table (Markdown lines) and its targets, measured in ``folder``."""
    repeats = 3 if quick else 7
    pbmsim = pbmsim_command()
    scene = SCENES / "chain_10.yaml"
    run_args = ["run", str(scene), "-o", str(folder / "chain.mcap"), "--force", "-q", "--duration", "0.1"]
    cached, compiled = environment(folder, cached=True), environment(folder, cached=False)
    help_s, run_s = (wall([*pbmsim, *args], cached, folder, repeats) for args in (["--help"], run_args))
    help_c, run_c = (wall([*pbmsim, *args], compiled, folder, repeats) for args in (["--help"], run_args))
    costs, run_modules = import_costs(run_args, cached, folder, repeats)
    _, help_modules = import_costs(["--help"], cached, folder, 1)
    heavy = ", ".join(m for m in HEAVY if m in run_modules) or "none"
    needless = ", ".join(m for m in NOT_FOR_HELP if m in help_modules) or "none"
    biggest = ", ".join(f"{name} {ms:.0f} ms" for name, ms in costs.most_common(BIGGEST))
    return ["### Start-up", "",
            f"Whole processes, best of {repeats} after a warm-up, Python's bytecode cached (as installed); "
            "in brackets with every module compiled at each start (PYTHONDONTWRITEBYTECODE=1).", "",
            "| measurement | value |", "|---|---|",
            f"| `pbmsim --help` | {help_s * 1e3:.0f} ms ({help_c * 1e3:.0f} ms) |",
            "| `pbmsim run benchmarks/scenes/chain_10.yaml --duration 0.1` (1000 steps, 2 frames) "
            f"| {run_s * 1e3:.0f} ms ({run_c * 1e3:.0f} ms) |",
            f"| biggest imports of that run (`-X importtime`: self times summed per package) | {biggest} |",
            f"| heavy modules ({', '.join(HEAVY)}) imported by that run | {heavy} |",
            f"| scene and log libraries ({', '.join(NOT_FOR_HELP)}) imported by `pbmsim --help` | {needless} |", "",
            doc_tables.verdict(f"`pbmsim run` of the 10-particle chain ≤ {RUN_S} s, no heavy module imported",
                               run_s <= RUN_S and heavy == "none", f"{run_s:.2f} s, {heavy}"),
            doc_tables.verdict(f"`pbmsim --help` ≤ {HELP_S} s", help_s <= HELP_S, f"{help_s:.2f} s")]


def main(argv: list[str] | None = None) -> None:
    doc_tables.table_main(startup_table, __doc__.splitlines()[0], "fewer repeats", argv)


if __name__ == "__main__":
    main()
