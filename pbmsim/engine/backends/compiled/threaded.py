"""The compiled kernels on several threads (numba ``prange``), bit-identical for any thread count.

The sequential kernels (``kernels``) add each spring's force into both ends' accumulator rows,
spring by spring; on threads, two springs sharing a particle would race. Here the particles are
cut into contiguous *parts* (``partition``), one a thread, and each part's thread walks the
spring slots that touch its particles in the sequential loop's order (its *spans*: ranges of
slots, ascending), computing each slot's force with ``kernels``' own spring loops and adding
it only into the ends that are its own. A spring across two parts is computed by both
(the same bits twice). Every particle thus receives gravity, drag and then its springs' ±F in
exactly the order of the sequential loop, whichever thread runs it and however many run: the
forces, and so the states, are bit-identical for 1, 2 or more threads, to ``kernels`` and to
the numpy path. Fillers (slots of ks = kd = 0, force ±0) are walked like any slot: a ±0 can
change the sign of a zero sum, so they keep their place.

A step of ``symplectic_euler_steps`` is two parallel loops, the forces and then the update in
place, each thread on its part's rows (two joins a step: writing the new state into a second
buffer would need one, but its extra memory traffic cost more than the join on 2 cores). No
atomics and no floating-point reduction: the only value combined across threads is the count of
non-finite particles, an integer. No ``fastmath`` (no FMA, no reassociation); ``cache=True``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from pbmsim.engine.backends.compiled.kernels import grid_step, kick_drift, springs_3d, springs_any_d, start_rows


@njit(cache=True, nogil=True, inline="always")
def _part_forces(p, x, v, f, weight, drag, a, b, ks, kd, ks_rest, damped, eps2, bounds, span_start, spans):
    """Part p's rows of f: gravity, drag and springs [N]. Part p owns rows bounds[p]..bounds[p+1]−1
    and walks the slot ranges spans[span_start[p]:span_start[p+1]], ascending: (first, last, ends
    of each slot in the part, 1 or 2)."""
    lo, hi = np.uint64(bounds[p]), np.uint64(bounds[p + 1])  # unsigned, as the ends are
    start_rows(lo, hi, v, f, weight, drag)
    for q in range(span_start[p], span_start[p + 1]):
        first, last, own = spans[q, 0], spans[q, 1], spans[q, 2] == 2
        if x.shape[1] == 3:
            springs_3d(lo, hi, first, last, own, x, v, f, a, b, ks, kd, ks_rest, damped, eps2)
        else:
            springs_any_d(lo, hi, first, last, own, x, v, f, a, b, ks, kd, ks_rest, damped, eps2)


@njit(cache=True, nogil=True, parallel=True)
def accumulate(x, v, f, weight, drag, a, b, ks, kd, ks_rest, damped, eps2, bounds, span_start, spans):
    """``kernels.accumulate`` with the parts on threads: clear f and add gravity, drag and
    springs [N] (``_part_forces``)."""
    for p in prange(bounds.shape[0] - 1):
        _part_forces(p, x, v, f, weight, drag, a, b, ks, kd, ks_rest, damped, eps2, bounds, span_start, spans)


@njit(cache=True, nogil=True, parallel=True)
def _kick_drift(x, v, f, h, fixed, inv_mass, bounds):
    """The symplectic Euler update of ``kernels.symplectic_euler_steps`` in place, each part's
    rows on its thread; returns how many particles it left with a non-finite x or v."""
    bad = 0
    for p in prange(bounds.shape[0] - 1):
        for i in range(bounds[p], bounds[p + 1]):
            bad += 0 if kick_drift(i, h, x, v, f, fixed, inv_mass) else 1  # an integer: any order gives it
    return bad


@njit(cache=True, nogil=True)
def symplectic_euler_steps(y, t0, k, dt, target, slack, max_steps, fixed, inv_mass, f, weight, drag, a, b, ks, kd,
                           ks_rest, damped, eps2, bounds, span_start, spans):
    """``kernels.symplectic_euler_steps`` with both halves of each step on the parts' threads
    (``accumulate``, then ``_kick_drift``): the same steps, arguments (then the parts) and result."""
    n, d = f.shape
    x = y[: n * d].reshape((n, d))
    v = y[n * d:].reshape((n, d))
    steps = 0
    while t0 + k * dt < target - slack * dt and steps != max_steps:
        h, whole = grid_step(t0, k, dt, target, slack)
        accumulate(x, v, f, weight, drag, a, b, ks, kd, ks_rest, damped, eps2, bounds, span_start, spans)
        if _kick_drift(x, v, f, h, fixed, inv_mass, bounds):
            return steps, t0, k, False
        t0, k = (t0, k + 1) if whole else (target, 0)
        steps += 1
    return steps, t0, k, True


def partition(a: np.ndarray, b: np.ndarray, n: int, parts: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The parts of ``accumulate`` for springs (a, b) in evaluation order over n particles:
    (bounds, span_start, spans). The particles are cut into ``parts`` contiguous ranges of about
    equal work (a particle's springs, plus one for its own update); each part's spans are the
    maximal ranges of consecutive slots with the same number of ends in it (1 or 2)."""
    work = np.bincount(a, minlength=n) + np.bincount(b, minlength=n) + 1
    total = np.cumsum(work)
    cuts = np.searchsorted(total, total[-1] * np.arange(1, parts) / parts) if n else np.zeros(parts - 1, np.int64)
    bounds = np.concatenate([[0], cuts, [n]]).astype(np.int64)
    spans, counts = [], [0]
    for p in range(parts):
        lo, hi = bounds[p], bounds[p + 1]
        ends = ((a >= lo) & (a < hi)).view(np.int8) + ((b >= lo) & (b < hi)).view(np.int8)
        edges = np.flatnonzero(np.diff(ends, prepend=-1, append=-1))  # where a range starts, and m
        first, last = edges[:-1], edges[1:]
        kind = ends[first]
        keep = kind > 0
        spans.append(np.stack([first[keep], last[keep], kind[keep]], axis=1))
        counts.append(int(keep.sum()))
    return bounds, np.cumsum(counts).astype(np.int64), np.concatenate(spans).astype(np.int64).reshape(-1, 3)
