"""Point–plane walls: the notes' collision and contact rules (slides 19–24), vectorized.

A wall is the plane through P with unit normal N; the half-space behind it is solid. For a particle
at X with velocity V, d = (X − P)·N is its signed distance and V_N = (N·V)N, V_T = V − V_N.

* Collision (within ε and heading in): V' = V_T − k_r V_N. ``CollidingStepper`` applies it at the
  collision time inside the step (see there).
* Resting contact (on the wall, not moving across it, pushed into it): the wall cancels the normal
  part of the force, F' = F_T, and Coulomb friction acts: kinetic −μ_k |F_N| V_T/|V_T| while
  sliding; while stuck (V_T = 0) the tangential force is cancelled if |F_T| ≤ μ_s |F_N|.
  ``apply_contacts`` does this inside every derivative evaluation, so every solver stage sees it;
  the system keeps what it did (``ContactForces``) as ``ParticleSystem.contact_forces``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pbmsim.engine.forces.base import planes_dot, row_dot, rows_dot


@dataclass
class ContactForces:
    """What the walls' contacts did in one derivative evaluation, per (wall, particle) at rest:
    the force pulled it off the wall (``pulled``), the net braking force friction could give [N]
    (``braking``: μ_k|F_N| − |F_T|), static friction holds it (``holds``)."""

    pulled: np.ndarray
    braking: np.ndarray
    holds: np.ndarray

    @classmethod
    def none(cls, shape: tuple[int, int]) -> "ContactForces":
        return cls(np.zeros(shape, bool), np.zeros(shape), np.zeros(shape, bool))


@dataclass
class WallSet:
    """Every wall of a scene; ``contact[w, i]`` says particle i rests on wall w."""

    names: list[str]
    #: A point on each plane [m], shape (w, d).
    point: np.ndarray
    #: Unit normals pointing to the free side, shape (w, d).
    normal: np.ndarray
    restitution: np.ndarray
    mu_kinetic: np.ndarray
    mu_static: np.ndarray
    #: Contact tolerance per wall [m].
    epsilon: np.ndarray
    #: Zeno switch speed per wall [m/s]; NaN means 2·a·h (the normal acceleration times two steps).
    rest_speed: np.ndarray
    #: applies[w, i]: wall w stops particle i.
    applies: np.ndarray
    contact: np.ndarray

    def for_run(self) -> "WallSet":
        """The walls with contacts of their own (as this set holds them), for one run."""
        return replace(self, contact=self.contact.copy())

    def no_contact_forces(self) -> ContactForces:
        """What contacts did before any evaluation: nothing."""
        return ContactForces.none(self.contact.shape)

    @property
    def count(self) -> int:
        return len(self.names)

    def distances(self, x: np.ndarray) -> np.ndarray:
        """Signed distances d[w, i] = (x_i − P_w)·N_w [m]."""
        return planes_dot(self.normal, x) - row_dot(self.point, self.normal)[:, None]

    def apply_contacts(self, x: np.ndarray, v: np.ndarray, f: np.ndarray) -> "ContactForces | None":
        """Replace the force on resting particles by F_T plus friction (in place); return what the
        contacts did, for the collision stepper's decisions at the step's end (None: no contacts)."""
        if not self.contact.any():
            return None
        done = ContactForces.none(self.contact.shape)
        for w in np.flatnonzero(self.contact.any(axis=1)):
            pressure, ft_size = self._contact_forces(w, v, f)
            on = self.contact[w]
            done.pulled[w, on] = pressure == 0.0
            done.braking[w, on] = self.mu_kinetic[w] * pressure - ft_size
            done.holds[w, on] = (ft_size <= self.mu_static[w] * pressure) & (pressure > 0.0)
        return done

    def _contact_forces(self, w: int, v: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Apply wall w's contact and friction to its resting particles; return their |F_N| [N]
        (0 for a particle whose force pulls it off the wall) and the tangential force |F_T| [N]."""
        index = np.flatnonzero(self.contact[w])
        n = self.normal[w]
        fw = f[index]
        fn = rows_dot(fw, n)
        pushed = fn < 0.0  # a force pulling away gets no contact force: the particle leaves
        pressure = np.where(pushed, -fn, 0.0)
        ft = fw - fn[:, None] * n
        vw = v[index]
        vt = vw - rows_dot(vw, n)[:, None] * n
        speed = np.sqrt(row_dot(vt, vt))
        sliding = speed > 0.0
        with np.errstate(invalid="ignore", divide="ignore"):
            kinetic = -(self.mu_kinetic[w] * pressure / speed)[:, None] * vt
            ft_size = np.sqrt(row_dot(ft, ft))
            breakaway = ft - (self.mu_kinetic[w] * pressure / ft_size)[:, None] * ft
        holds = ft_size <= self.mu_static[w] * pressure
        stuck = np.where(holds[:, None], 0.0, breakaway)  # exactly zero: a stuck particle stays put
        new = np.where(sliding[:, None], ft + kinetic, stuck)
        f[index] = np.where(pushed[:, None], new, fw)
        return pressure, ft_size

    def contact_summary(self, v: np.ndarray, f_applied: np.ndarray) -> tuple[int, float]:
        """Number of resting contacts and the total normal force the walls push back with [N]."""
        total, f = 0.0, f_applied.copy()
        for w in np.flatnonzero(self.contact.any(axis=1)):
            total += float(self._contact_forces(w, v, f)[0].sum())
        return int(self.contact.sum()), total
