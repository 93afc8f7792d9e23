"""Elementary functions that give the same bits on every x86-64 CPU, for the simulator's forces.

numpy's transcendental ufuncs (``np.sin``, ``np.exp``, ``np.power``, ...) run different SIMD code
on different CPUs (AVX2, AVX-512 with SVML), and their last bits differ with it. The functions
here are built only from operations that IEEE-754 defines to the bit -- ``+ - * /`` and ``sqrt``,
correctly rounded, and exact ones (comparisons, ``abs``, negation, ``floor``/``rint``,
``ldexp``/``frexp``, ``copysign``, ``where``, indexing) -- always in the same order, so a run is
reproducible across machines. No fused multiply-add (not every CPU has it) and no BLAS.

They take float64 arrays or scalars, broadcast like numpy's ufuncs and return float64 (a numpy
scalar for scalar input), never warn, and follow C99 for special values (NaN, infinities, signed
zeros). The algorithms and coefficients are fdlibm's (Sun Microsystems, freely redistributable:
e_exp.c, e_log.c, k_log.h, e_log2.c and e_log10.c as revised in FreeBSD's msun, e_hypot.c; the
others in pbmsim.portable.trig and pbmsim.portable.power), vectorized: both sides of a branch are
computed and picked with ``where``. sinh, cosh and tanh take fdlibm's exp kernel further, as a
double-double (fdlibm's own versions are 1-2 ulp off at places). Every function is within 1 ulp
of the correctly rounded value; tests/portable/test_elementary.py measures it against high-precision
references.

Scalars and arrays of up to ``core.SMALL`` elements are evaluated as Python floats,
which are IEEE doubles rounded exactly like numpy's; the two paths give the same bits.
"""

from __future__ import annotations

import math

import numpy as np

from pbmsim.portable.core import all_between, binary, hi21, poly, two_prod, two_sum, unary
from pbmsim.portable.power import power
from pbmsim.portable.trig import arccos, arcsin, arctan, arctan2, cos, sin, tan

__all__ = ["sin", "cos", "tan", "arcsin", "arccos", "arctan", "arctan2", "sinh", "cosh", "tanh",
           "exp", "log", "log2", "log10", "power", "hypot"]

_LN2_HI = 6.93147180369123816490e-01  # 32 bits: k * _LN2_HI is exact for every exponent k
_LN2_LO = 1.90821492927058770002e-10
_INVLN2 = 1.44269504088896338700e00
_EXP_P = (4.13813679705723846039e-08, -1.65339022054652515390e-06, 6.61375632143793436117e-05,
          -2.77777777770155933842e-03, 1.66666666666666019037e-01)
_EXP_OVER = 7.09782712893383973096e02  # exp overflows above it
_SINH_TAYLOR = (8.22063524662433e-18, 2.8114572543455206e-15, 7.647163731819816e-13,  # 1/19! .. 1/3!
                1.6059043836821613e-10, 2.505210838544172e-08, 2.7557319223985893e-06,
                0.0001984126984126984, 0.008333333333333333, 0.16666666666666666)
_LG = (1.479819860511658591e-01, 1.531383769920937332e-01, 1.818357216161805012e-01,
       2.222219843214978396e-01, 2.857142874366239149e-01, 3.999999999940941908e-01,
       6.666666666666735130e-01)
_SQRT_HALF = 0.7071067811865476
_IVLN2_HI, _IVLN2_LO = 1.44269504072144627571e00, 1.67517131648865118353e-10  # hi: 32 bits
_IVLN10_HI, _IVLN10_LO = 4.34294481878168880939e-01, 2.50829467116452752298e-11
_LOG10_2_HI, _LOG10_2_LO = 3.01029995663611771306e-01, 3.69423907715893078616e-13
_HYP_FAR = 22.0  # beyond it sinh and cosh are exp/2 and tanh is 1 to the last bit
_TINY_HYP = math.ldexp(1.0, -28)  # below it sinh x and tanh x round to x


def _exp_u(x, k):
    """``u`` with ``exp(x) = 2**k * (1 - u)``, ``k`` the nearest integer to x/ln2; for k = 0,
    ``-u`` is expm1(x) to within an ulp."""
    hi = x - k * _LN2_HI
    lo = k * _LN2_LO
    r = hi - lo
    t = r * r
    c = r - t * poly(t, _EXP_P)
    return (lo - (r * c) / (2.0 - c)) - hi


def _exp_scalar(x: float):
    if not -745.0 < x < 709.0:
        return None
    k = round(x * _INVLN2)
    return math.ldexp(1.0 - _exp_u(x, float(k)), k)


def _exp_parts(x: np.ndarray):
    """``(y, k)`` with ``exp(x) = y * 2**k``, x clamped to where exp is 0 or inf."""
    x = np.minimum(np.maximum(x, -746.0), 711.0)
    k = np.rint(x * _INVLN2)
    return 1.0 - _exp_u(x, k), k


def _exp_array(x):
    y, k = _exp_parts(x)
    return np.where(x > _EXP_OVER, np.inf, np.ldexp(y, k.astype(np.int32)))


