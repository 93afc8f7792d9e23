"""The damped-spring law's per-spring arithmetic on a block of springs, shared by the gathered
springs (``forces/spring.py``) and the offset runs (``offset_runs.py``).

Both call ``scale_into`` on 1-D arrays of l² and dv·dx, so both, and the compiled backend,
perform the same operations in the same order and give the same bits.
"""

from __future__ import annotations

import numpy as np

#: "Few" springs: a parameter is one float only for a block of more springs than this
#: (``one_float_or_array``).
FEW = 2048
#: Up to this many springs, the forces scale·dx are one (k, d)·(k, 1) product (per-call overhead
#: dominates); above, d products of 1-D columns (a ufunc's loop over rows of 3 dominates). The
#: bound lies where the two cost about the same.
BROADCAST_MAX = 128


def one_float_or_array(values: np.ndarray) -> float | np.ndarray:
    """A block's parameter as one float when every spring of a block of more than ``FEW`` has the
    same value (the springs of a generated mesh usually do): the law then reads 8 bytes per
    spring less per parameter, which on a large cloth come from main memory at every
    evaluation. The same products either way, so the same bits. (On a few springs a float
    operand costs more than it saves: numpy converts it at every call.)"""
    # Compared bit for bit: 0.0 == −0.0, but the sign of a zero parameter can reach a force.
    same = len(values) > FEW and bool(np.all(values.view(np.uint64) == values[:1].view(np.uint64)))
    return float(values[0]) if same else values


def scale_into(ks, kd, ks_rest, damped: bool, eps2: float, inv_length2: np.ndarray, dv_dx: np.ndarray,
               inv_length: np.ndarray, zero_at: np.ndarray | None = None) -> np.ndarray:
    """The law's scale per spring, scale = ks − ks·r/l + kd (dv·dx)/l², written into
    ``inv_length`` and returned: the force on a spring's second end is scale·dx [N].

    On entry ``inv_length2`` holds l² = dx·dx [m²] and ``dv_dx`` holds dv·dx [m²/s]; both are
    overwritten (with l⁻² and kd (dv·dx) l⁻²). ``ks``, ``kd``, ``ks_rest`` are per-spring arrays
    or one float for the block. A spring whose l² is at most ``eps2`` gets scale 0 (coincident
    ends: no direction, no force), and so do the entries ``zero_at`` (fillers,
    ``offset_runs.py``)."""
    coincident = inv_length2 <= eps2 if np.minimum.reduce(inv_length2) <= eps2 else None
    np.divide(1.0, inv_length2, inv_length2)
    np.sqrt(inv_length2, inv_length)
    # Formed in l⁻¹'s buffer: an operation whose output is one of its inputs skips a cache-line
    # fetch for the output, and one buffer less stays in cache.
    scale = np.multiply(ks_rest, inv_length, inv_length)
    np.subtract(ks, scale, scale)
    if damped:
        np.multiply(dv_dx, inv_length2, dv_dx)
        np.multiply(dv_dx, kd, dv_dx)
        np.add(scale, dv_dx, scale)
    if coincident is not None:
        scale[coincident] = 0.0
    if zero_at is not None:
        scale[zero_at] = 0.0
    return scale


def columns(a: np.ndarray) -> tuple[np.ndarray, ...]:
    """The columns of an (m, d) array as d views, made once (so that no evaluation pays for
    making views)."""
    return tuple(a[:, c] for c in range(a.shape[1]))


def sum_columns(columns: tuple[np.ndarray, ...], *, out: np.ndarray) -> np.ndarray:
    """Σ_c columns[c] into ``out``, left to right (column adds beat ``a.sum(axis=1)`` on (m, 3))."""
    if len(columns) == 1:
        return np.copyto(out, columns[0])
    np.add(columns[0], columns[1], out)
    for column in columns[2:]:
        np.add(out, column, out)
    return out
