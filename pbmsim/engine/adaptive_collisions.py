"""Collisions and resting contacts for an adaptive solver, decided at its internal steps.

An adaptive solver's step (one call of the run loop, to the next frame or event) holds many
internal steps, which frames never change (``pbmsim.solvers.adaptive``). Every decision the
walls make is taken at an internal step's end, never at a frame time, so where frames are written
changes neither when nor whether a particle collides, sticks or leaves a wall:

1. After the call, its internal steps are visited in order. At each one's end t_k:
   * a free particle behind a wall, or within ε of it heading in, collided inside that internal
     step; the crossing is located on the step's interpolant (the first root after t_{k−1}) and
     handled at its own time (no merge window);
   * the resting contacts are settled as for fixed steps (friction's clamp over the internal step,
     releases), from the forces evaluated at t_k. Resting particles are put back on their plane
     only once they drift more than ε/2 off it, so round-off alone does not restart the solver.
2. The first such event at or before the call's end is applied at its time: the state there is
   read off the interpolant, changed, and the solver restarts from it. Events after the call's end
   wait for the next call, which continues the same internal step and finds the same event.
3. The Zeno switch's default rest speed is √(2·a·ε); a re-landing within a call is resolved
   like any crossing (the fixed steps' rule that it rests does not apply).
"""

from __future__ import annotations

import numpy as np

from pbmsim.engine.collisions import MAX_SUBSTEPS, CollidingStepper, exact_step
from pbmsim.engine.forces.base import vector_dot

#: Resting particles are put back on their plane once this fraction of ε off it.
DRIFT = 0.5


class AdaptiveCollidingStepper(CollidingStepper):
    """An adaptive solver's step with the walls' collisions and contacts (see the module doc)."""

    def _default_rest_speed(self, w: int, pressing):
        """√(2·a·ε): the bounce's apex stays inside the wall's contact band ε [m]."""
        return np.sqrt(2.0 * pressing * self.walls.epsilon[w])

    def step(self, t: float, y: np.ndarray, h: float) -> np.ndarray:
        end = t + h
        t_now, y_now = t, y
        for count in range(1, MAX_SUBSTEPS + 1):
            y_end = self.solver.step(t_now, y_now, h if t_now == t else exact_step(t_now, end))
            event = self._first_event(t_now, end)
            if event is None:
                return y_end
            t_hit, y_hit, apply = event
            apply(y_hit)
            self.solver.reset()  # the state changed: the solver starts again from it
            t_now, y_now = t_hit, y_hit
            if t_now >= end:
                return y_now
            self._check_rate(t, h, t_now, count, set())
        raise self._too_many(t, set())

    def _first_event(self, t: float, end: float):
        """(time [s], state there, what to do to it) of the first event in (t, end], or None."""
        bounds = self.solver.last_internal_times
        for a, b in zip(bounds[:-1], bounds[1:]):
            if b <= t:
                continue
            y_b = self.solver.dense(b)
            crossing = self._crossing(a, b, t, end, y_b)
            if crossing is not None:
                return crossing
            if b > end:
                return None  # this internal step's end is the next call's
            if self.walls.contact.any() and (settled := self._settled(a, b, y_b)) is not None:
                return settled
            if b == end:
                return None
        return None

    def _crossing(self, a: float, b: float, t: float, end: float, y_b: np.ndarray):
        """The first crossing inside the internal step (a, b], if any and at or before ``end``."""
        x1, v1 = self.system.split(y_b)
        w, i, deep, *_ = self._hits(x1, v1)
        if not len(w):
            return None
        times = np.array([self._dense_crossing(a, b, wk, ik) if dk else b for wk, ik, dk in zip(w, i, deep)])
        first = max(float(times.min()), t)
        if first > end:
            return None
        group = times <= first

        def respond(y_hit):
            self._respond(first, y_hit, w[group], i[group], set())

        return first, (y_b if first == b else self.solver.dense(first)), respond

    def _settled(self, a: float, b: float, y_b: np.ndarray):
        """The resting contacts settled at b, when that changes anything."""
        settled = y_b.copy()
        self.solver.acceleration(b, settled)  # the walls' contact forces at b (pulled, braking, holds)
        pending, changed = self._settle(b, b - a, self.system.split(self.solver.dense(a))[1], settled, drift=DRIFT)
        if not changed:
            return None

        def commit(y_hit):
            self._commit(pending)

        return b, settled, commit

    def _dense_crossing(self, a: float, b: float, w: int, i: int) -> float:
        """First time in (a, b] [s] where particle i reaches wall w on the solver's interpolant."""
        n, p = self.walls.normal[w], self.walls.point[w]
        d = self.system.space_dim

        def distance(s: float) -> float:
            y = self.solver.dense(s)
            return vector_dot(y[i * d : (i + 1) * d], n) - vector_dot(p, n)

        samples = np.linspace(a, b, 33)
        # From the first sample on: a particle on the plane at a has just bounced off it.
        k = next((k for k in range(1, len(samples)) if distance(samples[k]) <= 0.0), len(samples) - 1)
        lo, hi = float(samples[k - 1]), float(samples[k])
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if distance(mid) <= 0.0 else (mid, hi)
        return hi