def exp(x):
    """e**x; overflow gives inf, underflow 0 or a subnormal."""
    return unary(x, _exp_scalar, _exp_array)


def _exp_dd(x, k):
    """``(e, el)`` with ``exp(x) = 2**k * (e + el)`` to ~2**-56: ``_exp_u`` with its last two
    roundings kept."""
    hi = x - k * _LN2_HI
    lo = k * _LN2_LO
    r = hi - lo
    t = r * r
    c = r - t * poly(t, _EXP_P)
    u, ue = two_sum(lo - (r * c) / (2.0 - c), -hi)
    e = 1.0 - u
    return e, ((1.0 - e) - u) - ue


def _with_inverse(e, el, sign):
    """``(e + el) + sign / (e + el)``, as a double, the reciprocal refined by a Newton step."""
    ri = 1.0 / e
    p, pe = two_prod(e, ri)
    rl = ri * (((1.0 - p) - pe) - el * ri)
    s, se = two_sum(e, sign * ri)
    return s + (se + (el + sign * rl))


def _sinh_series(a):
    """sinh(a) for 0 <= a < 1 from its Taylor series (the first term exact, the rest < 0.18 a)."""
    return a + a * ((a * a) * poly(a * a, _SINH_TAYLOR))


def _tanh_from(t, tl):
    """tanh(a) = t / (t + 2) from ``t + tl = expm1(2a)``, the quotient refined once."""
    d, de = two_sum(t, 2.0)
    dl = de + tl
    q = t / d
    p, pe = two_prod(q, d)
    return q + (((t - p) - pe) + (tl - q * dl)) / d


def _sinh_scalar(x: float):
    a = abs(x)
    if a < _TINY_HYP:
        return x
    if a < 1.0:
        v = _sinh_series(a)
    elif a < 709.0:
        k = round(a * _INVLN2)
        e, el = _exp_dd(a, float(k))
        if a < _HYP_FAR:
            v = 0.5 * _with_inverse(math.ldexp(e, k), math.ldexp(el, k), -1.0)
        else:
            v = math.ldexp(e + el, k - 1)
    else:
        return None
    return v if x > 0.0 else -v


def _sinh_array(x):
    a = np.abs(x)
    v = _sinh_series(np.minimum(a, 1.0))
    if not a.max() < 1.0:
        k = np.rint(np.minimum(a, 711.0) * _INVLN2)
        e, el = _exp_dd(np.minimum(a, 711.0), k)
        ki = k.astype(np.int32)
        mid = 0.5 * _with_inverse(np.ldexp(e, ki), np.ldexp(el, ki), -1.0)
        v = np.where(a < 1.0, v, np.where(a < _HYP_FAR, mid, np.ldexp(e + el, ki - 1)))
    return np.where(a < _TINY_HYP, x, np.copysign(v, x))


def sinh(x):
    """Hyperbolic sine: its Taylor series below 1, (e**x - e**-x)/2 from a double-double e**x
    above."""
    return unary(x, _sinh_scalar, _sinh_array)


def _cosh_scalar(x: float):
    a = abs(x)
    if not a < 709.0:
        return None
    k = round(a * _INVLN2)
    e, el = _exp_dd(a, float(k))
    if a < _HYP_FAR:
        return 0.5 * _with_inverse(math.ldexp(e, k), math.ldexp(el, k), 1.0)
    return math.ldexp(e + el, k - 1)


def _cosh_array(x):
    a = np.minimum(np.abs(x), 711.0)
    k = np.rint(a * _INVLN2)
    e, el = _exp_dd(a, k)
    ki = k.astype(np.int32)
    near = 0.5 * _with_inverse(np.ldexp(e, ki), np.ldexp(el, ki), 1.0)
    return np.where(a < _HYP_FAR, near, np.ldexp(e + el, ki - 1))


def cosh(x):
    """Hyperbolic cosine: (e**x + e**-x)/2 from a double-double e**x."""
    return unary(x, _cosh_scalar, _cosh_array)


def _tanh_scalar(x: float):
    a = abs(x)
    if a < _TINY_HYP:
        return x
    if not a < _HYP_FAR:
        return math.copysign(1.0, x) if a <= math.inf else None
    k = round(2.0 * a * _INVLN2)
    e, el = _exp_dd(2.0 * a, float(k))
    t, te = two_sum(math.ldexp(e, k), -1.0)
    return math.copysign(_tanh_from(t, te + math.ldexp(el, k)), x)


def _tanh_array(x):
    a = np.abs(x)
    a2 = 2.0 * np.minimum(a, _HYP_FAR)
    k = np.rint(a2 * _INVLN2)
    e, el = _exp_dd(a2, k)
    ki = k.astype(np.int32)
    t, te = two_sum(np.ldexp(e, ki), -1.0)
    z = np.where(a >= _HYP_FAR, 1.0, _tanh_from(t, te + np.ldexp(el, ki)))
    return np.where(a < _TINY_HYP, x, np.copysign(z, x))


def tanh(x):
    """Hyperbolic tangent: expm1(2x) / (expm1(2x) + 2) in double-double."""
    return unary(x, _tanh_scalar, _tanh_array)


