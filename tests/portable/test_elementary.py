"""The portable elementary functions (pbmsim.portable): error against correctly rounded
references (mpmath at 96 bits), C99's special values, numpy's shapes, and the same bits from the
plain-float path and the array path. Inputs come from fixed seeds."""

from __future__ import annotations

import ast
import math
import warnings
from pathlib import Path

import mpmath
import numpy as np
import pytest

import pbmsim.portable as pm
from pbmsim.portable import core as portable_core

UNARY = ["sin", "cos", "tan", "arcsin", "arccos", "arctan", "sinh", "cosh", "tanh", "exp", "log",
         "log2", "log10"]
BINARY = ["arctan2", "power", "hypot"]
REFERENCE = {
    "sin": mpmath.sin, "cos": mpmath.cos, "tan": mpmath.tan, "arcsin": mpmath.asin,
    "arccos": mpmath.acos, "arctan": mpmath.atan, "arctan2": mpmath.atan2, "sinh": mpmath.sinh,
    "cosh": mpmath.cosh, "tanh": mpmath.tanh, "exp": mpmath.exp, "log": mpmath.log,
    "log2": lambda x: mpmath.log(x, 2), "log10": mpmath.log10, "power": mpmath.power,
    "hypot": mpmath.hypot,
}
WORST_PIO2 = 6381956970095103 * math.ldexp(1.0, 797)  # the double closest to a multiple of pi/2


def magnitudes(rng, lo, hi, n, signed=True):
    """n values whose decimal exponents are uniform in [lo, hi), of random signs."""
    v = 10.0 ** rng.uniform(lo, hi, n)
    return v * rng.choice([-1.0, 1.0], n) if signed else v


def near_multiples_of_half_pi(rng, kmax, n):
    """The doubles next to k*pi/2 (up to 3 steps away), k log-uniform in [1, kmax)."""
    k = np.floor(10.0 ** rng.uniform(0, math.log10(kmax), n))
    with mpmath.workprec(200):
        x = np.array([float(mpmath.mpf(int(j)) * mpmath.pi / 2) for j in k])
    for _ in range(3):
        step = rng.integers(-1, 2, n)
        x = np.where(step > 0, np.nextafter(x, np.inf), np.where(step < 0, np.nextafter(x, 0.0), x))
    return x


def huge_arguments(rng, n):
    """Beyond the Cody-Waite range, with the double closest to a multiple of pi/2."""
    return np.append(magnitudes(rng, 6.25, 308.2, n), [WORST_PIO2, -WORST_PIO2])


def next_to_one(rng, n):
    """Values of either sign up to 1e-16 below 1 in magnitude."""
    return np.copysign(1 - magnitudes(rng, -16, -0.3, n, False), rng.uniform(-1, 1, n))


def over_under_exponents(rng, lo, hi, n):
    """(x, y) with y * log2(x) uniform in [lo, hi): results near overflow or underflow."""
    x = magnitudes(rng, 0.01, 3.0, n, signed=False)
    return x, rng.uniform(lo, hi, n) / np.log2(x)


