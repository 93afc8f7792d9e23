"""Constant gravity, f = m g (the notes' ``p->f += p->m * F->G``)."""

from __future__ import annotations

import numpy as np


class Gravity:
    """Every gravity entry of a scene, folded into one per-particle force array.

    Gravity is constant, so m·g is computed once at build time and added in each evaluation."""

    kind = "gravity"
    velocity_dependent = False

    def __init__(self, weight: np.ndarray, free: np.ndarray):
        #: m·g per particle [N], shape (n, d); zero where no gravity entry applies.
        self.weight = weight
        # m·g with zeros on nails (``free`` is False there; a nail stores no potential energy that
        # changes): the potential is one dot product over all particles, no copy of free rows.
        self._free_weight = np.where(free[:, None], weight, 0.0).reshape(-1)

    def add_forces(self, t, x, v, f):
        f += self.weight

    def potential_energy(self, t, x) -> float:
        """−Σ m g·x over free particles [J]."""
        return -float(np.add.reduce(self._free_weight * x.reshape(-1)))