def _log_terms(f):
    """``(hfsq, r)``: ``hfsq = f*f/2`` and ``r = log(1+f) - f + hfsq`` (k_log.h)."""
    s = f / (2.0 + f)
    z = s * s
    hfsq = 0.5 * f * f
    return hfsq, s * (hfsq + z * poly(z, _LG))


def _ln(f, k):
    """log(2**k * (1+f)) (e_log.c)."""
    hfsq, r = _log_terms(f)
    return k * _LN2_HI - ((hfsq - (r + k * _LN2_LO)) - f)


def _log_hi_lo(f):
    """``(hi, lo)``: log(1+f) = hi + lo, hi with 21 bits so that its products with the 32-bit
    high parts of the constants are exact."""
    hfsq, r = _log_terms(f)
    hi = hi21(f - hfsq)
    return hi, ((f - hi) - hfsq) + r


def _lb(f, k):
    """log2(2**k * (1+f)) (e_log2.c): k is added in extra precision, for x near sqrt(2)."""
    hi, lo = _log_hi_lo(f)
    val_hi = hi * _IVLN2_HI
    val_lo = (lo + hi) * _IVLN2_LO + lo * _IVLN2_HI
    w = k + val_hi
    return (val_lo + ((k - w) + val_hi)) + w


def _lg(f, k):
    """log10(2**k * (1+f)) (e_log10.c)."""
    hi, lo = _log_hi_lo(f)
    val_hi = hi * _IVLN10_HI
    y2 = k * _LOG10_2_HI
    val_lo = k * _LOG10_2_LO + (lo + hi) * _IVLN10_LO + lo * _IVLN10_HI
    w = y2 + val_hi
    return (val_lo + ((y2 - w) + val_hi)) + w


def _mantissa_scalar(x: float):
    """``(f, k)`` with ``x = 2**k * (1+f)`` and sqrt(2)/2 <= 1+f < sqrt(2)."""
    m, e = math.frexp(x)
    if m < _SQRT_HALF:
        return (m + m) - 1.0, float(e - 1)
    return m - 1.0, float(e)


def _mantissa_array(x):
    m, e = np.frexp(x)
    low = m < _SQRT_HALF
    return np.where(low, m + m, m) - 1.0, e - low.astype(np.float64)


def _log_paths(core):
    """The scalar and array paths of a logarithm from its core ``core(f, k)``."""

    def scalar(x: float):
        return core(*_mantissa_scalar(x)) if 0.0 < x < math.inf else None

    def vector(x: np.ndarray):
        r = core(*_mantissa_array(x))
        if all_between(x, 0.0, math.inf):
            return r
        r = np.where(x == math.inf, x, r)
        return np.where(x > 0.0, r, np.where(x == 0.0, -math.inf, math.nan))

    return scalar, vector


_LOG_PATHS = {name: _log_paths(core) for name, core in (("e", _ln), ("2", _lb), ("10", _lg))}


def log(x):
    """Natural logarithm; log(0) = -inf, NaN below 0."""
    return unary(x, *_LOG_PATHS["e"])


def log2(x):
    """Base-2 logarithm; exact at powers of two."""
    return unary(x, *_LOG_PATHS["2"])


def log10(x):
    """Base-10 logarithm."""
    return unary(x, *_LOG_PATHS["10"])


def _hypot_core(a, b):
    """sqrt(a*a + b*b) for 0.5 <= a < 1 and 0 <= b <= a, the squares taken in extra precision
    from split parts (e_hypot.c), in the two ways fdlibm picks between."""
    w = a - b
    t1 = hi21(a)
    apart = t1 * t1 - (b * (-b) - (a - t1) * (a + t1))
    a2 = a + a
    y1 = hi21(b)
    t1 = hi21(a2)
    close = t1 * y1 - (w * (-w) - (t1 * (b - y1) + (a2 - t1) * b))
    return w, apart, close


def _hypot_scalar(x: float, y: float):
    a, b = abs(x), abs(y)
    if b > a:
        a, b = b, a
    if not (b > 0.0 and a < math.ldexp(1.0, 1022)):
        return None
    m, e = math.frexp(a)
    w, apart, close = _hypot_core(m, math.ldexp(b, -e))
    return math.ldexp(math.sqrt(apart if w > math.ldexp(b, -e) else close), e)


def _hypot_array(x, y):
    ax, ay = np.abs(x), np.abs(y)
    a = np.maximum(ax, ay)
    m, e = np.frexp(a)
    b = np.ldexp(np.minimum(ax, ay), -e)
    w, apart, close = _hypot_core(m, b)
    r = np.ldexp(np.sqrt(np.where(w > b, apart, close)), e)
    if not a.max() < math.inf:
        r = np.where(np.isnan(x) | np.isnan(y), math.nan, r)
        r = np.where(np.isinf(x) | np.isinf(y), math.inf, r)
    return r


def hypot(x, y):
    """sqrt(x*x + y*y) without overflow or underflow on the way; inf if either is infinite (even
    with a NaN)."""
    return binary(x, y, _hypot_scalar, _hypot_array)