CASES = [  # function, what the inputs are, inputs from a generator
    ("sin", "magnitudes below 2**20 pi/2", lambda r: (magnitudes(r, -310, 6.2, 2000),)),
    ("sin", "next to multiples of pi/2", lambda r: (near_multiples_of_half_pi(r, 1e6, 800),)),
    ("sin", "huge (Payne-Hanek)", lambda r: (huge_arguments(r, 400),)),
    ("cos", "magnitudes below 2**20 pi/2", lambda r: (magnitudes(r, -310, 6.2, 2000),)),
    ("cos", "next to multiples of pi/2", lambda r: (near_multiples_of_half_pi(r, 1e6, 800),)),
    ("cos", "huge (Payne-Hanek)", lambda r: (huge_arguments(r, 400),)),
    ("tan", "magnitudes below 2**20 pi/2", lambda r: (magnitudes(r, -310, 6.2, 1500),)),
    ("tan", "next to multiples of pi/2", lambda r: (near_multiples_of_half_pi(r, 1e6, 600),)),
    ("tan", "huge (Payne-Hanek)", lambda r: (huge_arguments(r, 300),)),
    ("arcsin", "uniform in [-1, 1]", lambda r: (r.uniform(-1, 1, 1500),)),
    ("arcsin", "next to +-1", lambda r: (next_to_one(r, 800),)),
    ("arcsin", "tiny", lambda r: (magnitudes(r, -310, -1, 500),)),
    ("arccos", "uniform in [-1, 1]", lambda r: (r.uniform(-1, 1, 1500),)),
    ("arccos", "next to +-1", lambda r: (next_to_one(r, 800),)),
    ("arccos", "tiny", lambda r: (magnitudes(r, -310, -1, 300),)),
    ("arctan", "all magnitudes", lambda r: (magnitudes(r, -310, 308, 1500),)),
    ("arctan", "around its interval bounds", lambda r: (r.uniform(-3, 3, 1500),)),
    ("arctan2", "all magnitudes", lambda r: (magnitudes(r, -300, 300, 1500),) * 2),
    ("arctan2", "comparable coordinates", lambda r: (r.uniform(-2, 2, 1500), r.uniform(-2, 2, 1500))),
    ("sinh", "all magnitudes", lambda r: (magnitudes(r, -310, 2.852, 1500),)),
    ("sinh", "uniform in [-25, 25]", lambda r: (r.uniform(-25, 25, 1500),)),
    ("cosh", "all magnitudes", lambda r: (magnitudes(r, -310, 2.852, 1500),)),
    ("cosh", "uniform in [-25, 25]", lambda r: (r.uniform(-25, 25, 1500),)),
    ("tanh", "all magnitudes", lambda r: (magnitudes(r, -310, 1.5, 1500),)),
    ("tanh", "uniform in [-3, 3]", lambda r: (r.uniform(-3, 3, 1500),)),
    ("exp", "its whole finite range", lambda r: (r.uniform(-745.2, 709.8, 1500),)),
    ("exp", "small magnitudes", lambda r: (magnitudes(r, -310, 0.5, 800),)),
    ("exp", "next to overflow", lambda r: (r.uniform(700.0, 709.79, 500),)),
    ("exp", "subnormal results", lambda r: (r.uniform(-745.2, -708.4, 500),)),
    ("log", "all positive doubles", lambda r: (magnitudes(r, -323.3, 308.25, 1500, False),)),
    ("log", "next to 1", lambda r: (1 + magnitudes(r, -16, -0.5, 1000),)),
    ("log2", "all positive doubles", lambda r: (magnitudes(r, -323.3, 308.25, 1500, False),)),
    ("log2", "next to 1 and sqrt(2)", lambda r: (np.append(1 + magnitudes(r, -16, -0.5, 600),
                                                            math.sqrt(2) * (1 + magnitudes(r, -16, -4, 400))),)),
    ("log10", "all positive doubles", lambda r: (magnitudes(r, -323.3, 308.25, 1500, False),)),
    ("log10", "next to 1", lambda r: (1 + magnitudes(r, -16, -0.5, 1000),)),
    ("power", "moderate bases and exponents", lambda r: (magnitudes(r, -20, 20, 1500, False),
                                                          r.uniform(-15, 15, 1500))),
    ("power", "bases next to 1, huge exponents", lambda r: (1 + magnitudes(r, -16, -3, 600),
                                                             magnitudes(r, 0, 18, 600))),
    ("power", "results next to overflow", lambda r: over_under_exponents(r, 1000.0, 1024.01, 600)),
    ("power", "results next to underflow", lambda r: over_under_exponents(r, -1080.0, -1020.0, 600)),
    ("power", "negative bases, integral exponents", lambda r: (-magnitudes(r, -5, 5, 500, False),
                                                                np.floor(r.uniform(-60, 60, 500)))),
    ("power", "subnormal bases", lambda r: (magnitudes(r, -323.3, -308, 300, False), r.uniform(-1, 1, 300))),
    ("hypot", "all magnitudes", lambda r: (magnitudes(r, -320, 308, 1500), magnitudes(r, -320, 308, 1500))),
    ("hypot", "comparable coordinates", lambda r: (r.normal(size=1500), r.normal(size=1500))),
]


