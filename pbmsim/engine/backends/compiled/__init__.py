"""The compiled backend: gravity, drag and springs evaluated by numba kernels, and whole runs of
symplectic Euler steps between output frames without returning to Python.

Optional (``pip install "pbmsim[fast]"``); numba is imported only when a run uses this backend.
``resolve_backend`` picks the backend of a run:

* ``numpy`` — always available;
* ``compiled`` — numba kernels; asked for without numba installed, the run falls back to numpy
  and says so;
* ``auto`` (the default) — compiled when numba is installed and the run is large enough to repay
  numba's start-up (its import, plus compiling each kernel the first time on a machine, before
  its cache holds the machine code), that is when (particles + springs) × steps exceeds
  ``AUTO_WORK``; numpy otherwise.

The compiled kernels reproduce the numpy path's arithmetic operation by operation, so both give
bit-identical logs (see ``kernels``); only the force types listed in ``COMPILED_KINDS`` are
compiled, and the others (fields, mouse springs) stay numpy objects evaluated after them.

Threads (``resolve_threads``): a large scene runs its kernels on all of numba's threads
(``NUMBA_NUM_THREADS``, by default one per core), a small one on one; ``attach(..., threads=n)``
asks for n. On several threads the kernels of ``threaded`` run, whose sums keep the sequential
order, so the bits do not depend on the thread count either.
"""

from __future__ import annotations

import importlib.util
import time
from dataclasses import dataclass

import numpy as np

BACKENDS = ("auto", "numpy", "compiled")
COMPILED_KINDS = ("gravity", "drag", "spring")
#: (particles + springs) × steps above which ``auto`` compiles: work enough that the numpy path
#: would spend several times numba's start-up from its cache on it.
AUTO_WORK = 3e7
#: [s] of work per call of the step kernel: the compiled loop returns to Python this often, so a
#: signal is honoured within about that time (the numpy path returns after every step).
CALL_SECONDS = 0.1
#: (particles + springs) × steps of the first call, before any rate is known: small, so that the
#: first call, too, returns well within ``CALL_SECONDS``.
FIRST_CALL_WORK = 1e6
#: Bounds on how the steps per call change: growth per call, and the most (the kernel counts in int64).
GROWTH = 4
MAX_CALL_STEPS = 2**40
#: Particles + springs from which a run uses all of numba's threads unless told otherwise. Each
#: step of the threaded kernels joins its threads twice, so two threads pay only once a step's
#: work is well above the cost of a join (benchmarks/perf_threads.py measures the gain by size).
THREADS_WORK = 5_000


def available() -> bool:
    """True when numba is installed (found without importing it)."""
    try:
        return importlib.util.find_spec("numba") is not None
    except (ImportError, ValueError):
        return False


def import_problem() -> str:
    """"" when the kernels import (numba itself, then their compilation from cache or anew),
    else why not: an installed numba can still refuse, e.g. when numpy is newer than it supports."""
    try:
        from pbmsim.engine.backends.compiled import kernels  # noqa: F401
    except Exception as exc:  # numba raises ImportError, but also others for broken installs
        return f"{type(exc).__name__}: {exc}".splitlines()[0]
    return ""


@dataclass(frozen=True)
class BackendChoice:
    name: str  # "numpy" | "compiled": what runs
    note: str = ""  # why a request was not honoured, for a warning


def resolve_backend(requested: str, *, particles: int, springs: int, steps: float) -> BackendChoice:
    if requested == "numpy":
        return BackendChoice("numpy")
    if not available():
        note = "" if requested == "auto" else (
            "the compiled backend needs numba, which is not installed; running on numpy "
            "(pip install \"pbmsim[fast]\")"
        )
        return BackendChoice("numpy", note)
    if requested == "compiled" or (particles + springs) * steps > AUTO_WORK:
        problem = import_problem()
        if problem:
            return BackendChoice("numpy", f"numba is installed but cannot be used ({problem}); running on numpy")
        return BackendChoice("compiled")
    return BackendChoice("numpy")


def max_threads() -> int:
    """The most threads the compiled kernels can use: numba's ``NUMBA_NUM_THREADS`` (imports numba)."""
    import numba

    return int(numba.config.NUMBA_NUM_THREADS)


def resolve_threads(requested: int | None, *, particles: int, springs: int) -> int:
    """The threads of a compiled run: ``requested`` (None: all of ``max_threads()`` when
    particles + springs ≥ ``THREADS_WORK``, else 1), at most ``max_threads()``, since numba
    starts no more. ValueError for a request below 1."""
    if requested is not None and requested < 1:
        raise ValueError(f"threads must be at least 1, not {requested}")
    most = max_threads()
    if requested is None:
        return most if particles + springs >= THREADS_WORK else 1
    return min(int(requested), most)


