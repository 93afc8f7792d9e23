"""The notes' mouse spring: a zero-rest-length spring from a particle to a moving target.

f = −ks (x − p(t)) − kd (v − ṗ(t)), with p(t) linear between path keys (held before the first and
after the last key). The target moves, so the spring does work on the system; the stored energy
½ ks |x − p|² is reported as ``potential_mouse`` and the energy put in as ``work_mouse``.

ṗ jumps at every key. The run lands on each key inside a drag and rebuilds the springs there
(at ``since``), so no step straddles one, and every stage of a step is on the segment the step
started on: p and ṗ come from that segment up to its end key — a stage landing on the end key
(the drag's last one too) keeps its ṗ, even a round-off past it.
"""

from __future__ import annotations

import numpy as np


class MouseSprings:
    kind = "mouse"
    velocity_dependent = True

    def __init__(self, index, ks, kd, paths: list[tuple[np.ndarray, np.ndarray]], since: float = 0.0):
        #: Particle each mouse spring pulls, stiffness [N/m], damping [N·s/m].
        self.index = np.asarray(index, np.int64)
        self.ks = np.asarray(ks, np.float64)[:, None]
        self.kd = np.asarray(kd, np.float64)[:, None]
        #: (key times [s], key points [m]) per spring.
        self.paths = paths
        #: The time [s] the springs were built at: the run's steps start there, none before.
        self.since = since

    def target(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Target positions p(t) [m] and velocities ṗ(t) [m/s], one row per mouse spring."""
        p = np.empty((len(self.paths), self.paths[0][1].shape[1]))
        dp = np.zeros_like(p)
        for k, (times, points) in enumerate(self.paths):
            j = self._segment(times, t)
            if j == 0 or j == len(times):
                p[k] = points[0] if j == 0 else points[-1]
                continue
            span = times[j] - times[j - 1]
            s = (t - times[j - 1]) / span
            p[k] = points[j - 1] + s * (points[j] - points[j - 1])
            dp[k] = (points[j] - points[j - 1]) / span
        return p, dp

    def _segment(self, times: np.ndarray, t: float) -> int:
        """j such that the target at ``t`` [s] moves from key j − 1 to key j (held at the first key
        for j = 0, at the last for j = len(times)): the segment the run is on from ``since``, up
        to its end key and a round-off past it (the run loop lands there within 1e-9 of a step);
        beyond (a frame drawn later, not a stage of the run), the segment that holds ``t``."""
        j = int(np.searchsorted(times, self.since, side="right"))
        if j < len(times):
            end = times[j]
            if t > end + 1e-6 * (end - self.since) + 1e-12 * abs(end):
                j = int(np.searchsorted(times, t, side="left"))
        return j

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
