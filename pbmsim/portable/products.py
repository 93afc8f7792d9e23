"""Whole powers as products: cheaper than ``power`` and as portable (only ``×`` and ``÷``).

x**n for a whole n with |n| ≤ 4 is x·x…x by repeated squaring and, for n < 0, one division: at
most three roundings, so within 3 ulp of the correctly rounded value (``power`` is within 1 ulp
but costs some forty array operations). Special values follow from IEEE arithmetic and agree
with C99's pow for whole exponents (0**−n = ±inf, inf**n, NaN in → NaN out, x**0 = 1).
"""

from __future__ import annotations

import numpy as np

#: The largest |n| computed as products.
LARGEST = 4


def power_of(x, y: float):
    """x**y for a constant exponent y: products for a whole y up to LARGEST in size, else
    ``pbmsim.portable.power`` (within 1 ulp)."""
    if y == int(y) and abs(y) <= LARGEST:
        return whole_power(x, int(y))
    from pbmsim.portable.power import power

    return power(x, y)


def whole_power(x, n: int):
    """x**n [same units as x**n] for a whole n with |n| ≤ LARGEST (``ValueError`` otherwise)."""
    if int(n) != n or abs(n) > LARGEST:
        raise ValueError(f"whole_power takes a whole exponent of at most {LARGEST} in size, got {n!r}")
    x = np.asarray(x, dtype=np.float64)
    m = abs(int(n))
    if m == 0:
        return np.ones_like(x)
    square = x * x
    result = {1: x, 2: square, 3: square * x, 4: square * square}[m]
    if n < 0:
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            return 1.0 / result
    return result.copy() if m == 1 else result
