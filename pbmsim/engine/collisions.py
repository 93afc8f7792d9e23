"""Collisions at the exact time inside a step, for every fixed-step solver.

``CollidingStepper.step(t, y, h)`` wraps a solver's step:

1. Step the whole system by h (resting particles feel F' = F_T inside every stage).
2. Resting contacts: clamp friction so it never reverses a tangential velocity (a sliding particle
   that would turn round stops, exactly), put resting particles back on their plane, and release
   those that move away from it.
3. Find particles that reached a wall during the step: behind the plane at the end, or within ε of
   it and heading in. The time each crossed the plane is the first root of the cubic Hermite
   interpolant of its signed distance through the step's two ends (exact for a ballistic arc).
4. If any: take the earliest crossing time τ (with every crossing in a window of h/64 after it, so
   a cloth landing flat costs at most 64 sub-steps, not one per particle), re-take the step from
   the start with length τ, put the colliding particles on the plane and apply
   V' = V_T − k_r V_N there, restart the solver, and integrate the rest of the step the same way.
5. Zeno: when the normal speed after a bounce is below the rest speed (the wall's ``rest_speed``,
   or 2·a·h with a the normal acceleration pressing the particle in — gravity then adds more
   normal speed in two steps than the bounce has), the particle switches to resting contact: its
   normal velocity is set to zero and the contact force holds it from then on.

Forces from intermediate stages that peek behind a wall never reach the result: only steps that
end at or before a crossing are kept.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from pbmsim.engine.forces.base import row_dot
from pbmsim.engine.walls import WallSet

#: Collision times within this fraction of a step after the earliest are handled together.
MERGE_WINDOW = 1.0 / 64.0
#: Bound on sub-steps in one step (a guard against an endless loop, never expected to bind).
MAX_SUBSTEPS = 10_000


def first_crossing(d0, d1, r0, r1, h) -> np.ndarray:
    """First s in [0, h] where the cubic Hermite through (d0, r0) at 0 and (d1, r1) at h is 0.

    d are signed distances [m], r their rates [m/s]; vectorized. Falls back to h where the cubic
    has no sign change (within ε at the end, heading in)."""
    samples = 32
    u = np.linspace(0.0, 1.0, samples + 1)[:, None]

    def cubic(u):
        h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
        h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
        return h00 * d0 + h10 * h * r0 + h01 * d1 + h11 * h * r1

    values = cubic(u)
    below = values <= 0.0
    first = np.argmax(below, axis=0)  # first sample at or behind the plane
    found = below.any(axis=0)
    first = np.where(found, first, samples)
    lo = np.where(first > 0, u[np.maximum(first - 1, 0), 0], 0.0)
    hi = u[first, 0]
    for _ in range(52):  # bisection to round-off on the bracketing interval
        mid = 0.5 * (lo + hi)
        behind = cubic(mid[None, :])[0] <= 0.0
        hi = np.where(behind, mid, hi)
        lo = np.where(behind, lo, mid)
    return np.where(found & (first > 0), hi, np.where(found, 0.0, 1.0)) * h


class CollidingStepper:
    """A solver's step with the walls' collisions and contacts applied (see the module doc)."""

    def __init__(self, solver, walls: WallSet, *, on_event: Callable[[float, dict], None]):
        self.solver = solver
        self.system = solver.system
        self.walls = walls
        self.on_event = on_event
        self.collisions = 0

    # -- the solver interface the run loop uses ------------------------------------------------

    @property
    def steps(self):
        return self.solver.steps

    @property
    def nfev(self):
        return self.solver.nfev

    def stats(self) -> dict:
        return {**self.solver.stats(), "collisions": self.collisions}

    def reset(self) -> None:
        self.solver.reset()

    def start(self, t: float, y: np.ndarray, h: float) -> np.ndarray:
        """Put particles that begin on a wall, at rest across it and pushed in, in contact."""
        # Called when a solver is made, before the run loop silences numpy: an absurd but valid
        # scene (a mass of 1e-300 under a force of 1e300) overflows here, and the run loop then
        # reports it by name on the first step, so numpy's warnings would only repeat it.
        with np.errstate(all="ignore"):
            return self._start(t, y.copy(), h)

    def _start(self, t: float, y: np.ndarray, h: float) -> np.ndarray:
        x, v = self.system.split(y)
        a = self.system.acceleration(t, y).reshape(x.shape)
        d = self.walls.distances(x)
        for w in range(self.walls.count):
            n = self.walls.normal[w]
            vn, an = v @ n, a @ n
            threshold = self._rest_speed(w, an, h)
            touching = self.walls.applies[w] & (np.abs(d[w]) <= self.walls.epsilon[w])
            resting = touching & (np.abs(vn) < threshold) & (an < 0.0)
            self._enter_contact(w, np.flatnonzero(resting), x, v, t)
        return y

    def step(self, t: float, y: np.ndarray, h: float) -> np.ndarray:
        t_now, y_now, remaining = t, y, h
        for _ in range(MAX_SUBSTEPS):
            y_end, pending = self._contact_step(t_now, y_now, remaining)
            hits = self._crossings(t_now, y_now, y_end, remaining)
            if hits is None:
                self._commit(pending)
                return y_end
            walls, particles, times = hits
            earliest = times.min()
            group = times <= earliest + MERGE_WINDOW * h
            tau = float(times[group].max())
            if tau < remaining:
                # The trial step is discarded, and with it what it would have released or stuck.
                y_end, pending = self._contact_step(t_now, y_now, tau)
            else:
                tau = remaining
            self._commit(pending)
            t_hit = t_now + tau
            self._respond(t_hit, y_end, walls[group], particles[group], h)
            self.solver.reset()  # the state jumped: nothing from before it is valid
            t_now, y_now, remaining = t_hit, y_end, remaining - tau
            if remaining <= 1e-12 * h:
                return y_now
        from pbmsim.errors import SimulationFailure

        raise SimulationFailure(
            reason=f"more than {MAX_SUBSTEPS} collisions within one step from t = {t:.9g} s; the walls may "
            "trap a particle in a corner it cannot rest in, or a speed is too large for dt: try a smaller dt",
            time=t,
        )

    def _commit(self, pending: list) -> None:
        """Apply the contact changes and events of an accepted (sub)step."""
        for t_event, kind, w, i in pending:
            if kind == "release":
                self.walls.contact[w, i] = False
            self.on_event(t_event, {"kind": kind, "particle": self._name(i), "wall": self.walls.names[w]})

    # -- pieces --------------------------------------------------------------------------------

    def _contact_step(self, t: float, y: np.ndarray, h: float):
        """One solver step with the resting contacts' corrections; returns the new state and
        the contact changes (release, stick) to commit if the step is kept."""
        y_end = self.solver.step(t, y, h)
        pending: list = []
        if not self.walls.contact.any():
            return y_end, pending
        x0, v0 = self.system.split(y)
        x1, v1 = self.system.split(y_end)
        walls = self.walls
        d = walls.distances(x1)
        # The state is corrected in place below: nothing a solver carried over (Verlet's reused
        # acceleration) may survive it.
        self.solver.reset()
        for w in np.flatnonzero(walls.contact.any(axis=1)):
            index = np.flatnonzero(walls.contact[w])
            n = walls.normal[w]
            vt0 = v0[index] - (v0[index] @ n)[:, None] * n
            vt1 = v1[index] - (v1[index] @ n)[:, None] * n
            # Friction may stop a sliding particle but never turn it round (velocity-level clamp):
            # it sticks when its tangential velocity reversed, or when it is smaller than what
            # friction's net braking removes in one step, provided static friction then holds it.
            speed1 = np.sqrt(row_dot(vt1, vt1))
            brake = walls.braking[w, index] * self.system.particle_inv_mass[index] * h
            moving = row_dot(vt0, vt0) > 0.0
            reversed_ = moving & (row_dot(vt0, vt1) <= 0.0)
            stops = moving & (speed1 <= brake) & walls.holds[w, index]
            stuck = index[(reversed_ | stops) & (walls.mu_kinetic[w] > 0)]
            v1[stuck] = 0.0
            # Leave when pulled off (the force at the step's last evaluation pointed away and the
            # particle moves away) or when clearly off the plane; round-off alone never releases.
            leaving = (d[w, index] > walls.epsilon[w]) | (((v1[index] @ n) > 0.0) & walls.pulled[w, index])
            pending += [(t + h, "release", w, i) for i in index[leaving]]
            staying = index[~leaving]
            # Resting particles stay exactly on the plane, with no normal velocity.
            x1[staying] -= d[w, staying][:, None] * n
            v1[staying] -= (v1[staying] @ n)[:, None] * n
            pending += [(t + h, "stick", w, i) for i in np.intersect1d(stuck, staying)]
        return y_end, pending

    def _crossings(self, t, y0, y1, h):
        walls = self.walls
        x0, v0 = self.system.split(y0)
        x1, v1 = self.system.split(y1)
        d0, d1 = walls.distances(x0), walls.distances(x1)
        r0, r1 = walls.normal @ v0.T, walls.normal @ v1.T
        free = walls.applies & ~walls.contact
        eps = walls.epsilon[:, None]
        # A collision: clearly behind the plane, or within ε of it and heading in. A particle a
        # hair behind (round-off) but not heading in is only put back on the plane.
        hit = free & ((d1 < -eps) | ((d1 < eps) & (r1 < 0.0)))
        graze = free & ~hit & (d1 < 0.0)
        if graze.any():
            for w, i in zip(*np.nonzero(graze)):
                x1[i] -= d1[w, i] * walls.normal[w]
        if not hit.any():
            return None
        w, i = np.nonzero(hit)
        # Only a clear crossing is located inside the step; within the ε band the response comes
        # at the step's end (locating a root of round-off would loop on zero-length sub-steps).
        deep = d1[w, i] < -eps[w, 0]
        times = np.where(
            deep, first_crossing(np.maximum(d0[w, i], 0.0), d1[w, i], r0[w, i], r1[w, i], h), h
        )
        if hasattr(self.solver, "dense"):
            # An adaptive solver's step is long: locate the crossing on its own interpolant.
            times = np.array([self._dense_crossing(t, h, wk, ik) if dk else tk
                              for wk, ik, tk, dk in zip(w, i, times, deep)])
        return w, i, times

    def _dense_crossing(self, t: float, h: float, w: int, i: int) -> float:
        """First s in [0, h] where particle i reaches wall w on the solver's dense output."""
        n, p = self.walls.normal[w], self.walls.point[w]
        half = self.system.dim // 2
        d = self.system.space_dim

        def distance(s: float) -> float:
            y = self.solver.dense(t + s)
            return float((y[i * d : (i + 1) * d] - p) @ n) if half else 0.0

        samples = np.linspace(0.0, h, 33)
        values = [distance(s) for s in samples]
        k = next((k for k, value in enumerate(values) if value <= 0.0), len(values) - 1)
        lo, hi = (samples[k - 1], samples[k]) if k > 0 else (0.0, 0.0)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if distance(mid) <= 0.0 else (mid, hi)
        return hi

    def _respond(self, t: float, y: np.ndarray, walls_hit, particles, h: float) -> None:
        walls = self.walls
        x, v = self.system.split(y)
        # Include anything else found behind a plane at this moment (handled together, too).
        d = walls.distances(x)
        behind = walls.applies & ~walls.contact & (d < 0.0)
        behind[walls_hit, particles] = True
        a = None
        for w, i in zip(*np.nonzero(behind)):
            n = walls.normal[w]
            vn = float(v[i] @ n)
            if vn >= 0.0 and d[w, i] >= 0.0:
                continue  # reached the ε band moving away after all: nothing to do
            x[i] -= d[w, i] * n  # onto the plane, the collision point
            if -vn <= 1e-12 * max(float(np.sqrt(v[i] @ v[i])), 1.0):
                v[i] -= vn * n  # grazing along the plane (round-off): no bounce, no event
            elif vn < 0.0:
                v[i] -= (1.0 + walls.restitution[w]) * vn * n
                self.collisions += 1
                self.on_event(t, {"kind": "collision", "particle": self._name(i), "wall": walls.names[w],
                                  "normal_speed": -vn})
            if a is None:
                a = self.solver.acceleration(t, y).reshape(x.shape)
            after = float(v[i] @ n)
            if after < self._rest_speed(w, float(a[i] @ n), h) and float(a[i] @ n) < 0.0:
                self._enter_contact(w, np.array([i]), x, v, t)

    def _rest_speed(self, w: int, normal_acceleration, h: float):
        given = self.walls.rest_speed[w]
        if not np.isnan(given):
            return given
        return 2.0 * np.maximum(-normal_acceleration, 0.0) * h

    def _enter_contact(self, w: int, index: np.ndarray, x, v, t: float) -> None:
        n = self.walls.normal[w]
        for i in index:
            if self.walls.contact[w, i]:
                continue
            d = float(x[i] @ n - self.walls.point[w] @ n)
            x[i] -= d * n
            v[i] -= float(v[i] @ n) * n
            self.walls.contact[w, i] = True
            self.on_event(t, {"kind": "contact", "particle": self._name(i), "wall": self.walls.names[w]})

    def _name(self, i) -> str:
        return self.system.particle_names[int(i)]
