"""Linearized backward Euler of Baraff & Witkin 1998, solved by preconditioned conjugate gradients.

One step from (x₀, v₀) at time t with step h [s] (HARD_CASES §2.1):

    (M − h D − h² K) Δv = h (f₀ + h K v₀),   v⁺ = v₀ + Δv,   x⁺ = x₀ + h v⁺

with f₀ = M a(t + h, x₀, v₀) the force [N] the system's ``acceleration`` gives (walls' contact
forces included, counted as one evaluation) and K = ∂f/∂x, D = ∂f/∂v from the system's
``jacobians()`` in its definite form at t + h, so the matrix is symmetric positive definite. This is one Newton
step of backward Euler, v⁺ = v₀ + h M⁻¹ f(t + h, x⁺, v⁺), per time step: time-dependent forces
(a mouse spring's moving target, wind) are taken at the step's end, so a spring dragged at
constant velocity u settles at the exact lag (−c u/ks with drag c), not one step behind. A- and
L-stable, first order, and it damps an undamped mode's energy by 1/(1 + (hω)²) per step. Contact
forces enter f₀ only (their Jacobian is taken as zero).

Inner products are sums of products in numpy's fixed pairwise order and the matrix products
scipy.sparse's plain loops, so a step gives the same bits on every x86-64 CPU (BLAS would not).

Nails are filtered as in BW98: Δv = 0 on them. Their rows and columns of K and D are zero and
the right-hand side is zero there, so CG's iterates stay exactly zero on nailed DOFs on their own.
"""

from __future__ import annotations

import math

import numpy as np

from pbmsim.errors import SimulationFailure
from pbmsim.solvers.base import FixedStepSolver


class ImplicitEuler(FixedStepSolver):
    """BW98 linearized implicit Euler (order 1) with Jacobi-preconditioned conjugate gradients.

    ``rtol``: CG stops when the residual's 2-norm ‖b − AΔv‖ ≤ rtol·‖b‖ (b the right-hand side,
    units of momentum [kg·m/s]); 1e-10 leaves the solve error far below the method's O(h²) local
    error. ``max_iterations``: CG's limit, 10× the number of free DOFs by default (exact
    arithmetic needs at most that number once); past it the step fails with SimulationFailure."""

    name, order = "implicit_euler", 1

    def __init__(self, system, *, rtol: float = 1e-10, max_iterations: int | None = None):
        super().__init__(system)
        self.jacobians = system.jacobians()  # the contract's extension for implicit solvers
        d = system.space_dim
        free = np.repeat(~system.particle_fixed, d)
        self.rtol = rtol
        self.max_iterations = max_iterations if max_iterations is not None else max(10, 10 * int(free.sum()))
        #: Mass per DOF [kg]; a nail keeps its given mass here, so A's diagonal stays positive.
        self._mass = np.repeat(system.particle_mass, d)
        self._A = self.jacobians.K.copy()
        self._diagonal_pos = self.jacobians.diagonal_pos.ravel()
        self.njev = 0
        self.linear_solves = 0
        self.cg_iterations = 0

    def _step_impl(self, t, y, h):
        half = y.size // 2
        x0, v0 = self.system.split(y)
        # Backward Euler evaluates the forces at the step's end: the time-dependent ones at t + h.
        a0 = self.acceleration(t + h, y)
        if not np.isfinite(a0).all():
            # The run loop names the force to blame; a solve could only hide it.
            return np.full_like(y, np.nan)
        K, D = self.jacobians.fill(t + h, x0, v0, definite=True)
        self.njev += 1
        A = self._A
        np.multiply(K.data, -(h * h), out=A.data)
        A.data -= h * D.data
        A.data[self._diagonal_pos] += self._mass  # M is diagonal: touch only those entries
        v_flat = y[half:]
        b = h * (self._mass * a0 + h * (K @ v_flat))
        dv = self._conjugate_gradients(A, b, t=t, h=h)
        out = np.empty_like(y)
        out[half:] = v_flat + dv
        out[:half] = y[:half] + h * out[half:]
        return out

    def _conjugate_gradients(self, A, b: np.ndarray, *, t: float, h: float) -> np.ndarray:
        """Solve A z = b (A symmetric positive definite) by Jacobi-preconditioned CG from z = 0."""
        self.linear_solves += 1
        z = np.zeros_like(b)
        b_norm = math.sqrt(_dot(b, b))
        if b_norm == 0.0:
            return z
        # Solve for z/‖b‖ so that tiny (decayed) or huge right-hand sides neither underflow nor
        # overflow in pᵀAp; the tolerance is then rtol on the scaled residual.
        tolerance = self.rtol
        inv_diagonal = 1.0 / A.data[self._diagonal_pos]
        r = b / b_norm
        s = r * inv_diagonal
        p = s.copy()
        rs = _dot(r, s)
        residual = 1.0
        for iteration in range(1, self.max_iterations + 1):
            Ap = A @ p
            curvature = _dot(p, Ap)
            if not curvature > 0.0:
                self.cg_iterations += iteration
                raise self._failure("the matrix M − hD − h²K is not positive definite", t, h, iteration, residual)
            alpha = rs / curvature
            z += alpha * p
            r -= alpha * Ap
            residual = math.sqrt(_dot(r, r))
            if residual <= tolerance:
                self.cg_iterations += iteration
                return z * b_norm
            s = r * inv_diagonal
            rs_next = _dot(r, s)
            p *= rs_next / rs
            p += s
            rs = rs_next
        self.cg_iterations += self.max_iterations
        raise self._failure("conjugate gradients did not converge", t, h, self.max_iterations, residual)

    def _failure(self, what: str, t: float, h: float, iterations: int, relative: float) -> SimulationFailure:
        reason = (
            f"implicit_euler: {what} in the step from t = {t:.9g} s to {t + h:.9g} s "
            f"({iterations} iterations, relative residual {relative:.3g}, tolerance {self.rtol:g}); "
            "the linearized system is too ill-conditioned at this step: try a smaller dt"
        )
        return SimulationFailure(
            reason=reason, time=t, details={"iterations": iterations, "relative_residual": relative, "h": h}
        )

    def stats(self) -> dict[str, int]:
        return {
            **super().stats(),
            "njev": self.njev,
            "linear_solves": self.linear_solves,
            "cg_iterations": self.cg_iterations,
        }


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    """aᵀb of contiguous 1-D arrays as numpy's pairwise sum of the products: a fixed order of
    correctly rounded operations, the same bits on every CPU. BLAS's ddot (and einsum, which may
    reach it) picks kernel, order and FMA per CPU, and OpenBLAS threads it (slow on a busy core)."""
    return float(np.add.reduce(a * b))
