"""Damped springs between particle pairs, vectorized over every spring of the scene.

The notes' law, with dx = x_a − x_b, l = |dx|, n = dx/l, dv = v_a − v_b:

    f_a = −[ks (l − r) + kd (dv·n)] n,   f_b = −f_a

Two cases need care (HARD_CASES S9): the direction n is undefined when l = 0.

* Springs of rest length r = 0 use the linear form f_a = −ks dx − kd dv: its stiffness term is the
  exact limit of the law and no division is needed. Damping then acts on the whole relative
  velocity (the projected damping has no direction at l = 0), which is what a mouse spring wants.
* A spring with r > 0 whose ends coincide (l below 1e-12 of the scene's size) adds no force in
  that evaluation, instead of NaN. It is a measure-zero event; the next evaluation restores it.

Speed (issue 7, see docs/performance.md): springs that a generator laid out in families of one
index offset (a grid's rows, columns and diagonals, a chain) are *offset runs*, evaluated on
slices of the state with no gather and no scatter (``offset_runs.py``); the rest, and every
spring of a scene without long runs, go in gathered chunks. The law's per-spring arithmetic is one
function for both (``spring_law.scale_into``).

The chunked springs are evaluated in chunks of ``CHUNK`` springs into buffers allocated once,
so every temporary stays in the L2 cache and no array is allocated per evaluation (large
temporaries allocated anew at every step are mapped anew, page by page). Each chunk gathers both
ends with one ``np.take`` of rows and adds both ends' forces with one compiled CSR matvec
(``incidence.py``) — the fewest calls per spring, which is also what keeps a 10-particle chain
cheap. With more than ``FEW`` damped springs, positions and
velocities are first copied side by side so that one gathered item brings both (see
``_prepare_interleaved``). On a large scene the law is limited by memory traffic, not
arithmetic, so each chunk's bytes are kept few: the forces are written into gathered rows that
are dead by then, a parameter shared by a whole chunk is one float, and operations write into
one of their inputs where the algebra allows. On a small scene the cost is per call instead:
ufuncs get their output positionally (the keyword ``out=`` costs more per call) and reductions
are called as ``np.add.reduce`` and ``np.minimum.reduce`` (``a.min()`` goes through a Python
wrapper). Every path performs the same floating-point operations, and adds them into each
particle's accumulator in the order of ``evaluation_order``, which is the compiled backend's
loop: the two backends agree bit for bit.
"""

from __future__ import annotations

import numpy as np

from pbmsim.engine.forces.base import row_dot, scatter_add
from pbmsim.engine.forces.incidence import ChunkScatter, shared_buffers
from pbmsim.engine.forces.offset_runs import OffsetRuns, find_runs
from pbmsim.engine.forces.spring_law import (
    BROADCAST_MAX, FEW, columns, dot_columns, one_float_or_array, scale_into, sum_columns,
)

#: Springs per chunk: 8k springs keep what a chunk touches (about 1.3 MB) within one core's 2 MiB
#: L2, and are enough springs per call that the calls' own overhead stays small.
CHUNK = 8192


