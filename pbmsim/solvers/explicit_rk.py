"""Explicit Runge–Kutta methods as Butcher tableaus, run by one generic step.

Stage i evaluates the derivative at t + c_i h (so time-dependent forces see the stage time, which
HARD_CASES S14 tests), with y + h Σ_j a_ij k_j; the step is y + h Σ_i b_i k_i.
"""

from __future__ import annotations

from dataclasses import dataclass

from pbmsim.solvers.base import FixedStepSolver


@dataclass(frozen=True)
class Tableau:
    a: tuple[tuple[float, ...], ...]  # strictly lower triangular, row i has i entries
    b: tuple[float, ...]
    c: tuple[float, ...]
    order: int

    @property
    def stages(self) -> int:
        return len(self.b)


#: Forward Euler (order 1).
EULER = Tableau(a=((),), b=(1.0,), c=(0.0,), order=1)
#: Explicit midpoint (Runge's RK2, order 2).
MIDPOINT = Tableau(a=((), (0.5,)), b=(0.0, 1.0), c=(0.0, 0.5), order=2)
#: Classic Runge–Kutta (Kutta 1901, order 4).
RK4 = Tableau(
    a=((), (0.5,), (0.0, 0.5), (0.0, 0.0, 1.0)),
    b=(1 / 6, 1 / 3, 1 / 3, 1 / 6),
    c=(0.0, 0.5, 0.5, 1.0),
    order=4,
)


class ExplicitRungeKutta(FixedStepSolver):
    tableau: Tableau

    def _step_impl(self, t, y, h):
        tab = self.tableau
        k = []
        for i in range(tab.stages):
            stage = y
            for a_ij, k_j in zip(tab.a[i], k):
                if a_ij != 0.0:
                    stage = stage + (h * a_ij) * k_j
            k.append(self.fun(t + tab.c[i] * h, stage))
        out = y.copy()
        for b_i, k_i in zip(tab.b, k):
            if b_i != 0.0:
                out += (h * b_i) * k_i
        return out


class Euler(ExplicitRungeKutta):
    name, order, tableau = "euler", 1, EULER


class Midpoint(ExplicitRungeKutta):
    name, order, tableau = "midpoint", 2, MIDPOINT


class RK4Solver(ExplicitRungeKutta):
    name, order, tableau = "rk4", 4, RK4
