"""Damped springs between particle pairs, vectorized over every spring of the scene.

The notes' law, with dx = x_a − x_b, l = |dx|, n = dx/l, dv = v_a − v_b:

    f_a = −[ks (l − r) + kd (dv·n)] n,   f_b = −f_a

Two cases need care (HARD_CASES S9): the direction n is undefined when l = 0.

* Springs of rest length r = 0 use the linear form f_a = −ks dx − kd dv: its stiffness term is the
  exact limit of the law and no division is needed. Damping then acts on the whole relative
  velocity (the projected damping has no direction at l = 0), which is what a mouse spring wants.
* A spring with r > 0 whose ends coincide (l below 1e-12 of the scene's size) adds no force in
  that evaluation, instead of NaN. It is a measure-zero event; the next evaluation restores it.

The law is computed as f_b = scale·dx with scale = ks − ks·r/l + kd (dv·dx)/l²
(``spring_law.scale_into``). A generated mesh's springs (a grid's rows, columns and diagonals, a
chain of many links) are evaluated on slices of the state (``backends/offset_runs.py``); the
others are gathered by index and added with ``np.add.at``, spring by spring, −F into the first
end and then +F into the second. Runs first, then the gathered springs: ``evaluation_order`` is
that order, and the compiled backend adds in it too, so every path gives the same bits.
"""

from __future__ import annotations

import numpy as np

from pbmsim.engine.backends.offset_runs import OffsetRuns, find_runs
from pbmsim.engine.backends.spring_law import scale_into
from pbmsim.engine.forces.base import row_dot, scatter_add, squared_norms


class Springs:
    kind = "spring"

    def __init__(self, a, b, ks, kd, rest, *, length_epsilon: float):
        a, b = np.asarray(a, np.int64), np.asarray(b, np.int64)
        ks, kd, rest = (np.asarray(arr, np.float64) for arr in (ks, kd, rest))
        # Sorted by first end, so one pass over the springs walks the particles once and the
        # rows it touches stay in cache. The sum's order changes round-off only.
        first = np.minimum(a, b)
        if np.any(first[1:] < first[:-1]):
            order = np.argsort(first, kind="stable")
            a, b, ks, kd, rest = a[order], b[order], ks[order], kd[order], rest[order]
        del first
        linear = rest == 0.0
        # Copies only when some springs are linear: on a large cloth these arrays are much of the
        # memory a run needs at its peak (while the runs are found, below).
        pick = (lambda arr: arr[~linear]) if linear.any() else (lambda arr: arr)  # noqa: E731
        #: The law's springs (r > 0): ends, ks [N/m], kd [N·s/m], r [m].
        self.spring_a, self.spring_b = pick(a), pick(b)
        self.spring_ks, self.spring_kd, self.spring_rest = pick(ks), pick(kd), pick(rest)
        #: The linear springs (r = 0): ends, and ks, kd as (m, 1) columns.
        self.linear_a, self.linear_b = a[linear], b[linear]
        self.linear_ks, self.linear_kd = ks[linear][:, None], kd[linear][:, None]
        self.length_epsilon = length_epsilon
        self.velocity_dependent = bool(np.any(kd > 0))
        self.count = len(a)
        #: Whether any of the law's springs is damped: only then are velocities read.
        self.law_damped = bool(np.any(self.spring_kd > 0))
        parameters = (self.spring_ks, self.spring_kd, self.spring_ks * self.spring_rest)
        runs, rest_of = find_runs(self.spring_a, self.spring_b)
        #: The law's springs that lie in offset runs, or None.
        self.runs = OffsetRuns(runs, *parameters, damped=self.law_damped) if runs else None
        every = len(rest_of) == len(self.spring_a)
        #: The law's springs in no run, gathered by index: (a, b, ks, kd, ks·r).
        self.gathered = tuple(arr if every else arr[rest_of] for arr in (self.spring_a, self.spring_b, *parameters))
        self._slots: dict[int, np.ndarray] = {}  # per dimension: flat indices −F, +F per spring

    def evaluation_order(self) -> tuple[np.ndarray, ...]:
        """The law's springs as (a, b, ks, kd, ks·r) in the order ``add_forces`` adds their
        forces, the fillers of offset runs included as springs of ks = kd = 0: a loop that adds
        spring by spring in this order gives this path's bits (the compiled backend)."""
        if self.runs is None:
            return self.gathered
        return tuple(np.concatenate(pair) for pair in zip(self.runs.evaluation_order(), self.gathered))

    def add_forces(self, t, x, v, f):
        eps2 = self.length_epsilon**2
        if self.runs is not None:
            self.runs.add_forces(x, v, f, eps2)
        if len(self.gathered[0]):
            self._add_gathered(x, v, f, eps2)
        if len(self.linear_a):
            dx = np.take(x, self.linear_a, axis=0) - np.take(x, self.linear_b, axis=0)
            dv = np.take(v, self.linear_a, axis=0) - np.take(v, self.linear_b, axis=0)
            fa = -self.linear_ks * dx - self.linear_kd * dv
            scatter_add(f, self.linear_a, fa)
            scatter_add(f, self.linear_b, -fa)

    def _add_gathered(self, x, v, f, eps2) -> None:
        """The law on the springs in no run: both ends gathered, forces added in spring order."""
        a, b, ks, kd, ks_rest = self.gathered
        m, d = len(a), x.shape[1]
        dx = np.take(x, a, axis=0)
        dx -= np.take(x, b, axis=0)
        length2 = row_dot(dx, dx)  # summed left to right, as the compiled kernels do
        dv_dx = None
        if self.law_damped:
            dv = np.take(v, a, axis=0)
            dv -= np.take(v, b, axis=0)
            dv_dx = row_dot(dv, dx)
        scale = scale_into(ks, kd, ks_rest, self.law_damped, eps2, length2, dv_dx, np.empty(m))
        pair = np.empty((m, 2, d))  # per spring: −F for the first end, +F for the second
        np.multiply(dx, scale[:, None], pair[:, 1])
        np.negative(pair[:, 1], pair[:, 0])
        if d not in self._slots:
            self._slots[d] = (np.stack([a, b], axis=1)[:, :, None] * d + np.arange(d)).reshape(-1)
        if f.flags.c_contiguous:
            np.add.at(f.reshape(-1), self._slots[d], pair.reshape(-1))
        else:
            slots = self._slots[d]
            np.add.at(f, (slots // d, slots % d), pair.reshape(-1))

    def lengths(self, x, springs: slice = slice(None)) -> np.ndarray:
        """|x_a − x_b| [m] of the law's springs (or a slice of them)."""
        dx = np.take(x, self.spring_a[springs], axis=0) - np.take(x, self.spring_b[springs], axis=0)
        return np.sqrt(squared_norms(dx))

    def potential_energy(self, t, x) -> float:
        """Σ ½ ks (l − r)² [J] (for r = 0: ½ ks l²), summed in blocks so that no temporary is the
        size of all springs (on a large cloth such temporaries would be the run's peak memory)."""
        energy = 0.0
        for start in range(0, len(self.spring_a), ENERGY_BLOCK):
            s = slice(start, start + ENERGY_BLOCK)
            stretch = self.lengths(x, s) - self.spring_rest[s]
            energy += 0.5 * float(np.add.reduce(self.spring_ks[s] * stretch * stretch))
        if len(self.linear_a):
            dx = np.take(x, self.linear_a, axis=0) - np.take(x, self.linear_b, axis=0)
            energy += 0.5 * float(np.add.reduce(self.linear_ks[:, 0] * squared_norms(dx)))
        return energy


#: Springs per block of the energy sum.
ENERGY_BLOCK = 8192
