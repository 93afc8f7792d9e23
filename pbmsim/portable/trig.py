"""Circular functions and their inverses, bit-identical on every x86-64 CPU.

``sin cos tan arcsin arccos arctan arctan2`` from correctly rounded ``+ - * /`` and ``sqrt`` and
exact operations only (the rule and the two evaluation paths: pbmsim.portable.core). The
algorithms and coefficients are fdlibm's (k_sin.c, k_cos.c, k_tan.c, e_asin.c, e_acos.c, s_atan.c,
e_atan2.c; Sun Microsystems, freely redistributable), vectorized: both sides of a branch are
computed and selected with ``where``. The argument reduction is pbmsim.portable.reduce.
"""

from __future__ import annotations

import math
from bisect import bisect_right

import numpy as np

from pbmsim.portable.core import binary, hi21, poly, two_prod, unary
from pbmsim.portable.reduce import INVPIO2, MEDIUM, cody_waite, reduce_array

_S1 = -1.66666666666666324348e-01
_S = (1.58969099521155010221e-10, -2.50507602534068634195e-08, 2.75573137070700676789e-06,
      -1.98412698298579493134e-04, 8.33333333332248946124e-03)  # S6 .. S2
_C = (-1.13596475577881948265e-11, 2.08757232129817482790e-09, -2.75573143513906633035e-07,
      2.48015872894767294178e-05, -1.38888888888741095749e-03, 4.16666666666666019037e-02)
_T = (3.33333333333334091986e-01, 1.33333333333201242699e-01, 5.39682539762260521377e-02,
      2.18694882948595424599e-02, 8.86323982359930005737e-03, 3.59207910759131235356e-03,
      1.45620945432529025516e-03, 5.88041240820264096874e-04, 2.46463134818469906812e-04,
      7.81794442939557092300e-05, 7.14072491382608190305e-05, -1.85586374855275456654e-05,
      2.59073051863633712884e-05)
_T_ODD, _T_EVEN = _T[11:0:-2], _T[12:1:-2]  # T11 .. T1 and T12 .. T2, in powers of x**4
_PIO4, _PIO4LO = 7.85398163397448278999e-01, 3.06161699786838301793e-17
_TAN_FOLD = 0.6743354797363281  # above it tan(x) = tan(pi/4 - (pi/4 - x)) is more accurate
_TINY_SIN = math.ldexp(1.0, -26)  # below it sin x and arcsin x round to x
_TINY_TAN = math.ldexp(1.0, -27)  # below it tan x rounds to x
_NO_REDUCTION = 0.78  # below it the nearest multiple of pi/2 is 0, in every rounding of x * 2/pi
_PIO2_HI, _PIO2_LO = 1.57079632679489655800e00, 6.12323399573676603587e-17
_PI, _PI_LO = 3.14159265358979311600e00, 1.2246467991473531772e-16
_PS = (3.47933107596021167570e-05, 7.91534994289814532176e-04, -4.00555345006794114027e-02,
       2.01212532134862925881e-01, -3.25565818622400915405e-01, 1.66666666666666657415e-01)
_QS = (7.70381505559019352791e-02, -6.88283971605453293030e-01, 2.02094576023350569471e00,
       -2.40339491173441421878e00, 1.0)
_ASIN_FAR = 0.9749999046325684  # above it asin skips the split of sqrt((1-|x|)/2)
_AT = (1.62858201153657823623e-02, -3.65315727442169155270e-02, 4.97687799461593236017e-02,
       -5.83357013379057348645e-02, 6.66107313738753120669e-02, -7.69187620504482999495e-02,
       9.09088713343650656196e-02, -1.11111104054623557880e-01, 1.42857142725034663711e-01,
       -1.99999999998764832476e-01, 3.33333333333329318027e-01)