def reference(fn, *columns):
    """The exact value at each point as ``(hi, ulp, rest)``: ``hi`` the nearest double, ``ulp``
    the unit in the last place of the exact value (2**-1074 below the normal range) and ``rest``
    the exact value minus ``hi``, in ulps."""
    n = columns[0].size
    hi, ulp, rest = np.empty(n), np.empty(n), np.zeros(n)
    with mpmath.workprec(96):
        for i, args in enumerate(zip(*(c.tolist() for c in columns))):
            exact = fn(*(mpmath.mpf(a) for a in args))
            hi[i] = h = float(exact)
            m, e = math.frexp(h)
            below = m in (0.5, -0.5) and abs(exact) < abs(h)  # just below a power of two
            ulp[i] = math.ldexp(1.0, max(e - 53 - below, -1074))
            if math.isfinite(h):
                rest[i] = float((exact - h) / ulp[i])
    return hi, ulp, rest


def ulp_errors(got, hi, ulp, rest):
    """|got - exact| in ulps of the exact value; inf where got is NaN or an infinity that the
    exact value does not round to."""
    with np.errstate(all="ignore"):
        err = np.abs((got - hi) / ulp - rest)
    err = np.where(np.isinf(hi) & (got == hi), 0.0, err)
    return np.where(np.isnan(err), np.inf, err)


def max_ulp_error(name, make, seed):
    columns = tuple(np.asarray(c, dtype=np.float64) for c in make(np.random.default_rng(seed)))
    err = ulp_errors(getattr(pm, name)(*columns), *reference(REFERENCE[name], *columns))
    worst = int(np.argmax(err))
    return float(err[worst]), tuple(float(c[worst]) for c in columns)


@pytest.mark.parametrize(("name", "what", "make"), CASES, ids=[f"{n}: {w}" for n, w, _ in CASES])
def test_every_function_is_within_one_ulp_of_the_correctly_rounded_value(name, what, make):
    err, where = max_ulp_error(name, make, seed=sum(map(ord, name + what)))
    assert err <= 1.0, f"{name}{where} is {err:.3f} ulp from the exact value"


def test_the_error_measure_sees_an_error_of_one_ulp():
    x = np.concatenate([np.linspace(0.1, 3.0, 50), np.linspace(-745.0, -700.0, 50)])
    exact = reference(mpmath.exp, x)
    hi = exact[0]
    assert ulp_errors(hi, *exact).max() <= 0.5
    assert ulp_errors(np.nextafter(hi, np.inf), *exact).min() > 0.5
    assert ulp_errors(np.nextafter(np.nextafter(hi, np.inf), np.inf), *exact).min() > 1.5


