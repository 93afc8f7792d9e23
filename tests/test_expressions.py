"""Tests of the allow-list compiler for force-field expressions (pbmsim.expressions)."""

from __future__ import annotations

import ast
import pickle
import time
import warnings

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from pbmsim import expressions, portable
from pbmsim.portable.products import LARGEST, whole_power
from pbmsim.expressions import (
    MAX_EXPONENT,
    MAX_LENGTH,
    MAX_NODES,
    CompiledExpression,
    ExpressionError,
    compile_expression,
)

VARIABLES = ["x", "y", "vx", "vy", "t", "m"]
PARAMS = {"k": 2.0, "c": 0.5}
SIZE = 5


def make_env(size: int = SIZE) -> dict:
    rng = np.random.default_rng(1)
    env = {name: rng.normal(size=size) for name in VARIABLES if name != "t"}
    env["t"] = 0.25
    return env


def refuse(source: str, **kwargs) -> ExpressionError:
    kwargs.setdefault("variables", VARIABLES)
    kwargs.setdefault("params", PARAMS)
    with pytest.raises(ExpressionError) as info:
        compile_expression(source, **kwargs)
    return info.value


def evaluate(source: str, env: dict | None = None, params=PARAMS) -> np.ndarray:
    env = make_env() if env is None else env
    return compile_expression(source, variables=VARIABLES, params=params)(env, len(env["x"]))


# --- attacks -------------------------------------------------------------------------------

# (source, expected offset or None when any offset inside the source will do, words in the message)
ATTACKS = [
    ("x.tofile('p')", 1, "attribute access '.tofile'"),
    ("__import__('os')", 0, "double underscores"),
    ("().__class__", 2, "attribute access '.__class__'"),
    ("x.__class__", 1, "attribute access '.__class__'"),
    ("'{0.__class__}'.format(x)", 15, "attribute access '.format'"),
    ("f'{x}'", 0, "f-strings"),
    ("9**9**9", 3, "'**' needs a number literal or a declared param"),
    ("2**x", 3, "'**' needs a number literal or a declared param"),
    ("x**1000", 3, "at most 64"),
    ("(" * 1000 + "x" + ")" * 1000, 0, "2001 characters long; the limit is 500"),
    ("lambda: 1", 0, "lambda"),
    ("[i for i in x]", 0, "comprehensions"),
    ("x[0]", 1, "indexing"),
    ("open('f')", 0, "function 'open' is not available; allowed: sin, cos"),
    ("eval('1')", 0, "function 'eval' is not available"),
    ("getattr(x,'a')", 0, "function 'getattr' is not available"),
    ("1e999", 0, "too large"),
    ("9" * 400, 0, "too large"),
    ("10**400", 4, "at most 64"),
    ("sin(x, y)", 0, "takes 1 argument, got 2"),
    ("sin(x=1)", 4, "keyword arguments"),
    ("sin(*x)", 4, "unpacking"),
    ("kk*x", 0, "unknown name 'kk' (did you mean 'k'?)"),
    ("(x:=1)", 1, "':='"),
    ("b'x'", 0, "strings"),
    ("'x'", 0, "strings"),
    ("None", 0, "None"),
    ("True", 0, "True"),
    ("...", 0, "Ellipsis"),
    ("1j", 0, "1j"),
    ("x if y", None, "not a valid expression"),
    ("(sin, cos)", 0, "tuples"),
    ("{1: 2}", 0, "dicts"),
    ("[x]", 0, "lists"),
    ("{x}", 0, "sets"),
    ("sin(x)(y)", 0, "only functions named directly"),
    ("x(2)", 0, "'x' is not a function"),
    ("sin", 0, "'sin' is a function"),
    ("x // 2", 2, "floor(a / b)"),
    ("x ^ 2", 2, "'**'"),
    ("x & y", 2, "'and'"),
    ("x | y", 2, "'or'"),
    ("~x", 0, "'not'"),
    ("x @ y", 2, "'@'"),
    ("x << 2", 2, "'<<'"),
    ("x < y is y", 6, "'=='"),
    ("x in y", 2, "'in'"),
    ("__builtins__", 0, "double underscores"),
    ("x.real.__class__.__base__.__subclasses__()", None, "attribute access"),
]


