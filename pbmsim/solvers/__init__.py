"""Solvers by name: one table, ``METHODS``, from which everything else here is derived (the
scene format's list of methods, the command line's choices, which methods are adaptive or need
a Jacobian, and which are not bit-portable).

``SOLVERS[name]`` is the class; ``make_solver(name, system, ...)`` builds one with what it needs:
fixed-step methods take nothing more (the run loop passes dt to every step), adaptive ones take
rtol/atol and, for Radau and BDF, the analytic sparse Jacobian the system offers
(``system.jacobians()``, the documented extension of the solver contract in ``base``). A class
is imported when a scene first asks for its method, so scipy is loaded only for those that use it.

Solvers see only the system contract: nothing here imports the engine.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass


@dataclass(frozen=True)
class Method:
    """One integration method: its scene name, whether it takes ``dt`` (``fixed``) or rtol/atol
    (``adaptive``), its nominal order, whether it needs the force Jacobian, where its class lives,
    and, when its bits may differ between CPUs, why (every other method gives the same bits on
    every x86-64 CPU: docs/scene-format.md, "Portable results")."""

    name: str
    kind: str
    order: int
    needs_jacobian: bool
    module: str
    cls: str
    not_bit_portable: str = ""


_LU = "solves its Newton systems with scipy's LU factorizations (LAPACK and SuperLU over BLAS)"

METHODS = (
    Method("euler", "fixed", 1, False, "pbmsim.solvers.explicit_rk", "Euler"),
    Method("midpoint", "fixed", 2, False, "pbmsim.solvers.explicit_rk", "Midpoint"),
    Method("rk4", "fixed", 4, False, "pbmsim.solvers.explicit_rk", "RK4Solver"),
    Method("symplectic_euler", "fixed", 1, False, "pbmsim.solvers.symplectic", "SymplecticEuler"),
    Method("verlet", "fixed", 2, False, "pbmsim.solvers.symplectic", "VelocityVerlet"),
    Method("implicit_euler", "fixed", 1, True, "pbmsim.solvers.implicit", "ImplicitEuler"),
    Method("rk45", "adaptive", 5, False, "pbmsim.solvers.adaptive", "RK45Solver"),
    Method("dop853", "adaptive", 8, False, "pbmsim.solvers.adaptive", "DOP853Solver"),
    Method("radau", "adaptive", 5, True, "pbmsim.solvers.adaptive", "RadauSolver", f"radau {_LU}"),
    Method("bdf", "adaptive", 5, True, "pbmsim.solvers.adaptive", "BDFSolver", f"bdf {_LU}"),
)
BY_NAME = {m.name: m for m in METHODS}

METHOD_NAMES = tuple(m.name for m in METHODS)
FIXED_STEP = tuple(m.name for m in METHODS if m.kind == "fixed")
ADAPTIVE = tuple(m.name for m in METHODS if m.kind == "adaptive")
NEEDS_JACOBIAN = tuple(m.name for m in METHODS if m.needs_jacobian and m.kind == "adaptive")
NOT_BIT_PORTABLE = {m.name: m.not_bit_portable for m in METHODS if m.not_bit_portable}


class _Classes(dict):
    """name → solver class, each imported on first use."""

    def __missing__(self, name):
        method = BY_NAME[name]  # KeyError for an unknown name
        self[name] = getattr(importlib.import_module(method.module), method.cls)
        return self[name]

    def __contains__(self, name):
        return name in BY_NAME

    def __iter__(self):
        return iter(METHOD_NAMES)

    def keys(self):
        return list(METHOD_NAMES)


SOLVERS: dict[str, type] = _Classes()


def is_adaptive(name: str) -> bool:
    return BY_NAME[name].kind == "adaptive" if name in BY_NAME else False


def make_solver(name: str, system, *, rtol: float = 1e-6, atol: float = 1e-9, max_step: float | None = None,
                t_bound: float | None = None, keep_dense: bool = True):
    """A ready solver for ``system``; an adaptive one builds the interpolant of every internal
    step only with ``keep_dense`` (for collisions between steps), else only where a call lands."""
    cls = SOLVERS[name]
    if not is_adaptive(name):
        return cls(system)
    jacobian = system.jacobians().system_jacobian if name in NEEDS_JACOBIAN else None
    options = {"max_step": max_step} if max_step is not None else {}
    solver = cls(system, rtol=rtol, atol=atol, jacobian=jacobian, keep_dense=keep_dense, **options)
    if t_bound is not None:
        solver.t_bound = t_bound
    return solver


__all__ = ["METHODS", "METHOD_NAMES", "SOLVERS", "FIXED_STEP", "ADAPTIVE", "NOT_BIT_PORTABLE", "make_solver",
           "is_adaptive"]