INF, NAN, PI, ONE_UP = math.inf, math.nan, math.pi, np.nextafter(1.0, 2.0)
SPECIAL_UNARY = {  # C99's (and numpy's) values, exact: signed zeros count
    "sin": [(0.0, 0.0), (-0.0, -0.0), (INF, NAN), (-INF, NAN), (5e-324, 5e-324), (-5e-324, -5e-324)],
    "cos": [(0.0, 1.0), (-0.0, 1.0), (INF, NAN), (5e-324, 1.0)],
    "tan": [(0.0, 0.0), (-0.0, -0.0), (-INF, NAN), (-5e-324, -5e-324)],
    "arcsin": [(0.0, 0.0), (-0.0, -0.0), (1.0, PI / 2), (-1.0, -PI / 2), (ONE_UP, NAN), (-INF, NAN)],
    "arccos": [(1.0, 0.0), (-1.0, PI), (0.0, PI / 2), (-0.0, PI / 2), (-ONE_UP, NAN), (INF, NAN)],
    "arctan": [(0.0, 0.0), (-0.0, -0.0), (INF, PI / 2), (-INF, -PI / 2), (1e300, PI / 2),
               (-5e-324, -5e-324)],
    "sinh": [(0.0, 0.0), (-0.0, -0.0), (INF, INF), (-INF, -INF), (711.0, INF), (-711.0, -INF),
             (5e-324, 5e-324)],
    "cosh": [(0.0, 1.0), (-0.0, 1.0), (INF, INF), (-INF, INF), (711.0, INF), (-711.0, INF)],
    "tanh": [(0.0, 0.0), (-0.0, -0.0), (INF, 1.0), (-INF, -1.0), (30.0, 1.0), (-30.0, -1.0),
             (-5e-324, -5e-324)],
    "exp": [(0.0, 1.0), (-0.0, 1.0), (INF, INF), (-INF, 0.0), (709.8, INF), (-746.0, 0.0),
            (-745.13, 5e-324), (5e-324, 1.0)],
    "log": [(0.0, -INF), (-0.0, -INF), (-1.0, NAN), (INF, INF), (-INF, NAN), (1.0, 0.0), (-5e-324, NAN)],
    "log2": [(0.0, -INF), (-0.0, -INF), (-1.0, NAN), (INF, INF), (1.0, 0.0), (5e-324, -1074.0), (0.5, -1.0)],
    "log10": [(0.0, -INF), (-0.0, -INF), (-2.0, NAN), (INF, INF), (1.0, 0.0), (1000.0, 3.0),
              (1e-300, -300.0)],
}
SPECIAL_UNARY = {name: [*rows, (NAN, NAN)] for name, rows in SPECIAL_UNARY.items()}
SPECIAL_BINARY = {
    "power": [(0.0, -3.0, INF), (-0.0, -3.0, -INF), (-0.0, -2.0, INF), (-0.0, -0.5, INF), (0.0, -INF, INF),
              (-0.0, -INF, INF), (-0.0, 3.0, -0.0), (0.0, 3.0, 0.0), (-0.0, 2.0, 0.0), (-0.0, 0.5, 0.0),
              (-0.0, INF, 0.0), (-1.0, INF, 1.0), (-1.0, -INF, 1.0), (1.0, NAN, 1.0), (1.0, -INF, 1.0),
              (NAN, 0.0, 1.0), (NAN, -0.0, 1.0), (-INF, 0.0, 1.0), (-2.0, 0.5, NAN), (-8.0, 1 / 3, NAN),
              (0.5, -INF, INF), (-0.5, -INF, INF), (2.0, -INF, 0.0), (-2.0, -INF, 0.0), (0.5, INF, 0.0),
              (-2.0, INF, INF), (-INF, -3.0, -0.0), (-INF, -2.0, 0.0), (-INF, -0.5, 0.0), (-INF, 3.0, -INF),
              (-INF, 2.0, INF), (-INF, 0.5, INF), (INF, -1e-300, 0.0), (INF, 2.5, INF), (-2.0, 3.0, -8.0),
              (-2.0, -3.0, -0.125), (-2.0, 1025.0, -INF), (-2.0, -1075.0, -0.0), (-2.0, -1074.0, 5e-324),
              (NAN, 1.0, NAN), (2.0, NAN, NAN), (10.0, 309.0, INF), (10.0, -324.0, 0.0), (2.0, 1024.0, INF),
              (2.0, -1074.0, 5e-324), (4.0, 0.5, 2.0), (-0.0, -1.0, -INF), (-INF, -1.0, -0.0),
              (-1.0, math.ldexp(1.0, 64) + 4096.0, 1.0), (-3.0, 33.0, -5559060566555523.0)],
    "arctan2": [(0.0, -0.0, math.pi), (-0.0, -0.0, -math.pi), (0.0, 0.0, 0.0), (-0.0, 0.0, -0.0),
                (0.0, -1.0, math.pi), (-0.0, -1.0, -math.pi), (0.0, 1.0, 0.0), (-0.0, 1.0, -0.0),
                (-1.0, 0.0, -PI / 2), (1.0, -0.0, PI / 2), (1.0, -INF, PI), (-1.0, -INF, -PI),
                (1.0, INF, 0.0), (-1.0, INF, -0.0), (INF, 5.0, math.pi / 2), (-INF, -5.0, -math.pi / 2),
                (INF, -INF, 3 * math.pi / 4), (-INF, -INF, -3 * math.pi / 4), (INF, INF, math.pi / 4),
                (-INF, INF, -math.pi / 4), (NAN, 1.0, NAN), (1.0, NAN, NAN), (1e300, 1e-300, math.pi / 2)],
    "hypot": [(INF, NAN, INF), (NAN, -INF, INF), (NAN, 1.0, NAN), (-3.0, 0.0, 3.0), (-0.0, -0.0, 0.0),
              (3.0, 4.0, 5.0), (1e308, 1e308, 1.4142135623730951e308), (5e-324, 5e-324, 5e-324),
              (-1.5e-323, 2e-323, 2.5e-323), (1.7976931348623157e308, 1.7976931348623157e308, INF)],
}