@pytest.mark.parametrize(("source", "offset", "words"), ATTACKS, ids=[a[0][:30] for a in ATTACKS])
def test_each_attack_in_the_table_is_refused_with_a_message_and_an_offset(source, offset, words):
    error = refuse(source)
    assert words in error.message
    assert str(error) == error.message
    if offset is None:
        assert 0 <= error.offset <= len(source)
    else:
        assert error.offset == offset


IN_A_SCENE = [a for a in ATTACKS if a[1] is not None and "'" not in a[0] and '"' not in a[0]]


@pytest.mark.parametrize(("source", "offset", "words"), IN_A_SCENE, ids=[a[0][:30] for a in IN_A_SCENE])
def test_each_attack_in_a_scene_is_refused_at_its_line_and_column(source, offset, words):
    import pbmsim
    from pbmsim.engine.build import build
    from pbmsim.errors import SceneError

    head = "version: 1\nname: t\ndim: 2\nduration: 1.0\nsolver: {method: rk4, dt: 0.01}\n"
    line = f"  - {{type: field, kind: expression, params: {{k: 2}}, fx: '{source}'}}"
    text = head + "particles:\n  - {name: a, x: [0, 0]}\nforces:\n" + line + "\n"
    with pytest.raises(SceneError) as caught:
        build(pbmsim.loads(text, file="s.yaml"))
    (problem,) = caught.value.problems
    assert (problem.position.line, problem.position.col) == (9, line.index("'") + 2 + offset)
    assert problem.message.startswith("in 'fx': ") and words in problem.message


def test_attribute_calls_such_as_tofile_are_refused_with_a_column():
    error = refuse("1 + x.tofile()")
    assert error.message == "attribute access '.tofile' is not allowed in expressions"
    assert error.offset in (4, 5)


def test_unknown_names_suggest_the_closest_known_name_and_list_what_is_known():
    error = refuse("2 + kk*x")
    assert error.message == ("unknown name 'kk' (did you mean 'k'?); the known names are "
                             "variables: x, y, vx, vy, t, m; params: k, c")
    assert error.offset == 4


def test_unknown_names_without_a_close_match_still_list_what_is_known():
    error = refuse("qqqqqq", params={})
    assert "did you mean" not in error.message
    assert "variables: x, y, vx, vy, t, m; params: none" in error.message


def test_misspelt_functions_suggest_the_right_one():
    assert "did you mean 'sqrt'?" in refuse("sqrtt(x)").message


def test_dunder_names_get_their_own_message():
    for source in ("__import__", "__class__ + x", "__import__('os').system('x')",
                   "sin(x).y(__loader__)"):
        assert "double underscores" in refuse(source).message


def test_offsets_count_characters_not_utf8_bytes():
    assert refuse("x + ä.real").offset == 5


def test_offsets_account_for_leading_whitespace_and_line_breaks():
    assert refuse("   x + kk").offset == 7
    assert refuse("(x +\n kk)").offset == 6
    assert refuse("(x +\r\n kk)").offset == 7


def test_syntax_errors_point_into_the_source():
    error = refuse("x +* 2")
    assert error.message.startswith("not a valid expression")
    assert error.offset == 3


def test_long_sources_are_refused_before_parsing(monkeypatch):
    def parse(*args, **kwargs):
        raise AssertionError("ast.parse must not see an over-long source")

    monkeypatch.setattr(expressions.ast, "parse", parse)
    error = refuse("x" + " " * 611)
    monkeypatch.undo()
    assert error.message.startswith("expression is 612 characters long; the limit is 500: ")
    assert error.message.endswith("raise it with --limit expression_chars=N or PBMSIM_MAX_EXPRESSION_CHARS=N")
    assert error.offset == 0


def test_the_length_limit_is_a_parameter():
    source = "+".join(["x"] * 40)  # 79 characters
    assert "the limit is 50:" in refuse(source, max_length=50).message
    assert compile_expression(source, variables=VARIABLES, max_length=79).source == source


