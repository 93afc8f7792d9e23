"""Measure what a user waits for: `pbmsim run` of a small scene end to end, and the cost of one
step per solver on a 10-particle chain and on cloths of growing size.

    python benchmarks/startup_and_step.py            # prints Markdown tables

Timings are the minimum of repeated runs after a warm-up (noise on a shared machine is tens of
percent; the minimum is the most repeatable statistic). Nothing here is asserted by the tests.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

import pbmsim
from pbmsim.engine.build import build
from pbmsim.solvers import SOLVERS

CHAIN = textwrap.dedent("""\
    version: 1
    name: chain10
    dim: 3
    duration: 1.0
    solver: {method: symplectic_euler, dt: 0.001}
    output: {interval: 0.01}
    defaults: {mass: 0.1, spring: {ks: 100, kd: 0.1}}
    generators:
      - type: chain
        name: rope
        n: 10
        start: [0, 0, 0]
        end: [1, 0, 0]
        pin:
          - rope[0]
    forces:
      - {type: gravity}
    """)


def cloth(n: int) -> str:
    return textwrap.dedent(f"""\
        version: 1
        name: cloth{n}
        dim: 3
        duration: 1.0
        solver: {{method: symplectic_euler, dt: 0.001}}
        generators:
          - type: grid
            name: cloth
            nx: {n}
            ny: {n}
            origin: [0, 0, 0]
            along_i: [1, 0, 0]
            along_j: [0, 0, 1]
            shear: true
            pin:
              - cloth[0,0]
        forces:
          - {{type: gravity}}
        """)


def best_of(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        fn()
        times.append(time.perf_counter() - started)
    return min(times)


def step_cost(text: str, method: str, steps: int) -> float:
    """Seconds per solver step, timing the solver alone (no frames, no log)."""
    built = build(pbmsim.loads(text))
    solver = SOLVERS[method](built.system)
    y0 = built.system.get_state()

    def go():
        y, t = y0, 0.0
        for _ in range(steps):
            y = solver.step(t, y, 1e-3)
            t += 1e-3

    return best_of(go, 5) / steps


def startup(folder: Path) -> float:
    scene = folder / "chain10.yaml"
    scene.write_text(CHAIN)
    command = [sys.executable, "-m", "pbmsim", "run", str(scene), "-o", str(folder / "c.mcap"), "--force", "-q"]
    return best_of(lambda: subprocess.run(command, check=True), 7)


def main() -> None:
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores; Python {platform.python_version()}, numpy {np.__version__}\n")
    with tempfile.TemporaryDirectory() as tmp:
        wall = startup(Path(tmp))
    print("| measurement | value |\n|---|---|")
    print(f"| `pbmsim run` of a 10-particle chain, 1000 steps, 101 frames, whole process | {wall * 1e3:.0f} ms |\n")
    print("| solver | 10-particle chain [µs/step] | derivative evaluations per step |\n|---|---|---|")
    for method in SOLVERS:
        cost = step_cost(CHAIN, method, 2000)
        built = build(pbmsim.loads(CHAIN))
        solver = SOLVERS[method](built.system)
        y = built.system.get_state()
        for _ in range(10):
            y = solver.step(0.0, y, 1e-3)
        print(f"| {method} | {cost * 1e6:.1f} | {solver.nfev / 10:g} |")
    print("\n| cloth N×N (structural + shear) | springs | symplectic Euler [ns/spring/step] | implicit Euler [ms/step] |")
    print("|---|---|---|---|")
    for n in (32, 100):
        built = build(pbmsim.loads(cloth(n)))
        cost = step_cost(cloth(n), "symplectic_euler", 200 if n == 32 else 20)
        implicit = step_cost(cloth(n), "implicit_euler", 10 if n == 32 else 3)
        print(f"| {n} | {built.spring_count} | {cost / built.spring_count * 1e9:.0f} | {implicit * 1e3:.0f} |")


if __name__ == "__main__":
    main()