class CompiledForces:
    """The compiled prefix of a system's force objects: the leading gravity, drag and law
    springs, in the system's order (the order of additions is part of bit-identity)."""

    def __init__(self, system, threads: int | None = None):
        from pbmsim.engine.backends.compiled import kernels

        self.kernels = kernels
        d = system.space_dim
        self.weight = np.zeros((0, d))
        self.drag = np.zeros(0)
        empty_i, empty_f = np.zeros(0, np.int64), np.zeros(0)
        self.springs = (empty_i, empty_i, empty_f, empty_f, empty_f)
        self.damped, self.eps2 = False, 0.0
        compiled = 0
        seen = set()
        for force in system.forces:
            if force.kind not in COMPILED_KINDS or force.kind in seen or (
                force.kind == "spring" and len(force.linear_a)
            ):
                break
            seen.add(force.kind)
            if force.kind == "gravity":
                self.weight = np.ascontiguousarray(force.weight, np.float64)
            elif force.kind == "drag":
                self.drag = np.ascontiguousarray(force.k[:, 0], np.float64)
            else:
                self.springs = force.evaluation_order()  # runs' slots, then chunks: the numpy path's order
                self.damped, self.eps2 = force.law_damped, force.length_epsilon**2
            compiled += 1
        #: The force objects still evaluated by numpy, after the compiled ones.
        self.rest = list(system.forces[compiled:])
        #: True when every force of the system is compiled (whole steps can then run compiled).
        self.complete = not self.rest
        self.fixed = np.ascontiguousarray(system.particle_fixed)
        self.inv_mass = np.ascontiguousarray(system.particle_inv_mass)
        self._args = (self.weight, self.drag, *self.springs, self.damped, self.eps2)
        #: The threads the kernels run on (``resolve_threads``).
        self.threads = resolve_threads(threads, particles=system.n_particles, springs=len(self.springs[0]))
        if self.threads > 1:
            from pbmsim.engine.backends.compiled import threaded

            self.kernels = _Threaded(threaded, self.threads, system.n_particles, self.springs)
        #: Steps of the next kernel call: at first about FIRST_CALL_WORK, then from measured rates.
        self._budget = max(1, int(FIRST_CALL_WORK / (system.n_particles + len(self.springs[0]) + 1)))

    def accumulate(self, x, v, f) -> None:
        """Clear ``f`` and add the compiled forces [N] into it."""
        self.kernels.accumulate(x, v, f, *self._args)

    def symplectic_euler(self, y, t0, k, dt, target, slack, f):
        """Steps on the grid t0 + k·dt to ``target`` (see ``kernels.symplectic_euler_steps``), in
        kernel calls of about ``CALL_SECONDS`` each: between them Python runs, so Ctrl-C and
        SIGTERM are honoured within a call. The grid, not the calls, fixes every step, so the
        states are the same bits however the steps are split.

        Returns (y, t0, k, steps, bad): the last finite state and the grid it was reached on,
        the steps taken, and the non-finite state of the step after them (None if all were)."""
        y = y.copy()  # the caller's state is not modified
        total = 0
        while True:
            start, budget = y.copy(), self._budget
            began = time.perf_counter()
            steps, t0_next, k_next, ok = self.kernels.symplectic_euler_steps(
                y, t0, k, dt, target, slack, budget, self.fixed, self.inv_mass, f, *self._args)
            self._adapt(steps, time.perf_counter() - began)
            total += steps
            if not ok:
                # The steps run in place; redo the finite ones (the same arithmetic) for the last good state.
                _, t0, k, _ = self.kernels.symplectic_euler_steps(start, t0, k, dt, target, slack, steps, self.fixed,
                                                                  self.inv_mass, f, *self._args)
                return start, t0, k, total, y
            t0, k = t0_next, k_next
            if steps < budget:  # the target is reached
                return y, t0, k, total, None

    def _adapt(self, steps: int, seconds: float) -> None:
        """Steps for the next call, from this one's rate: about CALL_SECONDS of work, growing by at
        most GROWTH times a call (the first calls also compile or load the kernels)."""
        if steps < self._budget:  # a short call says little about the rate
            return
        rate = steps / max(seconds, 1e-9)  # [steps/s]
        self._budget = int(max(1, min(rate * CALL_SECONDS, self._budget * GROWTH, MAX_CALL_STEPS)))


class _Threaded:
    """The threaded kernels behind ``kernels``' calls: the same arguments, then the particles'
    parts (``threaded.partition``), on ``threads`` threads of numba's pool."""

    def __init__(self, threaded, threads: int, n: int, springs):
        import numba

        self.threaded, self.threads = threaded, threads
        self._set_threads = numba.set_num_threads  # per calling thread: set on every call
        # As many parts as threads: each thread walks one part (the bits do not depend on it).
        self.parts = threaded.partition(springs[0], springs[1], n, threads)

    def accumulate(self, *args):
        self._set_threads(self.threads)
        self.threaded.accumulate(*args, *self.parts)

    def symplectic_euler_steps(self, *args):
        self._set_threads(self.threads)
        return self.threaded.symplectic_euler_steps(*args, *self.parts)


def attach(system, backend: str, threads: int | None = None) -> None:
    """Make ``system`` evaluate its forces on ``backend`` ("numpy" or "compiled"), the compiled
    kernels on ``threads`` threads (None: ``resolve_threads``' default; ignored on numpy)."""
    system.compiled = CompiledForces(system, threads) if backend == "compiled" else None
