"""Solvers by name.

``SOLVERS[name]`` is the class; ``make_solver(name, system, ...)`` builds one with what it needs:
fixed-step methods (``FIXED_STEP``) take nothing more (the run loop passes dt to every step),
adaptive ones (``ADAPTIVE``) take rtol/atol and, for Radau and BDF, the analytic sparse Jacobian.
Heavy modules (scipy) are imported only when a scene asks for a method that needs them.
"""

from __future__ import annotations

from pbmsim.solvers.base import FixedStepSolver
from pbmsim.solvers.explicit_rk import Euler, Midpoint, RK4Solver
from pbmsim.solvers.symplectic import SymplecticEuler, VelocityVerlet

FIXED_STEP = ("euler", "midpoint", "rk4", "symplectic_euler", "verlet", "implicit_euler")
ADAPTIVE = ("rk45", "dop853", "radau", "bdf")
NEEDS_JACOBIAN = ("radau", "bdf")
#: Methods whose bits may differ between CPUs, and why (every other method gives the same bits on
#: every x86-64 CPU: docs/scene-format.md, "Portable results").
NOT_BIT_PORTABLE = {
    "radau": "radau solves its Newton systems with scipy's LU factorizations (LAPACK and SuperLU over BLAS)",
    "bdf": "bdf solves its Newton systems with scipy's LU factorizations (LAPACK and SuperLU over BLAS)",
}


class _Registry(dict):
    """name → solver class; the implicit and adaptive classes are imported on first use."""

    def __missing__(self, name):
        if name == "implicit_euler":
            from pbmsim.solvers.implicit import ImplicitEuler

            self[name] = ImplicitEuler
        elif name in ADAPTIVE:
            from pbmsim.solvers.adaptive import ADAPTIVE_SOLVERS

            self[name] = ADAPTIVE_SOLVERS[name]
        else:
            raise KeyError(name)
        return self[name]

    def __contains__(self, name):
        return name in FIXED_STEP or name in ADAPTIVE

    def __iter__(self):
        return iter(FIXED_STEP + ADAPTIVE)

    def keys(self):
        return list(FIXED_STEP + ADAPTIVE)


SOLVERS: dict[str, type] = _Registry(
    {cls.name: cls for cls in (Euler, Midpoint, RK4Solver, SymplecticEuler, VelocityVerlet)}
)


def is_adaptive(name: str) -> bool:
    return name in ADAPTIVE


def make_solver(name: str, system, *, rtol: float = 1e-6, atol: float = 1e-9, max_step: float | None = None,
                t_bound: float | None = None):
    """A ready solver for ``system``."""
    cls = SOLVERS[name]
    if not is_adaptive(name):
        return cls(system)
    jacobian = None
    if name in NEEDS_JACOBIAN:
        from pbmsim.engine.jacobians import JacobianAssembler

        jacobian = JacobianAssembler(system).system_jacobian
    options = {"max_step": max_step} if max_step is not None else {}
    solver = cls(system, rtol=rtol, atol=atol, jacobian=jacobian, **options)
    if t_bound is not None:
        solver.t_bound = t_bound
    return solver


__all__ = ["SOLVERS", "FIXED_STEP", "ADAPTIVE", "NOT_BIT_PORTABLE", "FixedStepSolver", "make_solver", "is_adaptive"]