def test_deep_parentheses_are_refused_quickly_and_never_crash():
    assert evaluate("(" * 150 + "x" + ")" * 150).tolist() == make_env()["x"].tolist()
    start = time.perf_counter()
    for depth in (240, 1000, 100_000):
        with pytest.raises(ExpressionError):
            compile_expression("(" * depth + "x" + ")" * depth, variables=VARIABLES)
    assert time.perf_counter() - start < 1.0


@pytest.mark.parametrize("exception", [RecursionError, MemoryError, ValueError, OverflowError])
def test_parser_failures_become_expression_errors(monkeypatch, exception):
    def parse(*args, **kwargs):
        raise exception("boom")

    monkeypatch.setattr(expressions.ast, "parse", parse)
    assert "too complex" in refuse("x + 1").message


def test_expressions_with_too_many_nodes_are_refused():
    source = "+".join(["x"] * 200)
    assert len(source) <= MAX_LENGTH
    error = refuse(source)
    assert f"the limit is {MAX_NODES}" in error.message


def test_deep_nesting_is_refused_even_when_short():
    error = refuse("-" * 60 + "x")
    assert "nested more than 50 levels" in error.message
    assert 0 < error.offset < 61
    assert evaluate("-" * 40 + "x").tolist() == make_env()["x"].tolist()


def test_nul_and_non_utf8_characters_are_refused():
    assert refuse("x\0 + 1").offset == 1
    assert refuse("x + \ud800").offset == 4


def test_empty_and_non_text_sources_are_refused():
    assert "empty" in refuse("").message
    assert "empty" in refuse("   ").message
    assert "must be text" in refuse(3).message


def test_harmless_syntax_warnings_are_not_printed_or_raised():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert evaluate("1if x > 0 else 2").dtype == np.float64


# --- powers --------------------------------------------------------------------------------


def test_powers_accept_small_literal_or_param_exponents():
    env = make_env()
    x = env["x"]
    params = {"n": 3.0}
    with np.errstate(all="ignore"):  # x**0.5 of a negative x is NaN, as in the expression
        cases = [("x**2", x**2.0), ("x**-1", x**-1.0), ("x**+0.5", np.power(x, 0.5)),
                 ("x**64", x**64.0), ("x**-64", x**-64.0), ("x**n", x**3.0),
                 ("x**-n", x**-3.0), ("2**3", np.full(SIZE, 8.0))]
    for source, expected in cases:
        got = compile_expression(source, variables=VARIABLES, params=params)(env, SIZE)
        # pbmsim.portable's power, within 1 ulp of numpy's (both are within 1 ulp of exact).
        np.testing.assert_allclose(got, expected, rtol=4.5e-16, atol=0, err_msg=source)


def test_powers_refuse_computed_large_or_boolean_exponents():
    assert MAX_EXPONENT == 64.0
    for source in ("x**y", "x**(1/2)", "x**65", "x**-65", "x**n", "x**True", "x**(2*1)"):
        error = refuse(source, params={"n": 100.0})
        assert "'**'" in error.message or "True" in error.message, source
        assert error.offset in (3, 4), source  # the exponent, or just inside its parenthesis


# --- evaluation ----------------------------------------------------------------------------


def test_params_are_used_and_the_result_matches_numpy():
    env = make_env()
    got = evaluate("-k*x - c*vx", env)
    np.testing.assert_array_equal(got, -2.0 * env["x"] - 0.5 * env["vx"])


def test_examples_from_scene_files_evaluate():
    env = make_env()
    env["z"] = np.linspace(-1, 1, SIZE)
    expression = compile_expression("A*sin(w*t)*exp(-z**2)", variables=[*VARIABLES, "z"],
                                    params={"A": 3.0, "w": 2.0})
    np.testing.assert_allclose(expression(env, SIZE), 3.0 * np.sin(0.5) * np.exp(-env["z"] ** 2))


@pytest.mark.parametrize("source", ["2", "pi", "e", "k", "-k*pi", "t", "sin(t)", "t > 0",
                                    "1 if t > 0 else 2", "where(t, 1, 2)", "clip(5, 0, 1)"])
