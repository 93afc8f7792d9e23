"""The machinery the portable math functions (pbmsim.portable) share.

The portability rule: only IEEE-754 operations that every x86-64 CPU rounds the same way are used
-- ``+ - * /`` and ``sqrt`` (correctly rounded) and exact ones (comparisons, ``abs``, negation,
``floor``/``rint``, ``ldexp``/``frexp``, ``copysign``, ``where``, indexing). numpy's
transcendental ufuncs are not among them: their SIMD code differs between CPUs, and so do their
last bits. No fused multiply-add either, and no BLAS.

This module holds the dispatch between the two evaluation paths -- plain Python floats (IEEE
doubles, rounded exactly like numpy's float64) for scalars and arrays of a few elements, numpy
arrays for the rest -- and the error-free transformations (Veltkamp splitting, Dekker products,
two-sums) both paths use. Every kernel is written once over ``+ - * /`` so that it gives the same
bits on floats and on arrays; the two paths differ only in how they pick branches.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

SMALL = 16  # arrays up to this size are cheaper element by element as Python floats
CHUNK = 8192  # larger arrays are evaluated in pieces of this size

_SPLIT21 = 4294967297.0  # 2**32 + 1: Veltkamp splitter leaving 21 significant bits
_SPLIT26 = 134217729.0  # 2**27 + 1: Veltkamp splitter for Dekker's product (26 + 27 bits)

Scalar = Callable[..., "float | None"]
Vector = Callable[..., np.ndarray]


def poly(z, coeffs: Sequence[float]):
    """Horner's rule, ``coeffs`` from the highest degree: ``(c0*z + c1)*z + ...``, the same
    operations on a float and (in place on a fresh product) on an array."""
    if type(z) is float:
        p = coeffs[0]
        for c in coeffs[1:]:
            p = p * z + c
        return p
    p = coeffs[0] * z
    for c in coeffs[1:-1]:
        p += c
        p *= z
    p += coeffs[-1]
    return p


def hi21(v):
    """``v`` rounded to 21 significant bits (|v| < 2**990), so that ``v - hi21(v)`` is exact and
    the product of two such parts is exact; it stands in for clearing the low word of a double."""
    t = v * _SPLIT21
    return t - (t - v)


def two_prod(a, b):
    """``(p, e)`` with ``p = fl(a*b)`` and ``p + e = a*b`` exactly (Dekker; |a|, |b| < 2**995 and
    no underflow)."""
    p = a * b
    t = a * _SPLIT26
    ah = t - (t - a)
    al = a - ah
    t = b * _SPLIT26
    bh = t - (t - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


def two_sum(a, b):
    """``(s, e)`` with ``s = fl(a+b)`` and ``s + e = a+b`` exactly, whatever the magnitudes."""
    s = a + b
    bv = s - a
    return s, (a - (s - bv)) + (b - bv)


def _one(scalar: Scalar, vector: Vector, *args: float) -> float:
    """One element: the plain-float path, or the array path on a 1-element array for the inputs
    the plain path leaves out (special values, edges of the domain)."""
    r = scalar(*args)
    if r is None:
        with np.errstate(all="ignore"):
            r = float(vector(*(np.array([a]) for a in args))[0])
    return r


def unary(x, scalar: Scalar, vector: Vector):
    """Evaluate a one-argument function with numpy's shape semantics (float64 out)."""
    if isinstance(x, float) or type(x) is int:
        return np.float64(_one(scalar, vector, float(x)))
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 0:
        return np.float64(_one(scalar, vector, float(a)))
    if a.size <= SMALL:
        out = [_one(scalar, vector, v) for v in a.ravel().tolist()]
        return np.array(out, dtype=np.float64).reshape(a.shape)
    return _chunked(vector, a.shape, a.ravel())


def binary(x, y, scalar: Scalar, vector: Vector):
    """Evaluate a two-argument function, broadcasting like a numpy ufunc (float64 out)."""
    if (isinstance(x, float) or type(x) is int) and (isinstance(y, float) or type(y) is int):
        return np.float64(_one(scalar, vector, float(x), float(y)))
    a = np.asarray(x, dtype=np.float64)
    b = np.asarray(y, dtype=np.float64)
    shape = a.shape if a.shape == b.shape else np.broadcast_shapes(a.shape, b.shape)
    if not shape:
        return np.float64(_one(scalar, vector, float(a), float(b)))
    if math.prod(shape) <= SMALL:
        pairs = zip(_flat(a, shape).tolist(), _flat(b, shape).tolist())
        out = [_one(scalar, vector, u, v) for u, v in pairs]
        return np.array(out, dtype=np.float64).reshape(shape)
    # a 0-d exponent or coordinate stays 0-d: power() has fast paths for a scalar exponent
    return _chunked(vector, shape, _flat(a, shape), b if b.ndim == 0 else _flat(b, shape))


def _flat(a: np.ndarray, shape: tuple) -> np.ndarray:
    return (a if a.shape == shape else np.broadcast_to(a, shape)).ravel()


def _chunked(vector: Vector, shape: tuple, *flat: np.ndarray) -> np.ndarray:
    """``vector`` over 1-d arrays, CHUNK elements at a time, so that its temporaries stay in the
    cache (elements are independent: the bits do not depend on the chunking)."""
    n = flat[0].size
    with np.errstate(all="ignore"):
        if n <= CHUNK:
            return vector(*flat).reshape(shape)
        out = np.empty(n)
        for i in range(0, n, CHUNK):
            out[i : i + CHUNK] = vector(*(a if a.ndim == 0 else a[i : i + CHUNK] for a in flat))
    return out.reshape(shape)


def all_between(a: np.ndarray, lo: float, hi: float) -> bool:
    """Whether every element is in the open interval (lo, hi) -- False if any is NaN."""
    return bool(a.min() > lo and a.max() < hi)
