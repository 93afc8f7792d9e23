"""Solvers by name: ``SOLVERS[method](system)`` makes one."""

from __future__ import annotations

from pbmsim.solvers.base import FixedStepSolver
from pbmsim.solvers.explicit_rk import Euler, Midpoint, RK4Solver
from pbmsim.solvers.symplectic import SymplecticEuler, VelocityVerlet

SOLVERS: dict[str, type[FixedStepSolver]] = {
    cls.name: cls for cls in (Euler, Midpoint, RK4Solver, SymplecticEuler, VelocityVerlet)
}

__all__ = ["SOLVERS", "FixedStepSolver"]
