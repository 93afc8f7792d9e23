"""Position- and time-dependent force fields: uniform, radial, vortex, sinusoidal wind, expressions.

Each field entry acts on a selection of particles. Entries of one kind are held by one object and
each is evaluated vectorized over its particles. Fields are treated as non-conservative in the
energy bookkeeping (wind and expressions may depend on time and velocity).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from pbmsim import portable
from pbmsim.portable.products import LARGEST, whole_power

Law = Callable[[float, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class FieldEntry:
    """One field of the scene: its law and the particles it acts on."""

    law: Law
    #: Global indices of the particles it acts on; None means every particle (no gather needed).
    index: np.ndarray | None
    #: Masses [kg] of those particles (the expressions' ``m``).
    mass: np.ndarray
    #: Multiply the law by the mass: the law is then an acceleration [m/s²].
    mass_scaled: bool = False
    velocity_dependent: bool = False

    def force(self, t: float, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        force = self.law(t, x, v, self.mass)
        return self.mass[:, None] * force if self.mass_scaled else force


class Fields:
    """Every field entry of one kind ("field:radial", …)."""

    def __init__(self, kind: str, entries: list[FieldEntry]):
        self.kind = f"field:{kind}"
        self.entries = entries
        self.velocity_dependent = any(e.velocity_dependent for e in entries)

    def add_forces(self, t, x, v, f):
        for entry in self.entries:
            if entry.index is None:
                f += entry.force(t, x, v)
            else:
                # Selections hold each particle once (the builder de-duplicates them), so a plain
                # fancy-index add is a correct scatter here.
                xs, vs = np.take(x, entry.index, axis=0), np.take(v, entry.index, axis=0)
                f[entry.index] += entry.force(t, xs, vs)

    def potential_energy(self, t, x) -> float:
        return 0.0


def inverse_power(r2: np.ndarray, exponent: float) -> np.ndarray:
    """r2^(−exponent) for r2 > 0 with the same bits on every CPU. A whole or half exponent up to
    4.5 (every integer falloff up to 8) is products, a sqrt and a division (within 4 ulp); any
    other goes through ``pbmsim.portable.power`` (within 1 ulp)."""
    twice = 2.0 * exponent
    if twice != int(twice) or abs(twice) > 2 * LARGEST + 1:
        return portable.power(r2, -exponent)
    m = abs(int(twice))
    base = whole_power(r2, m // 2)
    if m % 2:
        base = base * np.sqrt(r2)
    return 1.0 / base if twice > 0 else base


def uniform(force: np.ndarray) -> Law:
    """f = F."""
    return lambda t, x, v, m: np.broadcast_to(force, x.shape)


def radial(center: np.ndarray, strength: float, falloff: float, core: float) -> Law:
    """f = s d / (|d|² + core²)^((p+1)/2), d = x − c; zero at the centre when core = 0."""
    exponent = 0.5 * (falloff + 1.0)

    def law(t, x, v, m):
        d = x - center
        r2 = np.sum(d * d, axis=1) + core * core
        factor = np.where(r2 > 0.0, inverse_power(r2, exponent), 0.0)
        return (strength * factor)[:, None] * d

    return law


def vortex(center: np.ndarray, axis: np.ndarray, strength: float, falloff: float, core: float) -> Law:
    """f = s (â × d) / (|d⊥|² + core²)^(p/2); in 2-D â = +z, so â × d = (−d_y, d_x)."""
    exponent = 0.5 * falloff

    def law(t, x, v, m):
        d = x - center
        if x.shape[1] == 2:
            turn = np.stack([-d[:, 1], d[:, 0]], axis=1)
        else:
            turn = np.cross(axis, d)
        # |â × d| = |d⊥| because â is a unit vector.
        r2 = np.sum(turn * turn, axis=1) + core * core
        factor = np.where(r2 > 0.0, inverse_power(r2, exponent), 0.0)
        return (strength * factor)[:, None] * turn

    return law


def wind(amplitude: np.ndarray, omega: float, phase: float) -> Law:
    """f = F0 sin(Ω t + φ), evaluated at the stage time the solver passes (S14 catches it)."""
    return lambda t, x, v, m: np.broadcast_to(amplitude * portable.sin(omega * t + phase), x.shape)


def expression(components: list, dim: int) -> Law:
    """f = (fx, fy[, fz]) from compiled expressions over x, y, z, vx, vy, vz, t, m."""
    axes = "xyz"[:dim]

    def law(t, x, v, m):
        env = {"t": t, "m": m}
        for k, axis in enumerate(axes):
            env[axis] = x[:, k]
            env["v" + axis] = v[:, k]
        size = x.shape[0]
        with np.errstate(all="ignore"):
            return np.stack([c(env, size) for c in components], axis=1)

    return law