def same(a, b) -> bool:
    """Equal as values, zeros by sign, NaN equal to NaN."""
    a, b = float(a), float(b)
    return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1, a) == math.copysign(1, b))


@pytest.mark.parametrize("name", UNARY)
def test_special_values_follow_c99_on_both_paths(name):
    f = getattr(pm, name)
    x = np.array([row[0] for row in SPECIAL_UNARY[name]] * 2)  # past SMALL: the array path
    array = f(x)
    for i, (arg, want) in enumerate(SPECIAL_UNARY[name]):
        assert same(f(arg), want), f"{name}({arg}) = {f(arg)}, not {want}"
        assert same(array[i], want), f"{name}([{arg}, ...]) = {array[i]}, not {want}"


@pytest.mark.parametrize("name", BINARY)
def test_special_values_of_two_arguments_follow_c99_on_both_paths(name):
    f = getattr(pm, name)
    rows = SPECIAL_BINARY[name]
    array = f(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]))
    for i, (a, b, want) in enumerate(rows):
        assert same(f(a, b), want), f"{name}({a}, {b}) = {f(a, b)}, not {want}"
        assert same(array[i], want), f"{name}([{a}, ...], [{b}, ...]) = {array[i]}, not {want}"


def bits_equal(a, b) -> bool:
    """Bit for bit (every NaN counts as the same)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    both_nan = np.isnan(a) & np.isnan(b)
    return bool(np.all(both_nan | (a.view(np.int64) == b.view(np.int64))))


def mixed_inputs(rng, n):
    """Every kind of double: specials, subnormals, tiny, moderate, huge, next to 1 and pi/2."""
    specials = [0.0, -0.0, INF, -INF, NAN, 1.0, -1.0, 5e-324, -2.5e-320, 0.5, 2.0, 22.0, 709.9, -745.2]
    parts = [magnitudes(rng, -323, 308, n), rng.uniform(-30, 30, n), 1 + magnitudes(rng, -16, 0, n),
             near_multiples_of_half_pi(rng, 1e7, 256)]
    return rng.permutation(np.concatenate([specials, *parts]))


@pytest.mark.parametrize("name", UNARY)
def test_the_plain_float_path_gives_the_same_bits_as_the_array_path(name):
    f = getattr(pm, name)
    x = mixed_inputs(np.random.default_rng(7), 2 * portable_core.CHUNK)  # several chunks
    array = f(x)
    picks = np.r_[0 : x.size : 17, portable_core.CHUNK - 1 : portable_core.CHUNK + 1]
    assert bits_equal([f(float(x[i])) for i in picks], array[picks])
    small = x[: portable_core.SMALL]  # arrays this small go through the plain-float path
    assert bits_equal(f(small), array[: portable_core.SMALL])


@pytest.mark.parametrize("name", BINARY)
def test_the_plain_float_path_of_two_arguments_gives_the_same_bits_as_the_array_path(name):
    f = getattr(pm, name)
    rng = np.random.default_rng(8)
    x = mixed_inputs(rng, portable_core.CHUNK)
    y = np.concatenate([[0.0, 1.0, 2.0, -1.0, 0.5, 3.0, -3.0], mixed_inputs(rng, portable_core.CHUNK)])[: x.size]
    y = rng.permutation(y)
    array = f(x, y)
    picks = np.r_[0 : x.size : 11]
    assert bits_equal([f(float(x[i]), float(y[i])) for i in picks], array[picks])
    assert bits_equal(f(x[:5], y[:5]), array[:5])


def test_a_scalar_exponent_gives_the_same_bits_as_an_array_of_it():
    x = mixed_inputs(np.random.default_rng(9), 3000)
    for y in (0.0, 1.0, 2.0, -1.0, 0.5, 3.0, -0.5, 1e10):
        assert bits_equal(pm.power(x, y), pm.power(x, np.full(x.size, y))), y


def test_the_exact_exponents_are_the_correctly_rounded_operations():
    x = mixed_inputs(np.random.default_rng(10), 3000)
    with np.errstate(all="ignore"):
        assert bits_equal(pm.power(x, 2.0), x * x)
        assert bits_equal(pm.power(x, -1.0), 1.0 / x)
        assert bits_equal(pm.power(x, 1.0), x)
        positive = x[x > 0]
        assert bits_equal(pm.power(positive, 0.5), np.sqrt(positive))
    assert bits_equal(pm.power(x, 0.0), np.ones_like(x))


def test_integral_powers_that_are_representable_are_exact():
    for a in range(2, 40):
        b = 0
        while a**b < 2**53:
            assert pm.power(float(a), float(b)) == float(a**b), (a, b)
            assert pm.power(float(-a), float(b)) == float((-a) ** b), (-a, b)
            b += 1


def test_logarithms_are_exact_at_powers_of_their_base():
    k = np.arange(-1074, 1024)
    assert np.array_equal(pm.log2(np.ldexp(1.0, k)), k.astype(np.float64))
    assert np.array_equal(pm.log10(10.0 ** np.arange(0, 23)), np.arange(0, 23.0))
    assert pm.log(1.0) == 0.0 and pm.exp(0.0) == 1.0


@pytest.mark.parametrize("name", UNARY + BINARY)
def test_results_have_numpy_shapes_and_types(name):
    f, g = getattr(pm, name), getattr(np, name)
    args = (0.25, 0.5) if name in BINARY else (0.25,)
    shapes = [(), (1,), (3,), (2, 3), (0,), (40, 3), (portable_core.CHUNK + 1,)]
    for shape in shapes:
        full = [np.full(shape, a) for a in args]
        got, want = f(*full), g(*full)
        assert type(got) is type(want) and np.shape(got) == np.shape(want), shape
        assert np.asarray(got).dtype == np.float64
    assert type(f(*args)) is np.float64 and type(f(*(int(2 * a) for a in args))) is np.float64
    assert np.asarray(f(*(np.float32(a) for a in args))).dtype == np.float64
    assert f(*([a] * 3 for a in args)).shape == (3,)


@pytest.mark.parametrize("name", BINARY)
def test_two_arguments_broadcast_like_a_ufunc(name):
    f = getattr(pm, name)
    rng = np.random.default_rng(11)
    x, y = rng.uniform(0.1, 3, (5, 1)), rng.uniform(-2, 2, 7)
    got = f(x, y)
    assert got.shape == (5, 7)
    assert bits_equal(got, [[f(float(a), float(b)) for b in y] for a in x[:, 0]])
    assert bits_equal(f(x[:, 0], 1.5), [f(float(a), 1.5) for a in x[:, 0]])
    assert bits_equal(f(1.5, y), [f(1.5, float(b)) for b in y])
    big = rng.uniform(0.1, 3, (3, portable_core.CHUNK))
    assert bits_equal(f(big, y[:1]), f(big, np.full(big.shape, y[0])))


def test_no_function_warns_or_raises_on_special_values():
    x = np.array([0.0, -0.0, INF, -INF, NAN, 5e-324, -1.0, 1e300, -1e300, 800.0, -800.0] * 2)
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        for name in UNARY:
            getattr(pm, name)(x)
            [getattr(pm, name)(float(v)) for v in x]
        for name in BINARY:
            getattr(pm, name)(x[:, None], x[None, :])
            [getattr(pm, name)(float(a), float(b)) for a in x[:11] for b in x[:11]]


MODULES = ["elementary", "trig", "power", "reduce", "core"]
PORTABLE_NUMPY = {
    "abs", "array", "asarray", "broadcast_shapes", "broadcast_to", "copysign", "empty", "errstate",
    "float64", "floor", "fmax", "fmin", "frexp", "inf", "int32", "int64", "isinf", "isnan", "ldexp",
    "maximum", "minimum", "nan", "ndarray", "nonzero", "ones_like", "rint", "searchsorted",
    "signbit", "sqrt", "where",
}
PORTABLE_MATH = {"copysign", "floor", "frexp", "inf", "ldexp", "nan", "prod", "sqrt"}


@pytest.mark.parametrize("module", MODULES)
def test_the_modules_use_only_portable_operations(module):
    path = Path(pm.__file__).with_name(f"{module}.py")
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
            allowed = {"np": PORTABLE_NUMPY, "math": PORTABLE_MATH}.get(node.value.id)
            assert allowed is None or node.attr in allowed, f"{module}: {node.value.id}.{node.attr}"
        assert not isinstance(node, ast.BinOp) or not isinstance(node.op, (ast.Pow, ast.MatMult)), (
            f"{module}, line {node.lineno}: ** and @ call pow() and BLAS")
    assert len(path.read_text(encoding="utf-8").splitlines()) <= 400


def test_the_public_list_names_every_function():
    assert sorted(pm.__all__) == sorted(UNARY + BINARY)
    for name in pm.__all__:
        assert callable(getattr(pm, name)) and getattr(pm, name).__doc__


@pytest.mark.parametrize("n", [-4, -3, -2, -1, 0, 1, 2, 3, 4])
def test_whole_powers_as_products_are_within_three_ulp_and_follow_pow_s_special_values(n):
    from pbmsim.portable.products import whole_power

    rng = np.random.default_rng(11)
    x = np.concatenate([rng.uniform(-3, 3, 500), np.exp(rng.uniform(-60, 60, 500))])
    exact = np.array([float(mpmath.mpf(float(v)) ** n) for v in x])
    got = whole_power(x, n)
    assert np.all(np.abs(got - exact) <= 3 * np.spacing(np.abs(exact)))
    special = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 1.0, -1.0])
    with np.errstate(all="ignore"):
        np.testing.assert_array_equal(whole_power(special, n), np.power(special, float(n)))


def test_whole_power_refuses_other_exponents():
    from pbmsim.portable.products import whole_power

    for n in (0.5, 5, -5):
        with pytest.raises(ValueError, match="whole exponent"):
            whole_power(np.ones(2), n)
