"""Springs that join particle p to p + o over a long run of p ("offset runs"), evaluated on
contiguous slices of the state: no gather and no scatter.

A generator numbers a mesh's particles so that each family of springs has one index offset:
on an nx-wide grid the horizontal springs join p to p + 1 for every p but the last of each row,
the vertical ones p to p + nx, the shear ones p to p + nx ± 1; a chain's join p to p + 1. For
such a run the first ends' positions are one slice of the state, x[p0 : p1], and the second
ends' the same slice shifted by o, so dx and dv are one subtraction of two slices each, and the
forces are added by one in-place addition into f[p0 + o : p1 + o] and one subtraction from
f[p0 : p1]. The other springs (``forces/spring.py``) gather both ends' rows and scatter their
forces by index; a run spares both, so it reads and writes fewer bytes per spring.

A run may have holes (the missing spring at the end of each grid row): its slots cover every p
from its first to its last end, and a slot without a spring is a *filler* whose scale is 0 —
its force is then ±0 (dx·0) and adds nothing. Fillers have ks = kd = ks·r = 0, so where a
block's parameters are arrays their scale comes out +0 by itself; where a block shares one
float per parameter it is set to 0. The compiled backend is handed the same slots, fillers
included (``evaluation_order``), and computes the same ±0, so the two backends still agree bit
for bit.

Order (why the bits match the compiled loop): the slots are evaluated in blocks of about
``BLOCK`` (each run cut into as many pieces as there are blocks, so a block touches one band of
particles and its temporaries stay in cache). Per piece the second ends are added before the
first ends are subtracted. A particle p is at most one piece's first end (slot p) and one
piece's second end (slot p − o) per run; within one piece the slot p − o comes first in slot
order, and its +F is added first — the order in which a loop over the slots adds them.
"""

from __future__ import annotations

import numpy as np

from pbmsim.engine.backends.spring_law import BROADCAST_MAX, columns, one_float_or_array, scale_into, sum_columns

#: Slots per block: as a chunk of gathered springs, 8k keeps a block's temporaries (dx, dv, three
#: scalars: 8·(3d + 3) bytes per slot) within one core's L2 together with the rows they read.
BLOCK = 8192
#: A run needs at least this many springs (or all of them, when there are fewer): each costs
#: three numpy calls per evaluation of its own, which a few springs are cheaper without (gathered,
#: they share the gather's calls), unless the run is all there is (a short chain).
MIN_RUN = 128
#: A run may have at most this many fillers per spring (work spent on nothing), and a hole of
#: at most ``MAX_HOLE`` slots; a larger hole ends the run.
MAX_FILLERS_PER_SPRING = 0.5
MAX_HOLE = 4


def find_runs(a: np.ndarray, b: np.ndarray) -> tuple[list[tuple[int, int, np.ndarray]], np.ndarray]:
    """The offset runs among springs (a, b) and the springs left out of them.

    Returns ``(runs, rest)``: each run as (first, offset, springs) — slot i joins particle
    first + i to first + i + offset, and ``springs[i]`` is the index of its spring in (a, b),
    or −1 for a filler — and ``rest``, the indices of the springs in no run, in their order.
    A spring is in a run with its lower-numbered end first (the law is symmetric in its ends,
    and x_b − x_a is −(x_a − x_b) exactly). A second spring between the same two particles and
    a spring from a particle to itself stay in ``rest``."""
    # Memory: this runs at build time beside the scene's other arrays, and on a large cloth its
    # temporaries were the run's peak; so int32 where the indices fit, and few arrays alive.
    index = np.int32 if max(len(a), int(np.max(a, initial=0)), int(np.max(b, initial=0))) < 2**31 - 1 else np.int64
    lo = np.minimum(a, b, out=np.empty(len(a), index), casting="same_kind")
    offset = np.maximum(a, b, out=np.empty(len(a), index), casting="same_kind")
    offset -= lo
    order = np.lexsort((lo, offset)).astype(index)  # by offset, then first end; ties keep spring order
    lo, offset = lo[order], offset[order]
    # Candidates: one spring per (first end, offset), none from a particle to itself.
    keep = offset > 0
    keep[1:] &= (lo[1:] != lo[:-1]) | (offset[1:] != offset[:-1])
    order, lo, offset = order[keep], lo[keep], offset[keep]
    del keep
    runs: list[tuple[int, int, np.ndarray]] = []
    in_run = np.zeros(len(a), bool)
    if len(order):
        breaks = np.flatnonzero((np.diff(offset) != 0) | (np.diff(lo) > MAX_HOLE + 1)) + 1
        starts, stops = np.r_[0, breaks], np.r_[breaks, len(order)]
        counts = stops - starts
        slots = lo[stops - 1].astype(np.int64) - lo[starts] + 1
        kept = (counts >= min(MIN_RUN, len(a))) & (slots - counts <= MAX_FILLERS_PER_SPRING * counts)
        for start, stop, size in zip(starts[kept], stops[kept], slots[kept]):
            first = int(lo[start])
            springs = np.full(int(size), -1, index)
            springs[lo[start:stop] - first] = order[start:stop]
            runs.append((first, int(offset[start]), springs))
            in_run[order[start:stop]] = True
    return runs, np.flatnonzero(~in_run)


