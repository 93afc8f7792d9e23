"""Adding a chunk of spring forces into the accumulator: f[a] −= F, f[b] += F, spring by spring.

The order is fixed — for every accumulator entry, its springs in spring order, the first end's
−F before the second end's +F — because the compiled backend adds in that order too and the two
backends give the same bits (a different order changes round-off).

The chunk's forces are read as rows of an (R, d) buffer ``source``: +F (for the second ends) as
the k rows from ``plus_at``, −F (for the first ends) as the k rows from ``minus_at``. The spring
law writes them there (``plus_f``, ``minus_f``), into rows of its gather buffer that are dead by
then, so that no separate force array competes for the cache.

Two ways to add in that order:

* **CSR matvec** (scipy's ``csr_matvecs`` kernel, f += A·source with A the chunk's 0/1 incidence
  matrix, one row per particle the chunk touches, one entry per spring end; each entry adds a
  whole row of d components): one compiled pass, each particle's entries in spring order.
  Cheaper than the ``np.add.at`` path below on a cloth's large chunks and on a short chain
  alike, since ``np.add.at`` handles its elements one by one. Its cost also grows with the
  particles the chunk spans, so it is used when those are not many more than its entries — any
  mesh numbered in order; springs between particles far apart in numbering use:
* **1-D ``np.add.at``** of the same values in the same order.

A's entries are all 1 (so one shared array of ones serves every chunk, instead of 8 bytes of ±1
per entry), which is why the first ends get −F: multiplying by 1 is exact, and x + (−F) is x − F
exactly, so A·source adds what ``np.add.at`` adds. An entry per spring end rather than per
component (scipy's ``csr_matvec`` on d times as many entries) reads 24 bytes of index and ones
per spring instead of 72: a large cloth's evaluation is limited by memory traffic, so every
byte not read is time saved (so are the forces in dead gather rows, and spring.py's other byte
cuts).

A law of one chunk (a small scene, all in cache) is ``signed`` instead: its entries are −1 for
the first ends and +1 for the second, both reading +F, so the law need not form −F. Its entries
array is then no larger than the shared ones, and the pass that negated +F is gone. Exact too:
(−1)·F is −F.
"""

from __future__ import annotations

import functools
import importlib.machinery
import importlib.util
from pathlib import Path

import numpy as np

#: CSR is used while the rows a chunk spans are at most this many times its entries (a cloth's
#: chunk spans about a quarter as many rows as it has entries).
SPAN_PER_ENTRY = 1.0


