"""What portable bits cost: pbmsim's state path against the CPU-dependent calls it replaces.

    python benchmarks/portability.py            # prints the tables
    python benchmarks/portability.py --write    # and writes them to docs/portability.md

Three tables, each measured side by side in one process (best of several repeats after a warm-up):
1. the elementary functions of pbmsim.portable against numpy's ufuncs, per call;
2. pbmsim's rk45 and dop853 against scipy's RK45 and DOP853 through ``solve_ivp``;
3. the walls' fixed-order products against BLAS (``@``) on a cloth's worth of particles.
Nothing here is asserted by the test suite.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from pbmsim import portable
from pbmsim.engine.forces.base import planes_dot, rows_dot
from pbmsim.fingerprint import fingerprint
from pbmsim.solvers.portable_rk import PortableDOP853, PortableRK45

DOCS = Path(__file__).resolve().parents[1] / "docs" / "portability.md"


def best_of(fn, repeats: int = 7, inner: int = 1) -> float:
    """Seconds per call of ``fn``: the minimum over ``repeats`` of ``inner`` calls."""
    fn()
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - started) / inner)
    return min(times)


def functions_table() -> list[str]:
    rng = np.random.default_rng(1)
    cases = {
        "sin": (portable.sin, np.sin, lambda n: (rng.uniform(-10, 10, n),)),
        "exp": (portable.exp, np.exp, lambda n: (rng.uniform(-20, 20, n),)),
        "log": (portable.log, np.log, lambda n: (rng.uniform(0.01, 100, n),)),
        "power(r², −1.5)": (lambda x: portable.power(x, -1.5), lambda x: np.power(x, -1.5),
                            lambda n: (rng.uniform(0.1, 10, n),)),
        "arctan2": (portable.arctan2, np.arctan2, lambda n: (rng.normal(size=n), rng.normal(size=n))),
    }
    rows = ["| function | n | pbmsim.portable [µs] | numpy [µs] | ratio |", "|---|---|---|---|---|"]
    for name, (ours, theirs, make) in cases.items():
        for n in (1, 1000, 100_000):
            args = make(n)
            inner = 200 if n == 1 else (20 if n == 1000 else 1)
            a = best_of(lambda: ours(*args), inner=inner) * 1e6
            b = best_of(lambda: theirs(*args), inner=inner) * 1e6
            rows.append(f"| {name} | {n:,} | {a:.1f} | {b:.1f} | {a / b:.1f}× |")
    return rows


def chain(n: int):
    """dy/dt of a chain of n unit masses on springs (ks = 100, rest 1), nailed at one end."""
    def f(t, y):
        x, v = y[:n], y[n:]
        stretch = np.diff(np.concatenate([[0.0], x])) - 1.0
        force = 100.0 * stretch
        a = -force + np.concatenate([force[1:], [0.0]])
        return np.concatenate([v, a])

    return f, np.concatenate([np.arange(1, n + 1) * 1.1, np.zeros(n)])


def kepler(t, y):
    r3 = (y[0] * y[0] + y[1] * y[1]) * np.sqrt(y[0] * y[0] + y[1] * y[1])
    return np.array([y[2], y[3], -y[0] / r3, -y[1] / r3])


def solvers_table() -> list[str]:
    problems = {
        "Kepler orbit, e = 0.5, 10 periods": (kepler, np.array([0.5, 0.0, 0.0, np.sqrt(3.0)]), 20 * np.pi),
        "20-mass spring chain, 10 s": (*chain(20), 10.0),
    }
    rows = ["| problem | method | rtol | pbmsim [ms] | scipy [ms] | ratio | nfev (both) |", "|---|---|---|---|---|---|---|"]
    for label, (f, y0, end) in problems.items():
        for ours, theirs in ((PortableRK45, "RK45"), (PortableDOP853, "DOP853")):
            for rtol in (1e-6, 1e-10):
                run = lambda method: solve_ivp(f, (0.0, end), y0, method=method, rtol=rtol, atol=rtol * 1e-3)  # noqa: E731
                a, b = best_of(lambda: run(ours), repeats=5), best_of(lambda: run(theirs), repeats=5)
                nfev = {run(ours).nfev, run(theirs).nfev}
                same = nfev.pop() if len(nfev) == 1 else "differ"
                rows.append(f"| {label} | {theirs.lower()} | {rtol:g} | {a * 1e3:.1f} | {b * 1e3:.1f} | {a / b:.2f}× | {same} |")
    return rows


def walls_table() -> list[str]:
    rng = np.random.default_rng(2)
    rows = ["| particles | walls | fixed-order products [µs] | BLAS `@` [µs] | ratio |", "|---|---|---|---|---|"]
    for n in (10, 1024, 100_000):
        x = rng.normal(size=(n, 3))
        normals = rng.normal(size=(4, 3))
        a = best_of(lambda: planes_dot(normals, x), inner=50) * 1e6
        b = best_of(lambda: normals @ x.T, inner=50) * 1e6
        rows.append(f"| {n:,} | 4 (distances) | {a:.1f} | {b:.1f} | {a / b:.1f}× |")
        a = best_of(lambda: rows_dot(x, normals[0]), inner=50) * 1e6
        b = best_of(lambda: x @ normals[0], inner=50) * 1e6
        rows.append(f"| {n:,} | 1 (normal parts) | {a:.1f} | {b:.1f} | {a / b:.1f}× |")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"also write the tables to {DOCS.name} in docs/")
    args = parser.parse_args()
    where = fingerprint()
    lines = [
        "# What portable bits cost",
        "",
        "Written by `python benchmarks/portability.py --write`: pbmsim's state path (docs/scene-format.md,",
        "*Portable results*) against the CPU-dependent calls it replaces, side by side in one process,",
        "best of several repeats. Machine: " + f"{where['cpu']} ({platform.machine()}), numpy {where['numpy']}, "
        f"scipy {where['scipy']}, BLAS {where['blas']}.",
        "",
        "## Elementary functions, per call",
        "",
        *functions_table(),
        "",
        "## Adaptive solvers through `solve_ivp` (same steps, same derivative evaluations)",
        "",
        *solvers_table(),
        "",
        "## Wall products",
        "",
        *walls_table(),
        "",
    ]
    text = "\n".join(lines)
    print(text)
    if args.write:
        DOCS.write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