# atan's intervals [0, 7/16, 11/16, 19/16, 39/16, inf) and, per interval, t = (a*P - Q)/(R + a*S)
# and the anchors t is measured from (c = 0, 1/2, 1, 3/2, inf): atan(c) = HI + LO, and for
# atan2 left of the y axis pi - atan(c) = HI_LEFT + LO_LEFT, both double-doubles.
_AT_BOUNDS = (0.4375, 0.6875, 1.1875, 2.4375)
_AT_TABLE = np.array([  # P, Q, R, S, HI, LO, HI_LEFT, LO_LEFT
    (1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 3.141592653589793, 1.2246467991473532e-16),
    (2.0, 1.0, 2.0, 1.0, 4.63647609000806093515e-01, 2.26987774529616870924e-17,
     2.677945044588987, 1.5527705369303147e-16),
    (1.0, 1.0, 1.0, 1.0, 7.85398163397448278999e-01, 3.06161699786838301793e-17,
     2.356194490192345, 9.184850993605148e-17),
    (1.0, 1.5, 1.0, 1.5, 9.82793723247329054082e-01, 1.39033110312309984516e-17,
     2.158798930342464, 2.1958367134601997e-16),
    (0.0, 1.0, 0.0, 1.0, 1.57079632679489655800e00, 6.12323399573676603587e-17,
     1.5707963267948966, 6.123233995736766e-17),
])
_AT_ROWS = [tuple(float(v) for v in row) for row in _AT_TABLE]
_AT_HUGE = math.ldexp(1.0, 66)
_RATIO_HUGE = math.ldexp(1.0, 60)  # past it atan2 is +-pi/2 whatever the sign of x
_RATIO_TINY = math.ldexp(1.0, -900)  # below it atan2 needs no correction for the rounding of y/x


def _ksin(x, y):
    z = x * x
    v = z * x
    return x - ((z * (0.5 * y - v * poly(z, _S)) - y) - v * _S1)


def _kcos(x, y):
    z = x * x
    hz = 0.5 * z
    w = 1.0 - hz
    return w + (((1.0 - w) - hz) + (z * (z * poly(z, _C)) - x * y))


def _reduce_scalar(x: float):
    if abs(x) < _NO_REDUCTION:
        return 0, x, 0.0  # what cody_waite gives for fn = 0 (x = -0 is never reduced)
    fn = float(round(x * INVPIO2))
    y0, y1 = cody_waite(x, fn)
    return int(fn) & 3, y0, y1


def _sin_scalar(x: float):
    if not abs(x) < MEDIUM:
        return None
    if abs(x) < _TINY_SIN:
        return x
    q, y0, y1 = _reduce_scalar(x)
    r = _kcos(y0, y1) if q & 1 else _ksin(y0, y1)
    return -r if q & 2 else r


def _cos_scalar(x: float):
    if not abs(x) < MEDIUM:
        return None
    q, y0, y1 = _reduce_scalar(x)
    r = _ksin(y0, y1) if q & 1 else _kcos(y0, y1)
    return -r if (q + 1) & 2 else r


def _sincos_array(x: np.ndarray, shift: int):
    n, y0, y1 = reduce_array(x)
    q = n.astype(np.int64) + shift
    r = np.where(q & 1, _kcos(y0, y1), _ksin(y0, y1))
    return np.where(q & 2, -r, r)


def _sin_array(x):
    return np.where(np.abs(x) < _TINY_SIN, x, _sincos_array(x, 0))


def _cos_array(x):
    return _sincos_array(x, 1)


def _ktan_poly(x, y):
    """fdlibm's ``w = x + r ~ tan(x + y)`` with ``r`` the part beyond ``x``."""
    z = x * x
    w = z * z
    s = z * x
    r = poly(w, _T_ODD) + z * poly(w, _T_EVEN)
    r = y + z * (s * r + y)
    r += _T[0] * s
    return x + r, r


def _tan_folded(xf, w, r, iy):
    """tan (``iy = 1``) or -1/tan (``iy = -1``) of ``|x| >= _TAN_FOLD`` from ``xf = pi/4 - |x|``."""
    return iy - 2.0 * (xf - (w * w / (w + iy) - r))


def _minus_cot(x, w, r):
    """-1/(x + r), to within an ulp: the reciprocal refined with exact products of split parts."""
    z = hi21(w)
    v = r - (z - x)
    a = -1.0 / w
    t = hi21(a)
    return t + a * ((1.0 + t * z) + t * v)


def _tan_scalar(x: float):
    if not abs(x) < MEDIUM:
        return None
    if abs(x) < _TINY_TAN:
        return x
    q, y0, y1 = _reduce_scalar(x)
    if abs(y0) >= _TAN_FOLD:
        s = -1.0 if y0 < 0.0 else 1.0
        xf = (_PIO4 - s * y0) + (_PIO4LO - s * y1)
        w, r = _ktan_poly(xf, 0.0)
        return s * _tan_folded(xf, w, r, -1.0 if q & 1 else 1.0)
    w, r = _ktan_poly(y0, y1)
    return _minus_cot(y0, w, r) if q & 1 else w


