"""Reduction of a trigonometric argument modulo pi/2, for pbmsim.portable.trig.

``x = n*pi/2 + (y0 + y1)`` with ``|y0 + y1| <~ pi/4`` and ``y0 + y1`` a double-double. Built, like
every portable function (see pbmsim.portable.core), from correctly rounded ``+ - * /`` and exact
operations only, so it gives the same bits on every x86-64 CPU.

* ``|x| < 2**20 * pi/2``: Cody-Waite with pi/2 in 33-bit pieces (fdlibm e_rem_pio2.c, "medium"
  case): ``n * pio2_1`` and the next pieces are exact products, and each round's rounding error is
  carried on exactly (two-sum). The three rounds are always done, so no element needs a branch;
  pi/2 is then represented to ~150 bits, enough for the worst cancellation of that range.
* larger finite ``|x|``: Payne-Hanek. ``x`` in three 24-bit integer pieces times 2/pi in 24-bit
  integer pieces (the bits of fdlibm k_rem_pio2.c's ``ipio2`` table) gives sums of products that
  are exact integers; carries make them 24-bit digits, the digits worth a multiple of 4 are
  dropped, and the fraction is summed from exact digits to ~2**-120 -- enough for the worst case
  among all doubles, whose remainder is ~2**-61 of pi/2.
"""

from __future__ import annotations

import numpy as np

from pbmsim.portable.core import two_prod, two_sum

MEDIUM = 1647099.3291652855  # 2**20 * pi/2: below it n < 2**20 and n * PIO2_1 is exact
INVPIO2 = 6.36619772367581382433e-01  # 2/pi rounded, only to choose n
PIO2_1 = 1.57079632673412561417e00  # first 33 bits of pi/2
PIO2_2 = 6.07710050630396597660e-11  # next 33 bits
PIO2_3 = 2.02226624871116645580e-21  # next 33 bits
PIO2_3T = 8.47842766036889956997e-32  # pi/2 - (PIO2_1 + PIO2_2 + PIO2_3)
PIO2_HI = 1.57079632679489655800e00  # pi/2 as a double-double, for Payne-Hanek's last step
PIO2_LO = 6.12323399573676603587e-17

# 2/pi in 24-bit digits (first digit worth 2**-24), three zero digits in front so that the
# window below may start before the first digit.
_IPIO2 = (
    "A2F9836E4E441529FC2757D1F534DDC0DB6295993C439041FE5163ABDEBBC561B7246E3A424DD2E00649"
    "2EEA09D1921CFE1DEB1CB129A73EE88235F52EBB4484E99C7026B45F7E413991D639835339F49C845F8B"
    "BDF9283B1FF897FFDE05980FEF2F118B5A0A6D1F6D367ECF27CB09B74F463F669E5FEA2D7527BAC7EBE5"
    "F17B3D0739F78A5292EA6BFB5FB11F8D5D0856033046FC7B6BABF0CFBC209AF4361DA9E391615EE61B08"
)
_DIGITS = np.array([0.0] * 3 + [float(int(_IPIO2[i : i + 6], 16)) for i in range(0, len(_IPIO2), 6)])
_TWO24 = 16777216.0
_TWOM24 = 1.0 / _TWO24
_WINDOW = 8  # digits of x * 2/pi kept below the dropped multiples of 4


def cody_waite(x, fn):
    """``(y0, y1)`` with ``y0 + y1 = x - fn * pi/2`` (``fn`` integral, ``|fn| <= 2**20``)."""
    r = x - fn * PIO2_1
    r, e2 = two_sum(r, fn * -PIO2_2)
    r, e3 = two_sum(r, fn * -PIO2_3)
    w = (fn * PIO2_3T - e3) - e2
    y0 = r - w
    return y0, (r - y0) - w


def _digits(ax: np.ndarray):
    """The 24-bit digits of ``ax * 2/pi`` from the last one worth less than 4, and the exponent
    ``q`` with the first digit worth ``2**(q - 22)``."""
    m, e = np.frexp(ax)
    z = m * _TWO24
    x0 = np.floor(z)
    z = (z - x0) * _TWO24
    x1 = np.floor(z)
    x2 = (z - x1) * _TWO24
    start = (e - 50) // 24 + 4  # + 3 for the zero digits in front of the table
    q = (e - 50) % 24
    f = []
    for j in range(_WINDOW):  # products of 24-bit integers, sums of three: all exact
        f.append(x0 * _DIGITS[start + j] + x1 * _DIGITS[start + j - 1] + x2 * _DIGITS[start + j - 2])
    for j in range(_WINDOW - 1, 0, -1):  # carries, so that f[1:] are 24-bit digits
        carry = np.floor(f[j] * _TWOM24)
        f[j] -= carry * _TWO24
        f[j - 1] += carry
    return f, q


def payne_hanek(ax: np.ndarray):
    """``(n, y0, y1)`` for finite ``ax >= MEDIUM`` (arrays)."""
    d, q = _digits(ax)
    a = np.ldexp(d[0], q - 22)
    h = (a - 4.0 * np.floor(a * 0.25)) + np.ldexp(d[1], q - 46)  # exact, in [0, 6)
    n = np.rint(h)
    r0 = h - n
    # Below 0 the fraction is -(|r0| - tail): complementing the digits keeps every term >= 0,
    # so that no cancellation loses the bits of a remainder close to a multiple of pi/2.
    neg = r0 < 0.0
    top = np.where(neg, -r0 - np.ldexp(1.0, q - 46), r0)
    t = [np.where(neg, (_TWO24 - 1.0) - d[j], d[j]) for j in range(2, _WINDOW)]
    t[-1] += neg
    p23 = np.ldexp(t[0] * _TWO24 + t[1], q - 94)
    p45 = np.ldexp(t[2] * _TWO24 + t[3], q - 142)
    p67 = np.ldexp(t[4] * _TWO24 + t[5], q - 190)
    hi, lo = two_sum(top, p23)
    lo += p45 + p67
    p, pe = two_prod(hi, PIO2_HI)
    pe += hi * PIO2_LO + lo * PIO2_HI
    y0 = p + pe
    y1 = pe - (y0 - p)
    sign = np.where(neg, -1.0, 1.0)
    return n, y0 * sign, y1 * sign


def reduce_array(x: np.ndarray):
    """``(n, y0, y1)`` for an array; NaN and infinities give NaN remainders."""
    fn = np.rint(x * INVPIO2)
    y0, y1 = cody_waite(x, fn)
    ax = np.abs(x)
    if not ax.max() < MEDIUM:
        big = np.nonzero((ax >= MEDIUM) & (ax < np.inf))
        if big[0].size:
            n, b0, b1 = payne_hanek(ax[big])
            sign = np.where(x[big] < 0.0, -1.0, 1.0)
            fn[big], y0[big], y1[big] = n * sign, b0 * sign, b1 * sign
    return fn, y0, y1
