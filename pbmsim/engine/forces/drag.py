"""Viscous drag, f = −k v (the notes' ``p->f -= F->k * p->v``)."""

from __future__ import annotations

import numpy as np


class Drag:
    """Every drag entry of a scene as one per-particle coefficient array k [N·s/m]."""

    kind = "drag"
    velocity_dependent = True

    def __init__(self, k: np.ndarray):
        self.k = k[:, None]

    def add_forces(self, t, x, v, f):
        f -= self.k * v

    def potential_energy(self, t, x) -> float:
        return 0.0