class ChunkScatter:
    """``add(f_flat)`` adds one chunk's forces into a flat (n·d) accumulator: ``plus_f`` (+F, k
    rows of d) to the second ends and ``minus_f`` (−F) to the first ends, both rows of the (R, d)
    C-contiguous array ``source`` from rows ``plus_at`` and ``minus_at`` (they must not overlap).
    With ``minus_at=None`` (*signed*) there is no −F block (``minus_f`` is None): the first ends
    get −1 times +F.

    ``ones`` (1.0s, at least 2·k) and ``scratch`` (at least 2·d·k floats) are shared by all chunks
    (from ``shared_buffers``), so that no chunk holds a per-spring array of values (a signed
    chunk does: its ±1 entries)."""

    def __init__(self, a: np.ndarray, b: np.ndarray, source: np.ndarray, plus_at: int, minus_at: int | None,
                 ones: np.ndarray, scratch: np.ndarray):
        k = len(a)
        if source.ndim != 2 or not source.flags.c_contiguous:
            raise ValueError("source must be a C-contiguous (rows, d) array (add reads it by rows)")
        rows, d = source.shape
        signed = minus_at is None
        starts = (plus_at,) if signed else (plus_at, minus_at)
        if (not signed and abs(plus_at - minus_at) < k) or min(starts) < 0 or max(starts) + k > rows:
            raise ValueError(f"the +F and −F blocks of {k} rows must fit in source without overlapping")
        self._source = source.reshape(-1)
        #: Where the law writes the chunk's forces: (k, d) views of ``source`` (no −F when signed).
        self.plus_f = source[plus_at : plus_at + k]
        self.minus_f = None if signed else source[minus_at : minus_at + k]
        # Entries in the order they must be added: per spring, first end then second — as
        # (particle, row of source).
        particles = np.stack([a, b], axis=1).ravel()
        spring = np.arange(k)
        sources = np.stack([(plus_at if signed else minus_at) + spring, plus_at + spring], axis=1).ravel()
        first, last = int(particles.min()), int(particles.max()) + 1
        matvecs = _csr_matvecs()
        if matvecs is not None and last - first <= SPAN_PER_ENTRY * len(particles):
            order = np.argsort(particles, kind="stable")  # by particle, spring order kept within one
            counts = np.bincount(particles - first, minlength=last - first)
            self._indptr = np.zeros(last - first + 1, np.int32)
            np.cumsum(counts, out=self._indptr[1:])
            self._indices = sources[order].astype(np.int32)
            if signed:  # −1 for a first end, +1 for a second, in the entries' order
                self._ones = np.tile([-1.0, 1.0], k)[order]
            else:
                self._ones = ones[: len(particles)]
            self._rows, self._matvecs = slice(first * d, last * d), matvecs
            self._shape = (last - first, rows, d)
        else:
            self._matvecs = None
            self._slots = (particles[:, None] * d + np.arange(d)).ravel()
            self._values = scratch[: 2 * d * k].reshape(k, 2, d)

    def add(self, f_flat: np.ndarray) -> None:
        if self._matvecs is not None:
            self._matvecs(*self._shape, self._indptr, self._indices, self._ones, self._source, f_flat[self._rows])
        else:
            # The values in the entries' order ((k, 2, d): −F then +F per spring), copied into a
            # contiguous buffer: np.add.at is much slower on a strided or multi-dimensional operand.
            if self.minus_f is None:
                np.negative(self.plus_f, self._values[:, 0])
            else:
                np.copyto(self._values[:, 0], self.minus_f)
            np.copyto(self._values[:, 1], self.plus_f)
            np.add.at(f_flat, self._slots, self._values.reshape(-1))


def shared_buffers(chunk: int, d: int) -> tuple[np.ndarray, np.ndarray]:
    """``ones`` and ``scratch`` for chunks of up to ``chunk`` springs in d dimensions."""
    return np.ones(2 * chunk), np.empty(2 * d * chunk)


@functools.cache
def _csr_matvecs():
    """scipy's compiled ``csr_matvecs(n_row, n_col, n_vecs, indptr, indices, data, x, y)`` (Y += A·X
    for X and Y of n_vecs columns, row-major), or None if this scipy does not have it (then
    ``np.add.at`` adds the same values in the same order).

    The extension module is loaded from its file: importing it by name runs ``scipy.sparse``'s
    ``__init__``, which imports far more than this one kernel (more work than a small scene's
    whole run); loading the file alone does not. It has no Python-level dependency on the rest of
    scipy.sparse."""
    name = "scipy.sparse._sparsetools"
    try:
        matvecs = None
        scipy_spec = importlib.util.find_spec("scipy")  # finds, does not import, scipy
        folder = Path(scipy_spec.submodule_search_locations[0]) / "sparse"
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            path = folder / f"_sparsetools{suffix}"
            if path.is_file():
                loader = importlib.machinery.ExtensionFileLoader(name, str(path))
                module = importlib.util.module_from_spec(importlib.util.spec_from_loader(name, loader))
                loader.exec_module(module)
                matvecs = module.csr_matvecs
                break
        if matvecs is None:  # an unusual install layout: the slow, sure way
            from scipy.sparse import _sparsetools

            matvecs = _sparsetools.csr_matvecs
        return matvecs if _adds_as_expected(matvecs) else None
    except (ImportError, AttributeError, OSError, TypeError, ValueError):
        return None


def _adds_as_expected(matvecs) -> bool:
    """A known answer, so that a private function that changed its meaning is not used:
    Y = [[10, 20], [30, 40]] += [[1, 1, 0], [0, 0, 1]]·[[1, 2], [4, 8], [16, 32]] gives
    [[15, 30], [46, 72]]."""
    indptr, indices = np.array([0, 2, 3], np.int32), np.array([0, 1, 2], np.int32)
    y = np.array([10.0, 20.0, 30.0, 40.0])
    matvecs(2, 3, 2, indptr, indices, np.ones(3), np.array([1.0, 2.0, 4.0, 8.0, 16.0, 32.0]), y)
    return y.tolist() == [15.0, 30.0, 46.0, 72.0]
