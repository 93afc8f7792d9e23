"""``power(x, y)``, bit-identical on every x86-64 CPU.

Built from correctly rounded ``+ - * /`` and ``sqrt`` and exact operations only (the rule and the
two evaluation paths: pbmsim.portable.core). The algorithm and coefficients are fdlibm's e_pow.c
(Sun Microsystems, freely redistributable): log2|x| as a double-double from
``s = (x - c)/(x + c)`` around ``c = 1`` or ``1.5``, its product with ``y`` in extra precision
from split parts, and ``2**z`` of that double-double. fdlibm clears the low 32 bits of a double to
make products exact; here ``hi21`` rounds to the same 21 bits instead, and the products are just
as exact. fdlibm's separate series for ``|y| > 2**31`` with x next to 1 is not needed: the
double-double log2 is accurate enough for every ``|y| <= 2**64``, and beyond that the result
overflows or underflows unless ``|x| = 1``.
"""

from __future__ import annotations

import math

import numpy as np

from pbmsim.portable.core import all_between, binary, hi21, poly

_B1 = 1.0 + 0x3988F * math.ldexp(1.0, -20)  # ~sqrt(3/2): from here log2 is taken around 1.5
_B2 = 1.0 + 0xBB67A * math.ldexp(1.0, -20)  # ~sqrt(3): from here the mantissa is halved
_DP_H = 5.84962487220764160156e-01  # log2(1.5) in two parts, the first with 24 bits
_DP_L = 1.35003920212974897128e-08
_L = (2.06975017800338417784e-01, 2.30660745775561754067e-01, 2.72728123808534006489e-01,
      3.33333329818377432918e-01, 4.28571428578550184252e-01, 5.99999999999994648725e-01)
_P = (4.13813679705723846039e-08, -1.65339022054652515390e-06, 6.61375632143793436117e-05,
      -2.77777777770155933842e-03, 1.66666666666666019037e-01)
_LG2 = 6.93147180559945286227e-01
_LG2_H = 6.93147182464599609375e-01  # ln 2 with 21 bits, so that t * _LG2_H is exact
_LG2_L = -1.90465429995776804525e-09
_CP = 9.61796693925975554329e-01  # 2/(3 ln 2), and in two parts
_CP_H = 9.61796700954437255859e-01
_CP_L = -7.02846165095275826516e-09
_OVT = 8.0085662595372944372e-17  # 1024 - log2(DBL_MAX + half an ulp)
_YMAX = math.ldexp(1.0, 64)  # past it x**y over- or underflows for every |x| != 1, as at 2**64 (even)
_FAR = 1000.0  # the plain-float path leaves |y log2 x| beyond it to the array path


def _log2_dd(m, n, bp, dp_h, dp_l):
    """``(t1, t2)``, log2 of ``2**n * m`` as a double-double (``t1`` with 21 bits); ``bp`` is 1
    or 1.5 and ``dp_h + dp_l`` its log2."""
    u = m - bp
    v = 1.0 / (m + bp)
    ss = u * v
    s_h = hi21(ss)
    t_h = hi21(m + bp)
    t_l = m - (t_h - bp)
    s_l = v * ((u - s_h * t_h) - s_h * t_l)
    s2 = ss * ss
    r = s2 * s2 * poly(s2, _L)
    r += s_l * (s_h + ss)
    s2 = s_h * s_h
    t_h = hi21(3.0 + s2 + r)
    t_l = r - ((t_h - 3.0) - s2)
    u = s_h * t_h
    v = s_l * t_h + t_l * ss
    p_h = hi21(u + v)
    p_l = v - (p_h - u)
    z_h = _CP_H * p_h
    z_l = _CP_L * p_h + p_l * _CP + dp_l
    t1 = hi21(((z_h + z_l) + dp_h) + n)
    return t1, z_l - (((t1 - n) - dp_h) - z_h)


def _times_y(t1, t2, y):
    """``(p_h, p_l)``, ``y * (t1 + t2)`` as a double-double (``y1 * t1`` exact)."""
    y1 = hi21(y)
    return y1 * t1, (y - y1) * t1 + y * t2


def _exp2_dd(p_h, p_l):
    """2**(p_h + p_l) for |p_h + p_l| <~ 1/2."""
    t = hi21(p_l + p_h)
    u = t * _LG2_H
    v = (p_l - (t - p_h)) * _LG2 + t * _LG2_L
    z = u + v
    w = v - (z - u)
    t = z * z
    t1 = z - t * poly(t, _P)
    r = (z * t1) / (t1 - 2.0) - (w + z * w)
    return 1.0 - (r - z)


def _fast_scalar(x: float, y: float):
    """The exponents whose power is one correctly rounded operation."""
    if y == 2.0:
        return x * x
    if y == 1.0:
        return x
    if y == 0.0:
        return 1.0
    if y == -1.0 and x != 0.0:
        return 1.0 / x
    if y == 0.5 and x > 0.0:
        return math.sqrt(x)
    return None