def test_constant_expressions_give_a_new_float64_array_of_the_right_shape(source):
    expression = compile_expression(source, variables=VARIABLES, params=PARAMS)
    env = make_env()
    first, second = expression(env, SIZE), expression(env, SIZE)
    assert first.dtype == np.float64 and first.shape == (SIZE,)
    assert first is not second
    first[:] = 99.0
    assert not np.any(second == 99.0)


@pytest.mark.parametrize("source", ["x", "+x", "(x)", "++x"])
def test_a_bare_variable_is_copied_never_handed_out(source):
    env = make_env()
    result = evaluate(source, env)
    assert result is not env["x"] and not np.shares_memory(result, env["x"])
    np.testing.assert_array_equal(result, env["x"])


def test_evaluating_does_not_mutate_env_arrays():
    env = make_env()
    before = {name: np.copy(value) for name, value in env.items()}
    for source in ["x", "-x", "x*2 + y", "where(x > 0, x, y)", "clip(x, y, m)", "abs(x)",
                   "x if x > y else -y", "min(x, y)", "+vx"]:
        result = evaluate(source, env)
        result += 1.0
    for name, value in before.items():
        np.testing.assert_array_equal(env[name], value)


def test_names_and_depends_on_velocity_report_only_the_variables_read():
    cases = {"-k*x - c*vx": ({"x", "vx"}, True), "sin(t)*m": ({"t", "m"}, False),
             "pi*k": (set(), False), "vy if y > 0 else 0": ({"vy", "y"}, True)}
    for source, (names, velocity) in cases.items():
        expression = compile_expression(source, variables=VARIABLES, params=PARAMS)
        assert expression.names == frozenset(names), source
        assert expression.depends_on_velocity is velocity, source
    vz = compile_expression("vz", variables=["vz"])
    assert vz.depends_on_velocity and vz.names == {"vz"}


def test_comparisons_and_logic_are_boolean_and_count_as_0_or_1_in_arithmetic():
    env = {name: np.array([-1.0, 0.0, 2.0]) for name in VARIABLES}
    env["y"] = np.array([1.0, 0.0, 1.0])
    assert evaluate("x > 0", env).tolist() == [0.0, 0.0, 1.0]
    assert evaluate("(x > 0) * 3", env).tolist() == [0.0, 0.0, 3.0]
    assert evaluate("-(x > 0)", env).tolist() == [-0.0, -0.0, -1.0]
    assert evaluate("(x > 0) - (y > 0)", env).tolist() == [-1.0, 0.0, 0.0]
    assert evaluate("(x >= 0) + (y > 0)", env).tolist() == [1.0, 1.0, 2.0]
    assert evaluate("sin(x > 0)", env).tolist() == [0.0, 0.0, np.sin(1.0)]
    assert evaluate("-1 < x < 2", env).tolist() == [0.0, 1.0, 0.0]
    assert evaluate("0 <= x < 3 != y*3", env).tolist() == [0.0, 1.0, 0.0]
    assert evaluate("x > 0 and y > 0 or x == -1", env).tolist() == [1.0, 0.0, 1.0]
    assert evaluate("not x", env).tolist() == [0.0, 1.0, 0.0]
    assert evaluate("x if y else 7", env).tolist() == [-1.0, 7.0, 2.0]
    assert evaluate("where(y, x, 7)", env).tolist() == [-1.0, 7.0, 2.0]


def test_operator_precedence_and_remainder_follow_python():
    env = {name: np.array([3.0, -7.0]) for name in VARIABLES}
    env["y"] = np.array([2.0, 3.0])
    env["m"] = np.array([5.0, 0.5])
    assert evaluate("-x**2", env).tolist() == [-9.0, -49.0]
    assert evaluate("2*x**2 + 1", env).tolist() == [19.0, 99.0]
    assert evaluate("x - y - m", env).tolist() == [-4.0, -10.5]
    assert evaluate("x / y / m", env).tolist() == [0.3, -7.0 / 3.0 / 0.5]
    assert evaluate("x % y", env).tolist() == [1.0, 2.0]  # sign of the divisor, as in Python
    assert evaluate("2**-1 * x", env).tolist() == [1.5, -3.5]


