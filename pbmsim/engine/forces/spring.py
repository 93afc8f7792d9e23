"""Damped springs between particle pairs, vectorized over every spring of the scene.

The notes' law, with dx = x_a − x_b, l = |dx|, n = dx/l, dv = v_a − v_b:

    f_a = −[ks (l − r) + kd (dv·n)] n,   f_b = −f_a

Two cases need care (HARD_CASES S9): the direction n is undefined when l = 0.

* Springs of rest length r = 0 use the linear form f_a = −ks dx − kd dv: its stiffness term is the
  exact limit of the law and no division is needed. Damping then acts on the whole relative
  velocity (the projected damping has no direction at l = 0), which is what a mouse spring wants.
* A spring with r > 0 whose ends coincide (l below 1e-12 of the scene's size) adds no force in
  that evaluation, instead of NaN. It is a measure-zero event; the next evaluation restores it.
"""

from __future__ import annotations

import numpy as np

from pbmsim.engine.forces.base import row_dot, scatter_add


class Springs:
    kind = "spring"

    def __init__(self, a, b, ks, kd, rest, *, length_epsilon: float):
        a, b = np.asarray(a, np.int64), np.asarray(b, np.int64)
        ks, kd, rest = (np.asarray(arr, np.float64) for arr in (ks, kd, rest))
        linear = rest == 0.0
        #: Index arrays of the law's springs (r > 0) and of the linear ones (r = 0).
        self.spring_a, self.spring_b = a[~linear], b[~linear]
        self.spring_ks, self.spring_kd, self.spring_rest = ks[~linear], kd[~linear], rest[~linear]
        self.linear_a, self.linear_b = a[linear], b[linear]
        self.linear_ks, self.linear_kd = ks[linear][:, None], kd[linear][:, None]
        self.length_epsilon = length_epsilon
        self.velocity_dependent = bool(np.any(kd > 0))
        self.count = len(a)

    def add_forces(self, t, x, v, f):
        if len(self.spring_a):
            fa = self._law_forces(x, v)
            scatter_add(f, self.spring_a, fa)
            scatter_add(f, self.spring_b, -fa)
        if len(self.linear_a):
            dx = np.take(x, self.linear_a, axis=0) - np.take(x, self.linear_b, axis=0)
            dv = np.take(v, self.linear_a, axis=0) - np.take(v, self.linear_b, axis=0)
            fa = -self.linear_ks * dx - self.linear_kd * dv
            scatter_add(f, self.linear_a, fa)
            scatter_add(f, self.linear_b, -fa)

    def _law_forces(self, x, v) -> np.ndarray:
        dx = np.take(x, self.spring_a, axis=0) - np.take(x, self.spring_b, axis=0)
        dv = np.take(v, self.spring_a, axis=0) - np.take(v, self.spring_b, axis=0)
        length = np.sqrt(row_dot(dx, dx))
        apart = length > self.length_epsilon
        inv_length = np.divide(1.0, length, out=np.zeros_like(length), where=apart)
        magnitude = self.spring_ks * (length - self.spring_rest)
        magnitude += self.spring_kd * row_dot(dv, dx) * inv_length
        magnitude *= inv_length  # zero where the ends coincide: no direction, no force
        return -magnitude[:, None] * dx

    def lengths(self, x) -> np.ndarray:
        dx = np.take(x, self.spring_a, axis=0) - np.take(x, self.spring_b, axis=0)
        return np.sqrt(row_dot(dx, dx))

    def potential_energy(self, t, x) -> float:
        """Σ ½ ks (l − r)² [J] (for r = 0: ½ ks l²)."""
        energy = 0.5 * float(np.sum(self.spring_ks * (self.lengths(x) - self.spring_rest) ** 2))
        if len(self.linear_a):
            dx = np.take(x, self.linear_a, axis=0) - np.take(x, self.linear_b, axis=0)
            energy += 0.5 * float(np.sum(self.linear_ks[:, 0] * row_dot(dx, dx)))
        return energy
