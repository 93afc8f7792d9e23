"""The force-object contract (the notes' "apply_fun", vectorized).

One object per force *type* present in a scene holds index and parameter arrays for all its
instances and adds their forces into the accumulator in one call. A force type the scene does not
use is never built.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Force(Protocol):
    #: The scene's name for this force type, used in messages ("spring", "field:vortex" …).
    kind: str
    #: True when the force reads velocities (solvers and stability advice want to know).
    velocity_dependent: bool

    def add_forces(self, t: float, x: np.ndarray, v: np.ndarray, f: np.ndarray) -> None:
        """Add this type's forces [N] into ``f`` (n, d), given positions ``x`` [m] and velocities
        ``v`` [m/s] of shape (n, d) at time ``t`` [s]."""

    def potential_energy(self, t: float, x: np.ndarray) -> float:
        """Potential energy [J] of the conservative part, or 0.0 for a non-conservative force."""


def scatter_add(f: np.ndarray, index: np.ndarray, values: np.ndarray) -> None:
    """f[index[k]] += values[k] for repeated indices, per component.

    1-D ``np.bincount`` per component: it sums in one compiled pass, where ``np.add.at`` on 2-D
    values handles its elements one by one."""
    n = f.shape[0]
    for k in range(f.shape[1]):
        f[:, k] += np.bincount(index, weights=values[:, k], minlength=n)


# Dot products in the state path are written as sums of products in a fixed order (k = 0, 1, …):
# a BLAS library picks its kernel, summation order and FMA use per CPU, so its last bits differ
# between machines; ``+`` and ``×`` are correctly rounded everywhere.


def row_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Σ_k a[:, k]·b[:, k] for (m, d) arrays."""
    out = a[:, 0] * b[:, 0]
    for k in range(1, a.shape[1]):
        out += a[:, k] * b[:, k]
    return out


def squared_norms(a: np.ndarray) -> np.ndarray:
    """Σ_k a[:, k]² for an (m, d) array with d < 8: ``row_dot(a, a)`` to the bit. numpy adds fewer
    than 8 numbers left to right, so for a few rows one reduction along them is the same sum in
    two calls instead of 2d; for many rows, row_dot's d passes over whole columns are faster."""
    if len(a) <= FEW_ROWS:
        return np.add.reduce(a * a, axis=1)
    return row_dot(a, a)


#: Rows up to which ``squared_norms`` reduces along each row.
FEW_ROWS = 100


def rows_dot(a: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Σ_k a[:, k]·n[k] for an (m, d) array and one (d,) vector."""
    out = a[:, 0] * n[0]
    for k in range(1, a.shape[1]):
        out += a[:, k] * n[k]
    return out


def planes_dot(normals: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Σ_k normals[w, k]·x[i, k] as a (w, m) array, for (w, d) normals and (m, d) points."""
    out = normals[:, 0, None] * x[None, :, 0]
    for k in range(1, x.shape[1]):
        out += normals[:, k, None] * x[None, :, k]
    return out


def vector_dot(a: np.ndarray, b: np.ndarray) -> float:
    """Σ_k a[k]·b[k] for two (d,) vectors, as a float."""
    total = float(a[0]) * float(b[0])
    for k in range(1, len(a)):
        total += float(a[k]) * float(b[k])
    return total


def unit_vector(a: np.ndarray) -> np.ndarray | None:
    """``a`` / |a|, or None when ``a`` is zero (or not finite). A vector of components beyond
    1e±150 is first scaled by its largest one, so that |a|² neither overflows (1e200: the result
    would be zero) nor underflows (1e-200: a division by zero); others are divided directly,
    which keeps the bits of existing scenes."""
    a = np.asarray(a, dtype=np.float64)
    largest = float(np.max(np.abs(a))) if len(a) else 0.0
    if not (0.0 < largest < np.inf):
        return None
    if not 1e-150 < largest < 1e150:
        a = a / largest
    return a / np.sqrt(vector_dot(a, a))
