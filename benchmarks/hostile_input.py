"""How fast, and in how much memory, pbmsim refuses hostile input at each of its limits.

    python benchmarks/hostile_input.py            # prints a Markdown table (about a minute)
    python benchmarks/hostile_input.py --quick    # one timing per case instead of the best of 3

Each case is a file made in a temporary directory and refused in a fresh Python process that
has already imported pbmsim: "refused in" is the time of ``pbmsim.load`` + ``build`` (and, for the
stiff scene, the run) until the error, the best of 3; "memory" is how much the process's peak
resident size grew while refusing (``ru_maxrss``). "validate" is the wall time of a whole
``pbmsim validate FILE`` (``pbmsim run`` for the stiff scene), interpreter start included, as a
user waits for it. Every case must end in one clear message, never a traceback; the script
fails if one does not. Nothing here is asserted by the tests (docs/limits.md has the table).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

from pbmsim.limits import DEFAULT_LIMITS as L

HEAD = "version: 1\nname: hostile\ndim: 2\nduration: 1.0\nsolver: {method: rk4, dt: 0.01}\noutput: {interval: 0.1}\n"
ONE = HEAD + "particles:\n  - {name: a, x: [0, 0]}\n"


def _fill(prefix: str, unit: str, suffix: str, size: int) -> str:
    """``prefix + unit * k + suffix`` as long as possible within ``size`` bytes."""
    return prefix + unit * ((size - len(prefix) - len(suffix)) // len(unit)) + suffix


STIFF = textwrap.dedent("""\
    version: 1
    name: stiff
    dim: 2
    duration: 1.0
    solver: {method: rk45}
    output: {interval: 0.1}
    particles:
      - {name: a, x: [0, 0], fixed: true}
      - {name: b, x: [1, 0.1]}
    forces:
      - {type: gravity}
      - {type: spring, a: a, b: b, kd: 1e12}
    """)


def cases(folder: Path) -> list[tuple[str, str, str, Path]]:
    """(case, input, limit it hits, path) of every hostile input, written into ``folder``."""
    under = L.file_bytes - 64  # just under the byte limit
    made = []

    def text(name: str, what: str, limit: str, content: str | bytes) -> None:
        path = folder / f"{name}.yaml"
        (path.write_bytes if isinstance(content, bytes) else path.write_text)(content)
        made.append((name, what, limit, path))

    big = folder / "1GB.yaml"
    with big.open("wb") as f:
        f.truncate(1 << 30)  # sparse: takes no disk space
    made.append(("1 GB file", "a sparse file of 1 GiB", "file_bytes", big))
    text("flow list", f"`a: [0,0,0,…]` of {under:,} bytes", "yaml_nodes", _fill("a: [", "0,", "0]\n", under))
    text("block list", f"`- 0` lines, {under:,} bytes", "yaml_nodes", _fill("a:\n", "- 0\n", "", under))
    text("mapping", f"`kNNNNNN: 0` lines, {under:,} bytes", "yaml_nodes",
         "".join(f"k{i:07d}: 0\n" for i in range(under // 12)))
    text("anchors", "an anchor on every list item", "yaml_nodes",
         "a: [" + ",".join(f"&a{i} 0" for i in range(under // 12)) + "]\n")
    laughs = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    laughs += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 10)]
    text("alias bomb", "10 levels of 10 aliases (10^10 nodes)", "yaml_aliases", "\n".join(laughs) + "\n")
    text("deep nesting", f"`[[[[…` of {under:,} bytes", "yaml_depth", _fill("a: ", "[", "", under))
    text("one huge string", f"a description of {under - 200:,} characters", "(description: 10,000 characters)",
         _fill(ONE + "description: '", "x", "'\n", under))
    text("comments", f"{under:,} bytes of comments", "(an empty scene)", _fill("", "#" * 79 + "\n", "", under))
    text("binary garbage", f"{under:,} random bytes", "(not UTF-8)", os.urandom(under))
    _size_cases(text, under)
    fifo = folder / "fifo.yaml"
    if hasattr(os, "mkfifo"):
        os.mkfifo(fifo)
        made.append(("FIFO", "a named pipe nobody writes to", "(not a regular file)", fifo))
    made.append(("directory", "a directory given as the scene", "(not a regular file)", folder))
    return made


def _size_cases(text, under: int) -> None:
    """The cases past the limits on what a scene makes: particles, springs, events, selections,
    expressions, frames and adaptive steps."""
    text("huge chain", "a chain of 10^12 particles", "particles", ONE + (
        "generators:\n  - {type: chain, name: r, n: 1000000000000, start: [0, 0], end: [1, 0]}\n"))
    text("huge grid springs", "a 1400 × 1400 grid (11.7 million springs)", "springs", ONE.replace(
        "particles:\n  - {name: a, x: [0, 0]}\n", "") + (
        "generators:\n  - {type: grid, name: c, nx: 1400, ny: 1400, origin: [0, 0], along_i: [1, 0], along_j: [0, 1],"
        " shear: true, bend: true}\n"))
    text("many events", f"{L.events + 1:,} events", "events", ONE + "events:\n" + "".join(
        f"  - {{kind: nail, at: {i / 1e5!r}, particle: a}}\n" for i in range(L.events + 1)))
    text("many selections", "a 100,000-chain under a force selecting `*` 600 times", "selected", HEAD + (
        "generators:\n  - {type: chain, name: r, n: 100000, start: [0, 0], end: [1, 0]}\n"
        "forces:\n  - {type: drag, k: 1, applies_to: [" + ", ".join(["'*'"] * 600) + "]}\n"))
    text("long expression", f"an expression of {under // 2:,} characters", "expression_chars", ONE + (
        "forces:\n  - {type: field, kind: expression, fx: '" + "x+" * (under // 4) + "x'}\n"))
    text("many frames", "duration 1e9 s with a frame every 1e-6 s", "frames",
         ONE.replace("duration: 1.0", "duration: 1.0e9").replace("interval: 0.1", "interval: 1.0e-6"))
    text("stiff scene (run)", "rk45 on a spring with kd = 1e12", "adaptive_steps", STIFF)


CHILD = """
import json, resource, sys, time
import pbmsim
from pbmsim.model.build import build
from pbmsim.errors import SimulationFailure, UserError
import pbmsim.engine.system, pbmsim.model.forces_build, pbmsim.model.timeline, pbmsim.engine.walls  # noqa
path, run = sys.argv[1], sys.argv[2] == "run"
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
started = time.perf_counter()
try:
    built = build(pbmsim.load(path))
    if run:
        pbmsim.simulate(built)
    message = "ACCEPTED"