def _pow_scalar(x: float, y: float):
    fast = _fast_scalar(x, y)
    if fast is not None:
        return fast
    if not (x != 0.0 and abs(x) < math.inf and abs(y) < math.inf):
        return None
    sign = 1.0
    if x < 0.0:
        if y != math.floor(y):
            return math.nan
        if math.floor(0.5 * y) != 0.5 * y:
            sign = -1.0
    m, e = math.frexp(abs(x))
    m, n = m + m, e - 1
    bp, dp_h, dp_l = 1.0, 0.0, 0.0
    if m >= _B2:
        m, n = 0.5 * m, e
    elif m >= _B1:
        bp, dp_h, dp_l = 1.5, _DP_H, _DP_L
    t1, t2 = _log2_dd(m, float(n), bp, dp_h, dp_l)
    p_h, p_l = _times_y(t1, t2, min(max(y, -_YMAX), _YMAX))
    z = p_l + p_h
    if not -_FAR < z < _FAR:
        return None
    k = round(z)
    return sign * math.ldexp(_exp2_dd(p_h - k, p_l), k)


def _pow_general(x: np.ndarray, y: np.ndarray):
    m, e = np.frexp(np.abs(x))
    m = m + m
    top = m >= _B2
    mid = ((m >= _B1) & ~top).astype(np.float64)
    m = np.where(top, 0.5 * m, m)
    t1, t2 = _log2_dd(m, e + (top - 1.0), 1.0 + 0.5 * mid, _DP_H * mid, _DP_L * mid)
    p_h, p_l = _times_y(t1, t2, np.minimum(np.maximum(y, -_YMAX), _YMAX))
    z = p_l + p_h
    k = np.rint(np.fmin(np.fmax(z, -1100.0), 1100.0))  # bounded, and 0 for NaN: ldexp stays defined
    r = np.ldexp(_exp2_dd(p_h - k, p_l), k.astype(np.int32))
    if all_between(z, -1075.0, 1024.0):
        return r
    over = (z > 1024.0) | ((z == 1024.0) & (p_l + _OVT > z - p_h))
    under = (z < -1075.0) | ((z == -1075.0) & (p_l <= z - p_h))
    return np.where(over, np.inf, np.where(under, 0.0, r))


def _odd(y: np.ndarray):
    half = 0.5 * y
    return (np.floor(y) == y) & (np.floor(half) != half)


def _special(x: np.ndarray, y: np.ndarray, r: np.ndarray):
    """C99's values where x is 0, infinite or NaN or y infinite or NaN."""
    ax = np.abs(x)
    edge = (ax == 0.0) | (ax == np.inf)
    mag = np.where((ax == np.inf) == (y > 0.0), np.inf, 0.0)
    r = np.where(edge, np.where(np.signbit(x) & _odd(y), -mag, mag), r)
    beyond = np.where(ax == 1.0, 1.0, np.where((ax > 1.0) == (y > 0.0), np.inf, 0.0))
    r = np.where(np.isinf(y) & ~edge, beyond, r)
    r = np.where(np.isnan(x) | np.isnan(y), np.nan, r)
    return np.where((y == 0.0) | (x == 1.0), 1.0, r)


def _pow_array(x: np.ndarray, y: np.ndarray):
    if y.ndim == 0:
        v = float(y)
        if v in (0.0, 1.0, 2.0, -1.0) or (v == 0.5 and all_between(x, 0.0, math.inf)):
            return np.broadcast_to(_fast_scalar_array(x, v), x.shape).copy()
    r = _pow_general(x, y)
    if not x.min() >= 0.0:  # a negative base (or a NaN, harmless here)
        odd = _odd(y)
        r = np.where(x < 0.0, np.where(np.floor(y) == y, np.where(odd, -r, r), np.nan), r)
    r = _fast_array(x, y, r)
    if not (all_between(np.abs(x), 0.0, math.inf) and all_between(y, -math.inf, math.inf)):
        r = _special(x, y, r)
    return r


def _fast_scalar_array(x: np.ndarray, v: float):
    if v == 0.0:
        return np.ones_like(x)
    if v == 1.0:
        return x
    if v == 2.0:
        return x * x
    return 1.0 / x if v == -1.0 else np.sqrt(x)


def _fast_array(x, y, r):
    """The exact cases of ``_fast_scalar`` for elements of an array of exponents."""
    picks = ((1.0, y == 1.0), (2.0, y == 2.0), (-1.0, y == -1.0), (0.5, (y == 0.5) & (x > 0.0)))
    for v, pick in picks:
        if pick.any():
            r = np.where(pick, _fast_scalar_array(x, v), r)
    return r


def power(x, y):
    """``x**y`` with C99's special values (``power(x, 0) = 1`` even for NaN, ``power(1, y) = 1``,
    negative x with an integral y, ``power(+-0, y < 0) = inf``, ...); within 1 ulp (fdlibm e_pow.c).
    y = 0, 1, 2, -1 and 0.5 (for x > 0) give 1, x, x*x, 1/x and sqrt(x), correctly rounded."""
    return binary(x, y, _pow_scalar, _pow_array)