def test_aliases_compute_the_same_as_the_numpy_names():
    env = make_env()
    env["x"] = np.clip(env["x"], -0.9, 0.9)
    for alias, name in expressions.ALIASES.items():
        args = "x, y" if expressions.FUNCTIONS[name][1] == 2 else "x"
        np.testing.assert_array_equal(evaluate(f"{alias}({args})", env),
                                      evaluate(f"{name}({args})", env))


def test_every_function_is_callable_with_its_arity():
    env = make_env()
    for name, (function, arity) in expressions.FUNCTIONS.items():
        args = ", ".join(["x", "y", "m"][:arity])
        result = evaluate(f"{name}({args})", env)
        assert result.dtype == np.float64 and result.shape == (SIZE,), name


def test_division_by_zero_and_domain_errors_give_inf_or_nan_silently():
    env = {name: np.array([0.0, -1.0]) for name in VARIABLES}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert evaluate("1/x", env).tolist() == [np.inf, -1.0]
        assert np.isnan(evaluate("0/x", env)[0])
        assert np.isnan(evaluate("log(x)", env)[1])
        assert np.isnan(evaluate("x % 0", env)).all()
        assert evaluate("1/0", env).tolist() == [np.inf, np.inf]
        assert np.isinf(evaluate("exp(1000)", env)).all()


def test_wrong_sized_env_arrays_are_a_programming_error():
    expression = compile_expression("x + 1", variables=VARIABLES)
    with pytest.raises(ValueError, match="elements"):
        expression(make_env(3), 4)


def test_float32_env_arrays_still_give_float64():
    env = {"x": np.ones(3, dtype=np.float32)}
    for source in ("x", "x + 1"):
        assert compile_expression(source, variables=["x"])(env, 3).dtype == np.float64


# --- params and the public types -----------------------------------------------------------


@pytest.mark.parametrize("name", ["x", "vx", "pi", "e", "sin", "min", "atan2", "where"])
def test_param_names_that_shadow_variables_constants_or_functions_are_refused(name):
    error = refuse("1", params={name: 1.0})
    assert f"param '{name}' shadows" in error.message
    assert error.offset == 0


@pytest.mark.parametrize("name", ["2k", "k-1", "", "if", "lambda", "__class__", 3])
def test_param_names_must_be_plain_identifiers(name):
    error = refuse("1", params={name: 1.0})
    assert "param name" in error.message and error.offset == 0


@pytest.mark.parametrize("value", [float("nan"), float("inf"), "2", True, None, 1j])
def test_param_values_must_be_finite_real_numbers(value):
    assert "finite number" in refuse("k", params={"k": value}).message


def test_param_values_may_be_ints_or_numpy_floats():
    assert evaluate("k + c", params={"k": 1, "c": np.float32(0.5)}).tolist() == [1.5] * SIZE


def test_expression_errors_are_value_errors_that_pickle_with_their_offset():
    error = refuse("1 + x.tofile()")
    assert isinstance(error, ValueError)
    copy = pickle.loads(pickle.dumps(error))
    assert (copy.message, copy.offset) == (error.message, error.offset)
    assert ExpressionError("bad").offset == 0


def test_compiled_expressions_are_frozen_and_compare_by_source():
    first = compile_expression("x + 1", variables=VARIABLES)
    assert isinstance(first, CompiledExpression)
    assert first == compile_expression("x + 1", variables=VARIABLES)
    with pytest.raises(AttributeError):
        first.source = "x"  # type: ignore[misc]


def test_variables_may_be_given_as_a_set():
    expression = compile_expression("a + b", variables={"b", "a"})
    assert expression({"a": np.ones(2), "b": np.ones(2)}, 2).tolist() == [2.0, 2.0]
    assert "variables: a, b;" in refuse("q", variables={"b", "a"}).message


def test_the_compiled_tree_holds_no_python_eval():
    # A crude guard that the module keeps its promise: no eval/exec/compile calls in it.
    tree = ast.parse(open(expressions.__file__, encoding="utf-8").read())
    called = {node.func.id for node in ast.walk(tree)
              if isinstance(node, ast.Call) and isinstance(node.func, ast.Name)}
    assert not called & {"eval", "exec", "compile", "__import__"}


# --- property: agrees with numpy written by hand -------------------------------------------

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
