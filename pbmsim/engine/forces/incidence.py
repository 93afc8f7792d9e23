"""Adding a chunk of spring forces into the accumulator: f[a] −= F, f[b] += F, spring by spring.

The order is fixed — for every accumulator entry, its springs in spring order, the first end's
−F before the second end's +F — because the compiled backend adds in that order too and the two
backends give the same bits (a different order changes round-off).

Two ways to add in that order, both fed the chunk's forces as one (2, d, k) array ``pair_f``:
``pair_f[0]`` = +F (for the second ends), ``pair_f[1]`` = −F (for the first ends):

* **CSR matvec** (scipy's ``csr_matvec`` kernel, f += A·pair_f with A the chunk's 0/1 incidence
  matrix over the accumulator rows it touches): one compiled pass, each row's entries in spring
  order. Measured 2× faster than ``np.add.at`` on an 8k-spring chunk (3.0 against 6.4 ns per
  spring) and cheaper on a 9-spring chain too (0.56 against 0.78 µs per call). Its cost also
  grows with the rows the chunk spans, so it is used when those are not many more than its
  entries — any mesh numbered in order; springs between particles far apart in numbering use:
* **1-D ``np.add.at``** of the same values in the same order.

A's entries are all 1 (so one shared array of ones serves every chunk, instead of 8 bytes of ±1
per entry), which is why the first ends get −F: multiplying by 1 is exact, and x + (−F) is x − F
exactly, so A·pair_f adds what ``np.add.at`` adds.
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
    """``add(f_flat)`` adds one chunk's forces, the C-contiguous (2, d, k) array ``pair_f`` given
    here, into a flat (n·d) accumulator.

    ``ones`` (1.0s) and ``scratch`` are arrays of at least 2·d·k floats shared by all chunks
    (from ``shared_buffers``), so that no chunk holds a per-spring array of values."""

    def __init__(self, a: np.ndarray, b: np.ndarray, pair_f: np.ndarray, ones: np.ndarray, scratch: np.ndarray):
        if not pair_f.flags.c_contiguous:
            raise ValueError("pair_f must be C-contiguous (add reads it through a flat view)")
        _, d, k = pair_f.shape
        self._pair_f, self._flat = pair_f, pair_f.reshape(-1)
        columns = np.arange(d)[:, None]
        # Entries in the order they must be added: per component c, per spring s, first end then
        # second — as (accumulator index, index into pair_f's flat layout).
        slots = np.stack([a[None, :] * d + columns, b[None, :] * d + columns], axis=2).ravel()
        spring = columns * k + np.arange(k)[None, :]
        sources = np.stack([d * k + spring, spring], axis=2).ravel()  # −F is pair_f[1], +F pair_f[0]
        first, last = int(slots.min()), int(slots.max()) + 1
        matvec = _csr_matvec()
        if matvec is not None and last - first <= SPAN_PER_ENTRY * len(slots):
            order = np.argsort(slots, kind="stable")  # by row, spring order kept within a row
            counts = np.bincount(slots - first, minlength=last - first)
            self._indptr = np.zeros(last - first + 1, np.int32)
            np.cumsum(counts, out=self._indptr[1:])
            self._indices = sources[order].astype(np.int32)
            self._ones = ones[: len(slots)]
            self._rows, self._matvec = slice(first, last), matvec
            self._shape = (last - first, 2 * d * k)
        else:
            self._matvec = None
            self._slots, self._values = slots, scratch[: len(slots)].reshape(d, k, 2)

    def add(self, f_flat: np.ndarray) -> None:
        if self._matvec is not None:
            self._matvec(*self._shape, self._indptr, self._indices, self._ones, self._flat, f_flat[self._rows])
        else:
            pair_f = self._pair_f
            # The values in the entries' order ((d, k, 2): −F then +F per spring), copied into a
            # contiguous buffer: np.add.at is 6× slower on a strided or multi-dimensional operand.
            np.copyto(self._values, pair_f[::-1].transpose(1, 2, 0))
            np.add.at(f_flat, self._slots, self._values.reshape(-1))


def shared_buffers(chunk: int, d: int) -> tuple[np.ndarray, np.ndarray]:
    """``ones`` and ``scratch`` for chunks of up to ``chunk`` springs in d dimensions."""
    return np.ones(2 * d * chunk), np.empty(2 * d * chunk)


@functools.cache
def _csr_matvec():
    """scipy's compiled ``csr_matvec(n_row, n_col, indptr, indices, data, x, y)`` (y += A·x), or
    None if this scipy does not have it (then ``np.add.at`` adds the same values in the same order).

    The extension module is loaded from its file: importing it by name runs ``scipy.sparse``'s
    ``__init__``, 150–200 ms measured, more than a small scene's whole run; loading the file alone
    takes under a millisecond. It has no Python-level dependency on the rest of scipy.sparse."""
    name = "scipy.sparse._sparsetools"
    try:
        matvec = None
        scipy_spec = importlib.util.find_spec("scipy")  # finds, does not import, scipy
        folder = Path(scipy_spec.submodule_search_locations[0]) / "sparse"
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            path = folder / f"_sparsetools{suffix}"
            if path.is_file():
                loader = importlib.machinery.ExtensionFileLoader(name, str(path))
                module = importlib.util.module_from_spec(importlib.util.spec_from_loader(name, loader))
                loader.exec_module(module)
                matvec = module.csr_matvec
                break
        if matvec is None:  # an unusual install layout: the slow, sure way
            from scipy.sparse import _sparsetools

            matvec = _sparsetools.csr_matvec
        return matvec if _adds_as_expected(matvec) else None
    except (ImportError, AttributeError, OSError, TypeError, ValueError):
        return None


def _adds_as_expected(matvec) -> bool:
    """A known answer, so that a private function that changed its meaning is not used:
    y = [10, 20] += [[1, 1, 0], [0, 0, 1]]·[1, 2, 4] gives [13, 24]."""
    indptr, indices = np.array([0, 2, 3], np.int32), np.array([0, 1, 2], np.int32)
    y = np.array([10.0, 20.0])
    matvec(2, 3, indptr, indices, np.ones(3), np.array([1.0, 2.0, 4.0]), y)
    return y.tolist() == [13.0, 24.0]
