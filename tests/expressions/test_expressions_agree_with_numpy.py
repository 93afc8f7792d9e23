"""Random expressions of the allowed grammar agree with the same formula written by hand with
numpy and pbmsim.portable."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from pbmsim import expressions, portable
from pbmsim.expressions import MAX_LENGTH, ExpressionError, compile_expression
from pbmsim.portable.products import LARGEST, whole_power

# Each strategy yields (expression source, equivalent numpy source); the numpy source is eval'd
# by this test only, with literals as np.float64 so that 1/0 behaves as in numpy.
PROPERTY_VARIABLES = ["x", "y", "vx", "t"]
PROPERTY_PARAMS = {"k": -1.5, "c": 3.25, "n": 3.0}
NUMPY_NAME = {**{name: name for name in expressions.FUNCTIONS}, **expressions.ALIASES}
#: Where the reference formula takes each function: transcendental ones from pbmsim.portable (the
#: same bits on every CPU), the exact ones from numpy.
MODULE = {name: "pm" if expressions.FUNCTIONS[NUMPY_NAME[name]][0].__module__.startswith("pbmsim.portable") else "np"
          for name in NUMPY_NAME}
BINARY = {"+": "add", "-": "subtract", "*": "multiply", "/": "true_divide", "%": "remainder"}
COMPARE = {"<": "less", "<=": "less_equal", ">": "greater", ">=": "greater_equal",
           "==": "equal", "!=": "not_equal"}
EXPONENTS = ["2", "3", "-1", "0.5", "-2.5", "0", "64", "-64", "n", "-n", "k"]


ONE_ARGUMENT = [name for name, numpy_name in NUMPY_NAME.items()
                if expressions.FUNCTIONS[numpy_name][1] == 1]
TWO_ARGUMENTS = [name for name, numpy_name in NUMPY_NAME.items()
                 if expressions.FUNCTIONS[numpy_name][1] == 2]


def literal(value: float) -> tuple[str, str]:
    return f"({value!r})", f"np.float64({value!r})"


leaves = st.one_of(
    st.sampled_from([(name, name) for name in [*PROPERTY_VARIABLES, *PROPERTY_PARAMS]]),
    st.sampled_from([("pi", "np.float64(np.pi)"), ("e", "np.float64(np.e)")]),
    st.floats(-1e6, 1e6, allow_nan=False).map(literal),
    st.integers(-10, 10).map(lambda i: (f"({i})", f"np.float64({i})")),
)


@st.composite
def numbers(draw, depth: int = 4) -> tuple[str, str]:
    """A numeric expression from the allowed grammar and the same formula in numpy."""
    kind = draw(st.sampled_from(["leaf"] * 3 + ["binary", "negative", "positive", "power",
                                                "function", "function2", "clip", "if", "where"]))
    if depth == 0 or kind == "leaf":
        return draw(leaves)
    a, b, c = (draw(numbers(depth - 1)) for _ in range(3))
    if kind == "binary":
        op = draw(st.sampled_from(list(BINARY)))
        return f"({a[0]}) {op} ({b[0]})", f"np.{BINARY[op]}({a[1]}, {b[1]})"
    if kind == "negative":
        return f"-({a[0]})", f"np.negative({a[1]})"
    if kind == "positive":
        return f"+({a[0]})", a[1]
    if kind == "power":
        p = draw(st.sampled_from(EXPONENTS))
        name = p.lstrip("-")
        value = (-1.0 if p.startswith("-") else 1.0) * PROPERTY_PARAMS[name] if name in PROPERTY_PARAMS else float(p)
        if value == int(value) and abs(value) <= LARGEST:  # the compiler takes whole powers as products
            return f"({a[0]})**{p}", f"whole_power({a[1]}, {int(value)})"
        return f"({a[0]})**{p}", f"pm.power({a[1]}, np.float64({p}))"
    if kind == "function":
        f = draw(st.sampled_from(ONE_ARGUMENT))
        return f"{f}({a[0]})", f"{MODULE[f]}.{NUMPY_NAME[f]}({a[1]})"
    if kind == "function2":
        f = draw(st.sampled_from(TWO_ARGUMENTS))
        return f"{f}({a[0]}, {b[0]})", f"{MODULE[f]}.{NUMPY_NAME[f]}({a[1]}, {b[1]})"
    if kind == "clip":
        return f"clip({a[0]}, {b[0]}, {c[0]})", f"np.clip({a[1]}, {b[1]}, {c[1]})"
    if kind == "if":
        test = draw(conditions(depth - 1))
        return f"({a[0]}) if ({test[0]}) else ({b[0]})", f"np.where({test[1]}, {a[1]}, {b[1]})"
    test = draw(conditions(depth - 1) | numbers(depth - 1))  # where() takes any truthy number
    return f"where({test[0]}, {a[0]}, {b[0]})", f"np.where({test[1]}, {a[1]}, {b[1]})"


@st.composite
def conditions(draw, depth: int) -> tuple[str, str]:
    """A boolean expression: comparisons (maybe chained) joined by and/or/not."""
    kind = draw(st.sampled_from(["compare", "compare", "chain", "and", "or", "not"]))
    if depth == 0 or kind in ("compare", "chain"):
        a, b, c = (draw(numbers(max(depth - 1, 0))) for _ in range(3))
        op1, op2 = draw(st.sampled_from(list(COMPARE))), draw(st.sampled_from(list(COMPARE)))
        first = f"np.{COMPARE[op1]}({a[1]}, {b[1]})"
        if kind != "chain":
            return f"({a[0]}) {op1} ({b[0]})", first
        return (f"({a[0]}) {op1} ({b[0]}) {op2} ({c[0]})",
                f"np.logical_and({first}, np.{COMPARE[op2]}({b[1]}, {c[1]}))")
    a, b = draw(conditions(depth - 1)), draw(conditions(depth - 1))
    if kind == "not":
        return f"not ({a[0]})", f"np.logical_not({a[1]})"
    return f"({a[0]}) {kind} ({b[0]})", f"np.logical_{kind}({a[1]}, {b[1]})"


values = st.floats(allow_nan=True, allow_infinity=True) | st.floats(-10, 10)


@settings(max_examples=300, deadline=None)
@given(pair=numbers(), size=st.integers(1, 6), data=st.data())
def test_random_expressions_agree_with_the_same_formula_written_with_numpy_and_pbmsim_portable(pair, size, data):
    source, reference = pair
    assume(len(source) <= MAX_LENGTH)
    try:
        expression = compile_expression(source, variables=PROPERTY_VARIABLES,
                                        params=PROPERTY_PARAMS)
    except ExpressionError as error:
        assume("the limit is" not in error.message)  # size limits are tested on their own
        raise
    env = {name: np.array(data.draw(st.lists(values, min_size=size, max_size=size)))
           for name in PROPERTY_VARIABLES if name != "t"}
    env["t"] = data.draw(values)
    before = {name: np.copy(value) for name, value in env.items()}
    namespace = {"np": np, "pm": portable, "whole_power": whole_power, **env, **{k: np.float64(v) for k, v in PROPERTY_PARAMS.items()}}
    with np.errstate(all="ignore"):
        expected = np.broadcast_to(np.asarray(eval(reference, namespace), dtype=np.float64), (size,))
    got = expression(env, size)
    assert got.dtype == np.float64 and got.shape == (size,)
    # NaN == NaN here: assert_array_equal treats NaNs in the same places as equal (this numpy
    # has no equal_nan= keyword on it; strict= also checks shape and dtype).
    np.testing.assert_array_equal(got, expected, err_msg=source, strict=True)
    assert np.array_equal(got, expected, equal_nan=True)
    for name, value in before.items():
        np.testing.assert_array_equal(env[name], value)