class OffsetRuns:
    """The law's springs that lie in offset runs (``find_runs``), with their parameters (ks
    [N/m], kd [N·s/m], ks·r [N]) per spring, evaluated block by block on slices of the state."""

    def __init__(self, runs, ks, kd, ks_rest, *, damped: bool):
        total = sum(len(springs) for _, _, springs in runs)
        blocks = max(1, -(-total // BLOCK))
        self._damped = damped
        #: Per block: its pieces as (first end, offset, slot count, slots' springs; −1 a filler).
        self.layout = []
        for j in range(blocks):
            pieces = []
            for first, offset, springs in runs:
                lo, hi = len(springs) * j // blocks, len(springs) * (j + 1) // blocks
                if hi > lo:
                    pieces.append((first + lo, offset, hi - lo, springs[lo:hi]))
            self.layout.append(pieces)
        self._parameters = (ks, kd, ks_rest)
        self._blocks: list[tuple] | None = None  # built on the first call, when d is known
        self._f = None

    def evaluation_order(self) -> tuple[np.ndarray, ...]:
        """Every slot as a spring (a, b, ks, kd, ks·r) in the order its force is added, fillers
        with ks = kd = ks·r = 0: what a loop over springs must add, in this order, to give the
        bits of ``add_forces`` (the compiled backend's loop)."""
        pieces = [piece for block in self.layout for piece in block]
        a = np.concatenate([np.arange(first, first + size) for first, _, size, _ in pieces])
        b = np.concatenate([np.arange(first + offset, first + offset + size) for first, offset, size, _ in pieces])
        springs = np.concatenate([s for *_, s in pieces])
        return (a, b, *(_per_slot(parameter, springs) for parameter in self._parameters))

    def _prepare(self, d: int) -> None:
        """Per block: the slices of the state its pieces read, its buffers' views, and its
        parameters per slot (one float when the block's springs share it)."""
        slots = max(sum(size for _, _, size, _ in pieces) for pieces in self.layout)
        buffers = np.empty((4, slots, d))  # dx (then the forces), dv, and their products with dx
        scalars = np.empty((3, slots))  # l² (then l⁻²), dv·dx, l⁻¹ (then the scale)
        rows = 2 if self._damped else 1  # the state's rows read: x, and v when damped
        self._blocks = []
        for pieces in self.layout:
            m = sum(size for _, _, size, _ in pieces)
            views, position = [], 0
            for first, offset, size, _ in pieces:
                a_part = slice(d * first, d * (first + size))
                b_part = slice(d * (first + offset), d * (first + offset + size))
                differences = buffers[:rows, position : position + size].reshape(rows, size * d)
                forces = buffers[0, position : position + size].reshape(-1)
                views.append((a_part, b_part, differences, forces))
                position += size
            springs = np.concatenate([s for *_, s in pieces])
            real = springs >= 0
            shared = [one_float_or_array(parameter[springs[real]]) for parameter in self._parameters]
            parameters = [one if isinstance(one, float) else _per_slot(parameter, springs)
                          for one, parameter in zip(shared, self._parameters)]
            # Fillers have ks = kd = ks·r = 0 in per-slot arrays, so their scale comes out +0 by
            # itself (as in the compiled loop, which computes it the same way); a float shared by
            # the block is set to 0 at them instead.
            floats = any(isinstance(p, float) for p in parameters)
            fillers = np.flatnonzero(~real) if floats and not real.all() else None
            dx = buffers[0, :m]
            # [dx; dv]·dx in one product, summed over components for l² and dv·dx at once.
            factors, products, sums = buffers[:rows, :m], buffers[2 : 2 + rows, :m], scalars[:rows, :m]
            # On a few slots the forces are one (m, d)·(m, 1) product (per-call overhead rules);
            # on more, d products of 1-D columns (a ufunc on (m, d) rows of 3 is the slow loop).
            force_as = (dx, scalars[2, :m, None]) if m <= BROADCAST_MAX else (columns(dx), scalars[2, :m])
            self._blocks.append((
                views, dx, factors, products, tuple(products[..., c] for c in range(d)), sums, force_as,
                *scalars[:, :m], *parameters, fillers,
            ))
        self._d = d
        self._f = None

    def _bind(self, f: np.ndarray) -> None:
        """The accumulator's slices per piece, made once (the run loop passes the same ``f``)."""
        f_flat, d = f.reshape(-1), self._d
        self._f_views = [
            [(f_flat[d * first : d * (first + size)], f_flat[d * (first + offset) : d * (first + offset + size)])
             for first, offset, size, _ in pieces]
            for pieces in self.layout
        ]
        self._f = f

    def add_forces(self, x: np.ndarray, v: np.ndarray, f: np.ndarray, eps2: float) -> None:
        """Add the runs' spring forces [N] into ``f`` (n, d, C-contiguous), for positions ``x``
        [m] and velocities ``v`` [m/s]; a spring whose l² is at most ``eps2`` [m²] adds none."""
        d = x.shape[1]
        if self._blocks is None or self._d != d:
            self._prepare(d)
        if self._f is not f:
            self._bind(f)
        damped = self._damped
        # Flat views (copies only of a strided x or v): a piece's ends are two slices of each.
        flat = [np.ascontiguousarray(x).reshape(-1)] + ([np.ascontiguousarray(v).reshape(-1)] if damped else [])
        for block, f_views in zip(self._blocks, self._f_views):
            (views, dx, factors, products, product_columns, sums, (force_of, scale_as), length2, dv_dx, inv_length,
             ks, kd, ks_rest, fillers) = block
            for a_part, b_part, differences, _ in views:
                for values, difference in zip(flat, differences):  # dx (and dv) = end a − end b
                    np.subtract(values[a_part], values[b_part], difference)
            # dx·dx (and dv·dx): one product, summed left to right (the compiled kernels' order).
            np.multiply(factors, dx, products)
            sum_columns(product_columns, out=sums)
            scale_into(ks, kd, ks_rest, damped, eps2, length2, dv_dx, inv_length, fillers)
            # The force on the second end, F = scale·dx, in dx's place.
            if isinstance(force_of, tuple):
                for column in force_of:
                    np.multiply(column, scale_as, column)
            else:
                np.multiply(force_of, scale_as, force_of)
            for (*_, forces), (f_a, f_b) in zip(views, f_views):
                np.add(f_b, forces, f_b)  # second ends first: see the module's docstring
                np.subtract(f_a, forces, f_a)


def _per_slot(parameter: np.ndarray, springs: np.ndarray) -> np.ndarray:
    """A spring parameter per slot (``springs``: a spring's index per slot, −1 for a filler),
    0 at the fillers."""
    values = np.zeros(len(springs))
    real = springs >= 0
    values[real] = parameter[springs[real]]
    return values