def _tan_array(x):
    n, y0, y1 = reduce_array(x)
    odd = (n.astype(np.int64) & 1).astype(bool)
    fold = np.abs(y0) >= _TAN_FOLD
    s = np.where(y0 < 0.0, -1.0, 1.0)
    xf = (_PIO4 - s * y0) + (_PIO4LO - s * y1)
    xk = np.where(fold, xf, y0)
    w, r = _ktan_poly(xk, np.where(fold, 0.0, y1))
    folded = s * _tan_folded(xk, w, r, np.where(odd, -1.0, 1.0))
    res = np.where(fold, folded, np.where(odd, _minus_cot(xk, w, r), w))
    return np.where(np.abs(x) < _TINY_TAN, x, res)


def _asin_ratio(t):
    """fdlibm's rational approximation of (asin(s) - s)/s**3 in t = s*s."""
    return t * poly(t, _PS) / poly(t, _QS)


def _asin_near_one(t, s, w):
    """pi/2 - 2*asin(s) for |x| in [0.5, _ASIN_FAR), with s = sqrt(t) split so that 2*s is
    subtracted in extra precision."""
    f = hi21(s)
    c = (t - f * f) / (s + f)
    return _PIO4 - ((2.0 * s * w - (_PIO2_LO - 2.0 * c)) - (_PIO4 - 2.0 * f))


def _asin_scalar(x: float):
    a = abs(x)
    if not a < 1.0:
        return None
    if a < 0.5:
        return x if a < _TINY_SIN else x + x * _asin_ratio(x * x)
    t = (1.0 - a) * 0.5
    w = _asin_ratio(t)
    s = math.sqrt(t)
    r = _PIO2_HI - (2.0 * (s + s * w) - _PIO2_LO) if a >= _ASIN_FAR else _asin_near_one(t, s, w)
    return -r if x < 0.0 else r


def _asin_array(x):
    a = np.abs(x)
    small = a < 0.5
    t = np.where(small, x * x, (1.0 - a) * 0.5)
    w = _asin_ratio(t)
    s = np.sqrt(t)
    r = np.where(a >= _ASIN_FAR, _PIO2_HI - (2.0 * (s + s * w) - _PIO2_LO), _asin_near_one(t, s, w))
    r = np.where(x < 0.0, -r, r)
    return np.where(small, np.where(a < _TINY_SIN, x, x + x * w), r)


def _acos_left(s, w):
    """acos for -1 < x <= -0.5, from s = sqrt((1 - |x|)/2) and w = the asin ratio of s**2."""
    return _PI - 2.0 * (s + (w * s - _PIO2_LO))


def _acos_right(z, s, w):
    """acos for 0.5 <= x < 1, from z = (1 - x)/2, s = sqrt(z) split for extra precision."""
    f = hi21(s)
    return 2.0 * (f + (w * s + (z - f * f) / (s + f)))


def _acos_scalar(x: float):
    a = abs(x)
    if not a < 1.0:
        return None
    if a < 0.5:
        return _PIO2_HI - (x - (_PIO2_LO - x * _asin_ratio(x * x)))
    z = (1.0 - a) * 0.5
    s, w = math.sqrt(z), _asin_ratio(z)
    return _acos_left(s, w) if x < 0.0 else _acos_right(z, s, w)


def _acos_array(x):
    a = np.abs(x)
    small = a < 0.5
    z = np.where(small, x * x, (1.0 - a) * 0.5)
    w = _asin_ratio(z)
    s = np.sqrt(z)
    r = np.where(x < 0.0, _acos_left(s, w), np.where(x == 1.0, 0.0, _acos_right(z, s, w)))
    return np.where(small, _PIO2_HI - (x - (_PIO2_LO - x * w)), r)


def _atan_parts(a, p, q, r, s):
    """``(t, w)`` for a >= 0 and its interval's row: atan(a) = atan(c) + t - w, |w| << |t|."""
    t = (a * p - q) / (r + a * s)  # a is at most _AT_HUGE, past which atan rounds to pi/2
    z = t * t
    return t, t * (z * poly(z, _AT))


def _atan_scalar(x: float):
    a = min(abs(x), _AT_HUGE)
    p, q, r, s, hi, lo, _, _ = _AT_ROWS[bisect_right(_AT_BOUNDS, a)]
    t, w = _atan_parts(a, p, q, r, s)
    return math.copysign(hi - ((w - lo) - t), x)


