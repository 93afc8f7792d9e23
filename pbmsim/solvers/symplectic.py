"""Kick–drift methods that use the x/v split of the state: symplectic Euler and velocity Verlet.

Both keep linear and angular momentum to round-off for central pair forces and keep the energy of
an undamped system bounded (HARD_CASES S3, S7).
"""

from __future__ import annotations

import numpy as np

from pbmsim.solvers.base import FixedStepSolver



class SymplecticEuler(FixedStepSolver):
    """v⁺ = v + h a(t, x, v);  x⁺ = x + h v⁺  (semi-implicit Euler, order 1)."""

    name, order = "symplectic_euler", 1

    def _step_impl(self, t, y, h):
        half = y.size // 2
        out = np.empty_like(y)
        x_new, v_new = out[:half], out[half:]
        x, v = y[:half], y[half:]
        # In place, without temporaries the size of the state (the same sums: + is commutative).
        # Outputs passed positionally: ``v *= h`` costs twice a ufunc call, which shows on small scenes.
        self.acceleration(t, y, out=v_new)
        _kick_drift(x, v, x_new, v_new, h)
        return out

    def screened(self, y_new):
        """The positions alone: x⁺ = x + h v⁺ with h > 0 is ±inf or NaN wherever v⁺ is, so a
        non-finite velocity always reaches its position in the same step (and x was finite).
        Half the run loop's screen: on the 316×316 cloth the screen reads 4.8 MB a step."""
        return y_new[: y_new.size // 2]

    def advance(self, t0, k, y, dt, target, slack):
        """The run loop's steps to ``target`` (``grid_step``'s, from the grid t0 + k·dt) in compiled
        kernel calls, when the system's forces all are compiled and it has no walls; else None,
        and the run loop takes the steps one by one.

        Returns (y, t0, k, steps, bad): the last finite state and the grid it was reached on, the
        steps taken, and the non-finite state of the step after them (None when all were finite)."""
        if self.system.walls is not None:
            return None
        compiled = self.system.compiled
        if compiled is None or not compiled.complete:
            return None
        y, t0, k, steps, bad = compiled.symplectic_euler(y, t0, k, dt, target, slack, self.system.particle_f)
        # A failing step counts, as it does in ``step``.
        self.steps += steps + (bad is not None)
        self.nfev += steps + (bad is not None)
        return y, t0, k, steps, bad

def _kick_drift(x, v, x_new, v_new, h) -> None:
    """v_new = v + h·v_new (which holds a on entry), then x_new = x + h·v_new, in place."""
    np.multiply(v_new, h, v_new)
    np.add(v_new, v, v_new)
    np.multiply(v_new, h, x_new)
    np.add(x_new, x, x_new)


class VelocityVerlet(FixedStepSolver):
    """Velocity Verlet (order 2), correct with velocity-dependent forces.

    v½ = v + ½h a(t, x, v);  x⁺ = x + h v½;  v⁺ = v½ + ½h a(t+h, x⁺, ṽ) with the predictor
    ṽ = v½ + ½h a(t, x, v). When no force reads velocities, ṽ does not matter and a(t+h, x⁺) is
    reused as the next step's first kick (one evaluation per step); otherwise two are needed.
    The predictor error is O(h²) in a velocity that is multiplied by h, so the order stays 2."""

    name, order = "verlet", 2

    def __init__(self, system):
        super().__init__(system)
        self._reuse: tuple[float, np.ndarray, np.ndarray] | None = None

    def reset(self):
        self._reuse = None

    def _step_impl(self, t, y, h):
        half = y.size // 2
        cached = self._reuse
        # Reuse only when handed back exactly the array this method returned (the run loop does).
        if cached is not None and cached[1] is y and cached[0] == t:
            a0 = cached[2]
        else:
            a0 = self.acceleration(t, y)
        out = np.empty_like(y)
        v_half = y[half:] + 0.5 * h * a0
        out[:half] = y[:half] + h * v_half
        out[half:] = v_half + 0.5 * h * a0  # the predictor ṽ = v + h a0
        a1 = self.acceleration(t + h, out)
        out[half:] = v_half + 0.5 * h * a1
        velocity_free = not self.system.velocity_dependent
        self._reuse = (t + h, out, a1) if velocity_free else None
        return out
