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
5. Zeno: when the normal speed after a bounce is below the rest speed, the particle switches to
   resting contact: its normal velocity is set to zero and the contact force holds it from then
   on. The rest speed is the wall's ``rest_speed``; by default 2·a·dt for a fixed-step solver (a
   the normal acceleration pressing the particle in, dt the scene's step: the bounce is slower than
   what that acceleration adds in two steps) and √(2·a·ε) for an adaptive one (the bounce cannot
   lift the particle out of the wall's contact band ε). Neither depends on the output interval.
6. A fixed-step solver cannot resolve a flight shorter than its step: a particle that lands again
   on the same wall within the step in which it bounced rests there (when pressed into it).

Adaptive solvers take the same rules at their internal steps: pbmsim.engine.adaptive_collisions.

Forces from intermediate stages that peek behind a wall never reach the result: only steps that
end at or before a crossing are kept.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from pbmsim.engine.forces.base import planes_dot, row_dot, rows_dot, vector_dot
from pbmsim.engine.walls import WallSet

#: Collision times within this fraction of a step after the earliest are handled together.
MERGE_WINDOW = 1.0 / 64.0
#: Bound on sub-steps in one step: merged crossings take at most 64 per step and a re-landing
#: rests, so only a particle bouncing between walls that face each other comes near it.
MAX_SUBSTEPS = 1_000
#: Sub-steps of one step after which their rate is judged: a step whose first PREDICT_AFTER
#: sub-steps advanced so little that, at that rate, it would need PREDICTED_MARGIN times
#: MAX_SUBSTEPS is stopped then (a particle racing between facing walls bounces at a steady rate),
#: not after MAX_SUBSTEPS of them. Merged crossings need at most 64 sub-steps, so ordinary steps
#: never reach it.
PREDICT_AFTER = 100
PREDICTED_MARGIN = 2


def first_crossing(d0, d1, r0, r1, h) -> np.ndarray:
    """First s in [0, h] where the cubic Hermite through (d0, r0) at 0 and (d1, r1) at h is 0.

    d are signed distances [m], r their rates [m/s]; vectorized. Falls back to h where the cubic
    has no sign change (within ε at the end, heading in)."""
    samples = 32
    u = np.linspace(0.0, 1.0, samples + 1)[:, None]

    def cubic(u):
        u2 = u * u
        u3 = u2 * u
        h00, h10 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u
        h01, h11 = -2 * u3 + 3 * u2, u3 - u2
        return h00 * d0 + h10 * h * r0 + h01 * d1 + h11 * h * r1

    values = cubic(u)
    below = values <= 0.0
    # On the plane at the start and leaving it (just bounced) is no crossing: the first one is
    # the landing after it.
    below[0] &= (d0 < 0.0) | (r0 < 0.0)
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
    """A fixed-step solver's step with the walls' collisions and contacts applied (see the module
    doc); ``dt`` [s] is the scene's step (it sets the default rest speed)."""

    def __init__(self, solver, walls: WallSet, *, on_event: Callable[[float, dict], None], dt: float | None = None):
        self.solver = solver
        self.system = solver.system
        self.walls = walls
        self.on_event = on_event
        self.dt = dt
        self.collisions = 0

    # -- the solver interface the run loop uses ------------------------------------------------

    #: Steps one by one: each may stop at a collision inside it.
    advance = None

    def screened(self, y_new: np.ndarray) -> np.ndarray:
        """The whole result: walls change velocities after the step."""
        return y_new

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

    def start(self, t: float, y: np.ndarray) -> np.ndarray:
        """Put particles that begin on a wall, at rest across it and pushed in, in contact."""
        # Called when a solver is made, before the run loop silences numpy: an absurd but valid
        # scene (a mass of 1e-300 under a force of 1e300) overflows here, and the run loop then
        # reports it by name on the first step, so numpy's warnings would only repeat it.
        with np.errstate(all="ignore"):
            return self._start(t, y.copy())

    def _start(self, t: float, y: np.ndarray) -> np.ndarray:
        x, v = self.system.split(y)
        a = self.system.acceleration(t, y).reshape(x.shape)
        d = self.walls.distances(x)
        for w in range(self.walls.count):
            n = self.walls.normal[w]
            vn, an = rows_dot(v, n), rows_dot(a, n)
            threshold = self._rest_speed(w, an)
            touching = self.walls.applies[w] & (np.abs(d[w]) <= self.walls.epsilon[w])
            resting = touching & (np.abs(vn) < threshold) & (an < 0.0)
            self._enter_contact(w, np.flatnonzero(resting), x, v, t)
        return y

    def step(self, t: float, y: np.ndarray, h: float) -> np.ndarray:
        end = t + h
        t_now, y_now = t, y
        landed: set = set()  # (wall, particle) pairs that bounced within this step
        for count in range(1, MAX_SUBSTEPS + 1):
            span = h if t_now == t else exact_step(t_now, end)
            y_end, pending = self._contact_step(t_now, y_now, span)
            hits = self._crossings(t_now, y_now, y_end, span)
            if hits is None:
                self._commit(pending)
                return y_end
            walls, particles, times, window = hits
            group = times <= times.min() + window
            t_hit = float(times[group].max())
            if t_hit < end:
                # The trial step is discarded, and with it what it would have released or stuck.
                y_end, pending = self._contact_step(t_now, y_now, exact_step(t_now, t_hit))
            else:
                t_hit = end
            self._commit(pending)
            self._respond(t_hit, y_end, walls[group], particles[group], landed)
            self.solver.reset()  # the state jumped: nothing from before it is valid
            t_now, y_now = t_hit, y_end
            if end - t_now <= 1e-12 * h:
                return y_now
            self._check_rate(t, h, t_now, count, landed)
        raise self._too_many(t, landed)

    def _check_rate(self, t: float, h: float, t_now: float, count: int, landed: set) -> None:
        """Stop a step of h [s] from t whose ``count`` sub-steps so far (reaching ``t_now``)
        predict more than PREDICTED_MARGIN × MAX_SUBSTEPS of them (see PREDICT_AFTER)."""
        if count < PREDICT_AFTER:
            return
        done = t_now - t
        if done * PREDICTED_MARGIN * MAX_SUBSTEPS < count * h:
            raise self._too_many(t, landed, predicted=(count, done, h))

    def _too_many(self, t: float, landed: set, predicted: tuple | None = None):
        from pbmsim.errors import SimulationFailure

        names = sorted({f"'{self._name(i)}' on '{self.walls.names[w]}'" for w, i in landed})
        who = f" (bouncing: {', '.join(names[:5])}{' …' if len(names) > 5 else ''})" if names else ""
        rate = ""
        if predicted is not None:
            count, done, h = predicted
            need = f"about {count * h / done:,.0f}" if done > 0 else "endless"
            rate = (f" would be needed: the first {count} advanced {done:.3g} s of the step of {h:.3g} s, "
                    f"so at that rate it needs {need} sub-steps")
        return SimulationFailure(
            reason=f"more than {MAX_SUBSTEPS} collision sub-steps within one step from t = {t:.9g} s{rate}{who}; "
            "a particle keeps hitting walls it cannot rest on (a corner of walls facing each other, or a "
            "speed too large for dt): try a smaller dt or a larger rest_speed",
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
        if not self.walls.contact.any():
            return y_end, []
        # The state is corrected in place: nothing a solver carried over (Verlet's reused
        # acceleration) may survive it.
        self.solver.reset()
        pending, _ = self._settle(t + h, h, self.system.split(y)[1], y_end)
        return y_end, pending

    def _settle(self, t: float, h: float, v0: np.ndarray, y1: np.ndarray, *, drift: float = 0.0):
        """The resting contacts at the end ``t`` [s] of a step of h [s] that started with velocities
        ``v0``: friction's clamp, releases, and resting particles put back on their plane (those
        more than ``drift`` times ε off it), in ``y1`` in place. Returns the changes to commit
        (release, stick) and whether ``y1`` or a contact changed."""
        walls = self.walls
        resting = np.flatnonzero(walls.contact.any(axis=1))
        if not len(resting):  # nothing rests on a wall (a ball in flight): nothing to settle
            return [], False
        x1, v1 = self.system.split(y1)
        # What the contacts did in the step's last evaluation (None: there were none then).
        done = self.system.contact_forces or walls.no_contact_forces()
        d = walls.distances(x1)
        pending: list = []
        changed = False
        for w in resting:
            index = np.flatnonzero(walls.contact[w])
            n = walls.normal[w]
            vt0 = v0[index] - rows_dot(v0[index], n)[:, None] * n
            vt1 = v1[index] - rows_dot(v1[index], n)[:, None] * n
            # Friction may stop a sliding particle but never turn it round (velocity-level clamp):
            # it sticks when its tangential velocity reversed, or when it is smaller than what
            # friction's net braking removes in one step, provided static friction then holds it.
            speed1 = np.sqrt(row_dot(vt1, vt1))
            brake = done.braking[w, index] * self.system.particle_inv_mass[index] * h
            moving = row_dot(vt0, vt0) > 0.0
            reversed_ = moving & (row_dot(vt0, vt1) <= 0.0)
            stops = moving & (speed1 <= brake) & done.holds[w, index]
            stuck = index[(reversed_ | stops) & (walls.mu_kinetic[w] > 0)]
            v1[stuck] = 0.0
            # Leave when pulled off (the force at the step's last evaluation pointed away and the
            # particle moves away) or when clearly off the plane; round-off alone never releases.
            leaving = (d[w, index] > walls.epsilon[w]) | ((rows_dot(v1[index], n) > 0.0) & done.pulled[w, index])
            pending += [(t, "release", w, i) for i in index[leaving]]
            staying = index[~leaving]
            staying = staying[np.abs(d[w, staying]) > drift * walls.epsilon[w]] if drift else staying
            # Resting particles stay exactly on the plane, with no normal velocity.
            x1[staying] -= d[w, staying][:, None] * n
            v1[staying] -= rows_dot(v1[staying], n)[:, None] * n
            pending += [(t, "stick", w, i) for i in np.intersect1d(stuck, index[~leaving])]
            changed |= bool(len(stuck) or leaving.any() or len(staying))
        return pending, changed

    def _hits(self, x1, v1):
        """(wall, particle) pairs of free particles behind a wall, or within ε of it heading in,
        with ``deep`` marking those clearly behind it and the signed distances."""
        walls = self.walls
        d1, r1 = walls.distances(x1), planes_dot(walls.normal, v1)
        free = walls.applies & ~walls.contact
        eps = walls.epsilon[:, None]
        # A particle a hair behind (round-off) but not heading in is only put back on the plane.
        hit = free & ((d1 < -eps) | ((d1 < eps) & (r1 < 0.0)))
        w, i = np.nonzero(hit)
        return w, i, d1[w, i] < -eps[w, 0], d1, hit, free

    def _crossings(self, t, y0, y1, h):
        """The crossings of the (sub)step of h [s] from ``t``: (walls, particles, absolute times
        [s], merge window [s]), or None."""
        x0, v0 = self.system.split(y0)
        x1, v1 = self.system.split(y1)
        w, i, deep, d1, hit, free = self._hits(x1, v1)
        graze = free & ~hit & (d1 < 0.0)
        for wk, ik in zip(*np.nonzero(graze)):
            x1[ik] -= d1[wk, ik] * self.walls.normal[wk]
        if not len(w):
            return None
        d0, r0 = self.walls.distances(x0), planes_dot(self.walls.normal, v0)
        r1 = planes_dot(self.walls.normal, v1)
        # Only a clear crossing is located inside the step; within the ε band the response comes
        # at the step's end (locating a root of round-off would loop on zero-length sub-steps).
        s = np.where(deep, first_crossing(np.maximum(d0[w, i], 0.0), d1[w, i], r0[w, i], r1[w, i], h), h)
        return w, i, t + s, MERGE_WINDOW * h

    def _respond(self, t: float, y: np.ndarray, walls_hit, particles, landed: set) -> None:
        walls = self.walls
        x, v = self.system.split(y)
        # Include anything else found behind a plane at this moment (handled together, too).
        d = walls.distances(x)
        behind = walls.applies & ~walls.contact & (d < 0.0)
        behind[walls_hit, particles] = True
        a = None
        for w, i in zip(*np.nonzero(behind)):
            n = walls.normal[w]
            vn = vector_dot(v[i], n)
            if vn >= 0.0 and d[w, i] >= 0.0:
                continue  # reached the ε band moving away after all: nothing to do
            x[i] -= d[w, i] * n  # onto the plane, the collision point
            if (w, i) in landed:
                a = self.solver.acceleration(t, y).reshape(x.shape)
                if vector_dot(a[i], n) < 0.0:  # a flight shorter than the step: it rests
                    self._enter_contact(w, np.array([i]), x, v, t)
                    continue
            if -vn <= 1e-12 * max(float(np.sqrt(vector_dot(v[i], v[i]))), 1.0):
                v[i] -= vn * n  # grazing along the plane (round-off): no bounce, no event
            elif vn < 0.0:
                v[i] -= (1.0 + walls.restitution[w]) * vn * n
                self.collisions += 1
                landed.add((int(w), int(i)))
                self.on_event(t, {"kind": "collision", "particle": self._name(i), "wall": walls.names[w],
                                  "normal_speed": -vn})
            if a is None:
                a = self.solver.acceleration(t, y).reshape(x.shape)
            an = vector_dot(a[i], n)
            if vector_dot(v[i], n) < self._rest_speed(w, an) and an < 0.0:
                self._enter_contact(w, np.array([i]), x, v, t)
        self._release_bounced_off(t, v, np.unique(np.nonzero(behind)[1]))

    def _release_bounced_off(self, t: float, v: np.ndarray, particles) -> None:
        """A bounce that sends a particle resting on another wall away from it releases it there
        at once (not only at the end of the step)."""
        for w in np.flatnonzero(self.walls.contact.any(axis=1)):
            for i in particles:
                if self.walls.contact[w, i] and vector_dot(v[i], self.walls.normal[w]) > 0.0:
                    self.walls.contact[w, i] = False
                    self.on_event(t, {"kind": "release", "particle": self._name(i), "wall": self.walls.names[w]})

    def _rest_speed(self, w: int, normal_acceleration):
        """The Zeno switch speed [m/s] of wall w for a normal acceleration [m/s²] (see module doc)."""
        given = self.walls.rest_speed[w]
        return given if not np.isnan(given) else self._default_rest_speed(w, np.maximum(-normal_acceleration, 0.0))

    def _default_rest_speed(self, w: int, pressing):
        """2·a·dt: slower than what the pressing acceleration a [m/s²] adds in two steps."""
        return 2.0 * pressing * self.dt

    def _enter_contact(self, w: int, index: np.ndarray, x, v, t: float) -> None:
        n = self.walls.normal[w]
        for i in index:
            if self.walls.contact[w, i]:
                continue
            d = vector_dot(x[i], n) - vector_dot(self.walls.point[w], n)
            x[i] -= d * n
            v[i] -= vector_dot(v[i], n) * n
            self.walls.contact[w, i] = True
            self.on_event(t, {"kind": "contact", "particle": self._name(i), "wall": self.walls.names[w]})

    def _name(self, i) -> str:
        return self.system.particle_names[int(i)]


def exact_step(t: float, end: float) -> float:
    """The step h [s] with t + h == end exactly (end − t may round so that t + (end − t) ≠ end)."""
    h = end - t
    for _ in range(4):
        reached = t + h
        if reached == end:
            break
        h = np.nextafter(h, np.inf if reached < end else -np.inf)
    return float(h)