class Springs:
    kind = "spring"

    def __init__(self, a, b, ks, kd, rest, *, length_epsilon: float):
        a, b = np.asarray(a, np.int64), np.asarray(b, np.int64)
        ks, kd, rest = (np.asarray(arr, np.float64) for arr in (ks, kd, rest))
        # Sorted by first end, so one pass over the springs walks the particles once and the
        # rows it touches stay in cache (a generator's spring families would each sweep all of
        # them). The sum's order changes round-off only.
        first = np.minimum(a, b)
        if np.any(first[1:] < first[:-1]):
            order = np.argsort(first, kind="stable")
            a, b, ks, kd, rest = a[order], b[order], ks[order], kd[order], rest[order]
        del first
        linear = rest == 0.0
        law = None if not linear.any() else ~linear  # None: every spring follows the law (no copies)
        pick = (lambda arr: arr) if law is None else (lambda arr: arr[law])  # noqa: E731
        #: Index arrays of the law's springs (r > 0) and of the linear ones (r = 0).
        self.spring_a, self.spring_b = pick(a), pick(b)
        self.spring_ks, self.spring_kd, self.spring_rest = pick(ks), pick(kd), pick(rest)
        self.linear_a, self.linear_b = a[linear], b[linear]
        self.linear_ks, self.linear_kd = ks[linear][:, None], kd[linear][:, None]
        self.length_epsilon = length_epsilon
        self.velocity_dependent = bool(np.any(kd > 0))
        self.count = len(a)
        # ks·r once, so the law needs one multiply less per spring: f_a = −(ks − ks·r/l + kd (dv·dx)/l²) dx.
        self._ks_rest = self.spring_ks * self.spring_rest
        #: Whether any of the law's springs (r > 0) is damped: only then are velocities read.
        self.law_damped = bool(np.any(self.spring_kd > 0))
        # The springs in offset runs (a generated mesh's families, ``offset_runs.py``) go on slices
        # of the state; the rest in gathered chunks. Runs first, then chunks: the compiled backend adds
        # in that order too (``evaluation_order``).
        runs, rest = find_runs(self.spring_a, self.spring_b)
        parameters = (self.spring_ks, self.spring_kd, self._ks_rest)
        self._runs = OffsetRuns(runs, *parameters, damped=self.law_damped) if runs else None
        everything = len(rest) == len(self.spring_a)
        #: The chunked springs' (a, b, ks, kd, ks·r): those in no offset run.
        self._chunked = tuple(arr if everything else arr[rest] for arr in (self.spring_a, self.spring_b, *parameters))
        self._chunks: list[tuple] | None = None  # built on the first call, when d is known

    def evaluation_order(self) -> tuple[np.ndarray, ...]:
        """The law's springs as (a, b, ks, kd, ks·r) in the order ``add_forces`` adds their
        forces, with the fillers of offset runs as springs of ks = kd = 0 (``offset_runs.py``): a
        loop that adds spring by spring in this order gives this path's bits (the compiled
        backend)."""
        if self._runs is None:
            return self._chunked
        return tuple(np.concatenate(pair) for pair in zip(self._runs.evaluation_order(), self._chunked))

    #: ``add_forces`` takes ``state=``: the flat [x, v] array x and v are the halves of.
    takes_state = True

    def add_forces(self, t, x, v, f, state=None):
        if len(self.spring_a):
            self._add_law(x, v, f, state)
        if len(self.linear_a):
            dx = np.take(x, self.linear_a, axis=0) - np.take(x, self.linear_b, axis=0)
            dv = np.take(v, self.linear_a, axis=0) - np.take(v, self.linear_b, axis=0)
            fa = -self.linear_ks * dx - self.linear_kd * dv
            scatter_add(f, self.linear_a, fa)
            scatter_add(f, self.linear_b, -fa)

    def _prepare(self, n: int, d: int) -> None:
        """Per chunk: both ends' indices as one array (for one gather; in the split layout also
        shifted by n, their velocities' rows in the state), the chunk's scatter, its parameters
        and its views of the shared buffers — so the hot loop only unpacks a tuple."""
        chunk_a, chunk_b, chunk_ks, chunk_kd, chunk_ks_rest = self._chunked
        m = len(chunk_a)
        size = min(CHUNK, m)
        row = np.dtype((np.void, 8 * d))
        interleaved = self.law_damped and m > FEW
        # Per chunk of k: the gathered rows, 4·d·k floats — [x_a; x_b; v_a; v_b] rows of d, or
        # with ``interleaved`` [x_a v_a; x_b v_b] rows of 2d. The forces go into rows that are
        # dead by then (see incidence.py for why): the x_b and v_b rows (where dx·dx and dv·dx
        # were formed), or the whole second half ([x_b v_b], dead after the subtraction).
        gathered = np.empty(4 * size * d)
        scalars = np.empty((3, size))  # dx·dx (then l⁻²), dv·dx, l⁻¹ (then the scale) per spring
        ones, scratch = shared_buffers(size, d)
        chunks = []
        for start in range(0, m, size):
            s = slice(start, min(start + size, m))
            k = s.stop - s.start
            # The split layout's one take from the state also needs the velocities' rows (shifted
            # by n); the interleaved layout gathers [x v] rows by the ends alone.
            ends_of = [chunk_a[s], chunk_b[s]]
            both = np.concatenate(ends_of if interleaved else [*ends_of, ends_of[0] + n, ends_of[1] + n])
            ends = both[: 2 * k]  # a view: no second copy of the indices
            g = gathered[: 4 * d * k].reshape(4 * k, d)
            plus_at = 2 * k if interleaved else k
            # A law of one chunk adds −F as −1·(+F) (incidence.py: "signed"), sparing a pass.
            minus_at = None if m <= CHUNK else 3 * k
            scatter = ChunkScatter(chunk_a[s], chunk_b[s], g, plus_at, minus_at, ones, scratch)
            ex, ev = g[: 2 * k], g[2 * k :]
            parameters = (one_float_or_array(arr[s]) for arr in (chunk_ks, chunk_kd, chunk_ks_rest))
            chunks.append((
                ends, both, scatter.add, *parameters,
                g.view(row).reshape(-1), ex.view(row).reshape(-1), ev.view(row).reshape(-1),
                ex[:k], ex[k:], ev[:k], ev[k:], columns(ex[k:]), columns(ev[k:]), columns(ex[:k]),
                scatter.plus_f, columns(scatter.plus_f), scatter.minus_f, *scalars[:, :k], scalars[2, :k, None],
            ))
        self._chunks, self._shape, self._row = chunks, (n, d), row
        self._interleaved = None
        if interleaved:
            self._prepare_interleaved(n, d, chunks, gathered)

    def _prepare_interleaved(self, n: int, d: int, chunks: list[tuple], gathered: np.ndarray) -> None:
        """For many damped springs: each particle's x and v side by side in one (n, 2d) array,
        so one gathered item of 16·d bytes brings an end's position and velocity (half the
        items of the split layout's take, at the price of a copy of the state per evaluation).
        The gathered rows are
        [x_a v_a] for the chunk's first ends, then [x_b v_b]; dx and dv are taken in place in
        the first half and read as columns (1-D strided ufuncs are the fast ones here)."""
        both_rows = np.dtype((np.void, 16 * d))
        xv = np.empty((n, 2 * d))
        halves = xv.view(self._row).reshape(n, 2)  # [:, 0] the positions' rows, [:, 1] the velocities'
        chunk_views = []
        for chunk in chunks:
            ends = chunk[0]
            k = len(ends) // 2
            g = gathered[: 4 * d * k].reshape(2 * k, 2 * d)
            first, second = g[:k], g[k:]
            chunk_views.append((ends, g.view(both_rows).reshape(-1), first, second,
                                columns(first[:, :d]), columns(first[:, d:])))
        self._interleaved = (xv.view(both_rows).reshape(-1), halves[:, 0], halves[:, 1], chunk_views)

    def _add_law(self, x, v, f, state) -> None:
        eps2 = self.length_epsilon**2
        if self._runs is not None:
            self._runs.add_forces(x, v, f, state, eps2)
        if len(self._chunked[0]):
            self._add_chunks(x, v, f, state, eps2)

    def _add_chunks(self, x, v, f, state, eps2) -> None:
        """The chunked springs' forces (those in no offset run), gathered chunk by chunk."""
        if self._chunks is None or self._shape != x.shape:
            self._prepare(*x.shape)
        f_flat = f.reshape(-1)
        damped = self.law_damped
        if self._interleaved is not None:
            self._add_law_interleaved(x, v, f_flat, eps2)
            return
        # Rows viewed as one opaque d·8-byte item each, taken with mode="clip" (the indices were
        # checked at build time, and the default bounds check costs more than the copy): copying
        # whole items is a cheaper gather than np.take of float rows along axis 0.
        if damped and state is not None and state.flags.c_contiguous and state.size == 2 * x.size:
            # x and v are the two halves of the state: one take gets both ends' positions and
            # velocities (a call fewer per chunk, which counts on a small scene).
            state_rows, x_rows, v_rows = state.view(self._row), None, None
        else:
            state_rows, x_rows = None, _rows(x, self._row)
            v_rows = _rows(v, self._row) if damped else None
        for (ends, both, add_pair_forces, ks, kd, ks_rest, g_rows, ex_rows, ev_rows, dx, xb, dv, vb, xb_columns,
             vb_columns, dx_columns, plus_f, plus_columns, minus_f, inv_length2, dv_dx, inv_length,
             scale_column) in self._chunks:
            if state_rows is not None:
                state_rows.take(both, out=g_rows, mode="clip")
            else:
                x_rows.take(ends, out=ex_rows, mode="clip")
                if damped:
                    v_rows.take(ends, out=ev_rows, mode="clip")
            np.subtract(dx, xb, dx)
            np.multiply(dx, dx, xb)
            sum_columns(xb_columns, out=inv_length2)
            if damped:
                np.subtract(dv, vb, dv)
                np.multiply(dv, dx, vb)
                sum_columns(vb_columns, out=dv_dx)
            _scale_and_add(ks, kd, ks_rest, damped, eps2, dx, dx_columns, inv_length2, dv_dx, inv_length, scale_column,
                           plus_f, plus_columns, minus_f, add_pair_forces, f_flat)

    def _add_law_interleaved(self, x, v, f_flat, eps2) -> None:
        """``_add_law`` for many damped springs, gathering from [x v] rows (``_prepare_interleaved``):
        the same operations on the same numbers, so the same bits."""
        xv_rows, x_half, v_half, chunk_views = self._interleaved
        np.copyto(x_half, _rows(x, self._row))
        np.copyto(v_half, _rows(v, self._row))
        for chunk, (ends, g_rows, first, second, dx_columns, dv_columns) in zip(self._chunks, chunk_views):
            (_, _, add_pair_forces, ks, kd, ks_rest, *_, plus_f, plus_columns, minus_f, inv_length2, dv_dx,
             inv_length, scale_column) = chunk
            xv_rows.take(ends, out=g_rows, mode="clip")
            np.subtract(first, second, first)  # [dx dv] per spring
            dot_columns(dx_columns, dx_columns, out=inv_length2, scratch=inv_length)
            dot_columns(dv_columns, dx_columns, out=dv_dx, scratch=inv_length)
            _scale_and_add(ks, kd, ks_rest, True, eps2, None, dx_columns, inv_length2, dv_dx, inv_length, scale_column,
                           plus_f, plus_columns, minus_f, add_pair_forces, f_flat)

    def lengths(self, x, springs: slice = slice(None)) -> np.ndarray:
        """|x_a − x_b| [m] of the law's springs (or a slice of them), rows taken as opaque items
        as in ``_add_law``."""
        d = x.shape[1]
        rows = _rows(x, np.dtype((np.void, 8 * d)))
        dx = rows.take(self.spring_a[springs], mode="clip").view(np.float64).reshape(-1, d)
        dx -= rows.take(self.spring_b[springs], mode="clip").view(np.float64).reshape(-1, d)
        return np.sqrt(row_dot(dx, dx))

    def potential_energy(self, t, x) -> float:
        """Σ ½ ks (l − r)² [J] (for r = 0: ½ ks l²), summed chunk by chunk so that no temporary
        is the size of all springs (on a large cloth such temporaries would be the run's peak
        memory)."""
        energy = 0.0
        for start in range(0, len(self.spring_a), CHUNK):
            s = slice(start, start + CHUNK)
            stretch = self.lengths(x, s) - self.spring_rest[s]
            energy += 0.5 * float(np.sum(self.spring_ks[s] * stretch * stretch))
        if len(self.linear_a):
            dx = np.take(x, self.linear_a, axis=0) - np.take(x, self.linear_b, axis=0)
            energy += 0.5 * float(np.sum(self.linear_ks[:, 0] * row_dot(dx, dx)))
        return energy


