"""The contract between a solver and a particle system (the notes' solver interface).

A fixed-step solver

1. is built with a system offering ``dim``, ``get_state``, ``set_state`` and
   ``derivative(t, y) → dy/dt`` (see ``pbmsim.engine.system``), and nothing else of it — except
   the documented x/v split (``split``, ``acceleration``) that symplectic methods use;
2. advances a state with ``step(t, y, h) → y_new`` (a new array; ``y`` is not modified) from time
   ``t`` [s] by ``h`` [s];
3. counts every derivative evaluation in ``nfev`` (as scipy's ``OdeSolver`` does), whichever
   system method it went through;
4. keeps no state across steps that a discontinuity could invalidate, except through ``reset()``,
   which the run loop calls after anything changes the state from outside;
5. may name, with ``screened(y_new)``, a part of a step's result that is finite only if all of
   it is: the run loop's finiteness screen then reads only that part.

Implicit solvers (implicit Euler, Radau, BDF) also use ``system.jacobians()``: the forces'
Jacobians ∂f/∂x and ∂f/∂v as sparse matrices (``fill(t, x, v)``, ``system_jacobian(t, y)``).
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np


def grid_step(t0: float, k: int, dt: float, target: float, slack: float):
    """The next fixed step towards ``target`` [s] on the grid t0 + k·dt [s], as
    (t, h, t0', k'): its start t, its length h, and the grid after it; None once ``target`` is
    reached (within slack·dt). SimulationFailure if the next grid time does not come after t (dt
    below the resolution of t).

    Every step is a whole dt and starts at t0 + k·dt (by multiplication, so no error accumulates
    and the steps do not depend on the frames), except a last step to a target that is not on the
    grid: it is shortened to land there, and the grid starts again from the target."""
    t = t0 + k * dt
    if t >= target - slack * dt:
        return None
    after = t0 + (k + 1) * dt
    if not after > t:  # below the resolution of t: the run would never end
        from pbmsim.errors import SimulationFailure

        reason = (f"time no longer advances: at t = {t:.9g} s a step of {dt:g} s is below the resolution of t "
                  f"({math.ulp(t):g} s); make the step longer or the duration shorter")
        raise SimulationFailure(reason=reason, time=t)
    if after <= target + slack * dt:
        return t, dt, t0, k + 1
    return t, target - t, target, 0


def non_finite(y_new: np.ndarray, screened: np.ndarray) -> bool:
    """Whether a step's result ``y_new`` has a non-finite entry, given ``screened``, the part of
    it that is finite only if all of it is (``FixedStepSolver.screened``). A sum is a cheap
    screen; it is confirmed element-wise only when it trips. (Not y·y: BLAS runs a long dot on
    threads that stall when the other core is busy; and np.add.reduce, not y.sum(), which goes
    through a Python wrapper.)"""
    return not math.isfinite(np.add.reduce(screened, axis=None)) and not np.isfinite(y_new).all()


class FixedStepSolver:
    name: ClassVar[str]
    #: Nominal order of accuracy (the observed order is tested against it).
    order: ClassVar[int]
    #: ``advance(t0, k, y, dt, target, slack)``: every step to ``target`` in one call, for solvers
    #: that can (symplectic Euler); None for the others, which the run loop steps one by one.
    advance: ClassVar = None

    def __init__(self, system):
        self.system = system
        self.nfev = 0
        self.steps = 0

    def fun(self, t: float, y: np.ndarray) -> np.ndarray:
        """dy/dt = [v, f/m], counted."""
        self.nfev += 1
        return self.system.derivative(t, y)

    def acceleration(self, t: float, y: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Only the f/m half of the derivative, counted as one evaluation (into ``out`` if given)."""
        self.nfev += 1
        return self.system.acceleration(t, y, out)

    def step(self, t: float, y: np.ndarray, h: float) -> np.ndarray:
        self.steps += 1
        return self._step_impl(t, y, h)

    def _step_impl(self, t: float, y: np.ndarray, h: float) -> np.ndarray:
        raise NotImplementedError

    def reset(self) -> None:
        """Forget anything carried from the previous step (the state was changed from outside)."""

    def screened(self, y_new: np.ndarray) -> np.ndarray:
        """The part of ``y_new`` (a result of ``step``) that is finite only if all of it is."""
        return y_new

    def stats(self) -> dict[str, int]:
        return {"steps": self.steps, "nfev": self.nfev}