except UserError as error:  # "file:line:col: message": the message
    message = str(error.problems[0]).split(": ", 1)[-1]
except SimulationFailure as error:
    message = error.reason
seconds = time.perf_counter() - started
grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
print(json.dumps({"seconds": seconds, "grown_kib": grown, "message": message}))
"""


def refuse(path: Path, *, run: bool) -> dict:
    done = subprocess.run([sys.executable, "-c", CHILD, str(path), "run" if run else "load"],
                          capture_output=True, text=True, timeout=600)
    if done.returncode != 0 or "Traceback" in done.stderr:
        raise SystemExit(f"{path}: not refused cleanly:\n{done.stderr}")
    result = json.loads(done.stdout)
    if result["message"] == "ACCEPTED":
        raise SystemExit(f"{path}: accepted, but it is hostile")
    return result


def whole_command(path: Path, *, run: bool, folder: Path) -> float:
    import time

    command = ["run", str(path), "-q", "-o", str(folder / "out.mcap"), "--force"] if run else ["validate", str(path)]
    started = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "pbmsim", *command], capture_output=True, text=True, timeout=600)
    seconds = time.perf_counter() - started
    if done.returncode not in (2, 3) or "Traceback" in done.stderr or done.stderr.count("\n") != 1:
        raise SystemExit(f"{path}: `pbmsim {command[0]}` did not refuse with one line:\n{done.stderr}")
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one timing per case")
    args = parser.parse_args()
    repeats = 1 if args.quick else 3
    print(f"Defaults: {', '.join(f'{name} = {value:,}' for name, value in L.items())}.\n")
    print(f"Python {platform.python_version()} on {platform.machine()}, {os.cpu_count()} cores.\n")
    print("| case | input | limit | refused in [s] | memory [MiB] | `pbmsim validate` [s] | message |")
    print("|---|---|---|---:|---:|---:|---|")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "cases"
        folder.mkdir()
        for name, what, limit, path in cases(folder):
            run = name.endswith("(run)")
            results = [refuse(path, run=run) for _ in range(repeats)]
            best = min(r["seconds"] for r in results)
            memory = max(r["grown_kib"] for r in results) / 1024
            wall = min(whole_command(path, run=run, folder=Path(tmp)) for _ in range(repeats))
            message = results[0]["message"]
            short = (message if len(message) <= 70 else message[:69] + "…").replace("|", "\\|")
            shown = limit if limit.startswith("(") else f"`{limit}`"
            print(f"| {name} | {what} | {shown} | {best:.3f} | {memory:.1f} | {wall:.2f} | {short} |", flush=True)


if __name__ == "__main__":
    main()