def _rows(a: np.ndarray, row: np.dtype) -> np.ndarray:
    """(n, d) float64 as n opaque items of d·8 bytes (a view when ``a`` is C-contiguous)."""
    if not a.flags.c_contiguous:
        a = np.ascontiguousarray(a)
    return a.view(row).reshape(-1)


def _scale_and_add(ks, kd, ks_rest, damped, eps2, dx, dx_columns, inv_length2, dv_dx, inv_length, scale_column,
                   plus_f, plus_columns, minus_f, add_pair_forces, f_flat) -> None:
    """The rest of the law for one chunk, from l² (in ``inv_length2``) and dv·dx: the scale
    (``spring_law.scale_into``), the forces ±scale·dx and their scatter. ``dx`` (k, d) may be
    None (the interleaved layout, any chunk size): then only its columns are read. ``ks``, ``kd``,
    ``ks_rest`` are per-spring arrays or one float for the chunk."""
    scale = scale_into(ks, kd, ks_rest, damped, eps2, inv_length2, dv_dx, inv_length)
    if dx is None or len(scale) > BROADCAST_MAX:
        # Per column: a ufunc on a (k, d) array that is not contiguous loops over rows of d, which
        # is slower than one loop over each 1-D column.
        for column, out in zip(dx_columns, plus_columns):
            np.multiply(column, scale, out)
    else:  # but on a few springs, one call is cheaper than d
        np.multiply(dx, scale_column, plus_f)  # scale_column: inv_length as (k, 1), made once
    if minus_f is not None:  # else the scatter adds −1·(+F) to the first ends
        np.negative(plus_f, minus_f)
    add_pair_forces(f_flat)