def _atan_array(x):
    a = np.minimum(np.abs(x), _AT_HUGE)
    p, q, r, s, hi, lo, _, _ = _AT_TABLE.T[:, np.searchsorted(_AT_BOUNDS, a, side="right")]
    t, w = _atan_parts(a, p, q, r, s)
    return np.copysign(hi - ((w - lo) - t), x)


def _quotient_tail(ay, ax, t, m, e, ldexp):
    """The correction atan(ay/ax) - atan(t) for the rounding of ``t = fl(ay/ax)``, from the exact
    remainder of the division (ax = m * 2**e; ay/2**e is exact while 2**-900 < t < 2**900)."""
    p, pe = two_prod(t, m)
    return (((ldexp(ay, -e) - p) - pe) / m) / (1.0 + t * t)


def _atan2_scalar(y: float, x: float):
    if not (x != 0.0 and abs(x) < math.inf and abs(y) < math.inf):
        return None
    ax = abs(x)
    t = abs(y) / ax
    if t > _RATIO_HUGE:
        return math.copysign(_PIO2_HI, y)
    p, q, r, s, hi, lo, hi_left, lo_left = _AT_ROWS[bisect_right(_AT_BOUNDS, t)]
    sigma = -1.0 if x < 0.0 else 1.0
    if x < 0.0:
        hi, lo = hi_left, lo_left
    if t > _RATIO_TINY:
        lo += sigma * _quotient_tail(abs(y), ax, t, *math.frexp(ax), math.ldexp)
    t, w = _atan_parts(t, p, q, r, s)
    return math.copysign(hi - ((sigma * w - lo) - sigma * t), y)


def _atan2_array(y, x):
    ax = np.abs(x)
    t = np.abs(y) / ax
    m, e = np.frexp(ax)
    tail = np.where(t > _RATIO_TINY, _quotient_tail(np.abs(y), ax, t, m, e, np.ldexp), 0.0)
    p, q, r, s, hi, lo, hi_left, lo_left = _AT_TABLE.T[:, np.searchsorted(_AT_BOUNDS, t, side="right")]
    left = np.signbit(x)
    sigma = np.where(left, -1.0, 1.0)
    tt, w = _atan_parts(np.minimum(t, _AT_HUGE), p, q, r, s)
    lo = np.where(left, lo_left, lo) + sigma * tail
    z = np.where(left, hi_left, hi) - ((sigma * w - lo) - sigma * tt)
    res = np.copysign(np.where(t > _RATIO_HUGE, _PIO2_HI, z), y)
    if np.isnan(t).any():  # 0/0 and inf/inf: C99's table; NaN inputs stay NaN
        res = np.where((x == 0.0) & (y == 0.0), np.copysign(np.where(left, _PI, 0.0), y), res)
        quarter = np.where(left, 2.356194490192345, 0.7853981633974483)
        res = np.where(np.isinf(x) & np.isinf(y), np.copysign(quarter, y), res)
    return res


def sin(x):
    """Sine; within 1 ulp (fdlibm kernels after the reduction of pbmsim.portable.reduce, which is
    exact enough for every finite double: Payne-Hanek above 2**20*pi/2)."""
    return unary(x, _sin_scalar, _sin_array)


def cos(x):
    """Cosine; within 1 ulp over all finite doubles (see ``sin``)."""
    return unary(x, _cos_scalar, _cos_array)


def tan(x):
    """Tangent; within 1 ulp over all finite doubles (fdlibm k_tan.c after the same reduction)."""
    return unary(x, _tan_scalar, _tan_array)


def arcsin(x):
    """Inverse sine; within 1 ulp (fdlibm e_asin.c); NaN outside [-1, 1]."""
    return unary(x, _asin_scalar, _asin_array)


def arccos(x):
    """Inverse cosine; within 1 ulp (fdlibm e_acos.c); NaN outside [-1, 1]."""
    return unary(x, _acos_scalar, _acos_array)


def arctan(x):
    """Inverse tangent; within 1 ulp (fdlibm s_atan.c)."""
    return unary(x, _atan_scalar, _atan_array)


def arctan2(y, x):
    """The angle of the point (x, y), in [-pi, pi], with C99's special values (signed zeros,
    infinities); within 1 ulp: fdlibm's atan of |y/x| (e_atan2.c), corrected for the rounding of
    the quotient by its exact remainder, with pi - atan taken from a double-double table."""
    return binary(y, x, _atan2_scalar, _atan2_array)
