"""The notes' mouse spring: a zero-rest-length spring from a particle to a moving target.

f = −ks (x − p(t)) − kd (v − ṗ(t)), with p(t) linear between path keys (held before the first and
after the last key). The target moves, so the spring does work on the system; the stored energy
½ ks |x − p|² is reported as ``potential_mouse`` and the energy put in as ``work_mouse``.
"""

from __future__ import annotations

import numpy as np


class MouseSprings:
    kind = "mouse"
    velocity_dependent = True

    def __init__(self, index, ks, kd, paths: list[tuple[np.ndarray, np.ndarray]]):
        #: Particle each mouse spring pulls, stiffness [N/m], damping [N·s/m].
        self.index = np.asarray(index, np.int64)
        self.ks = np.asarray(ks, np.float64)[:, None]
        self.kd = np.asarray(kd, np.float64)[:, None]
        #: (key times [s], key points [m]) per spring.
        self.paths = paths

    def target(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Target positions p(t) [m] and velocities ṗ(t) [m/s], one row per mouse spring."""
        p = np.empty((len(self.paths), self.paths[0][1].shape[1]))
        dp = np.zeros_like(p)
        for k, (times, points) in enumerate(self.paths):
            j = np.searchsorted(times, t, side="right")
            if j == 0 or j == len(times):
                p[k] = points[0] if j == 0 else points[-1]
                continue
            span = times[j] - times[j - 1]
            s = (t - times[j - 1]) / span
            p[k] = points[j - 1] + s * (points[j] - points[j - 1])
            dp[k] = (points[j] - points[j - 1]) / span
        return p, dp

    def forces(self, t, x, v) -> np.ndarray:
        p, dp = self.target(t)
        return -self.ks * (x[self.index] - p) - self.kd * (v[self.index] - dp)

    def add_forces(self, t, x, v, f):
        np.add.at(f, self.index, self.forces(t, x, v))

    def potential_energy(self, t, x) -> float:
        p, _ = self.target(t)
        return 0.5 * float(np.sum(self.ks * (x[self.index] - p) ** 2))

    def power(self, t, x, v) -> float:
        """Rate at which the mouse springs put energy into the system [W]: the work of the moving
        targets, f·ṗ, less what the springs' own damping dissipates, kd |v − ṗ|². Then
        d/dt (kinetic + potential, mouse springs included) = this + the other forces' power."""
        p, dp = self.target(t)
        relative = v[self.index] - dp
        return float(np.sum(self.forces(t, x, v) * dp) - np.sum(self.kd * relative**2))
