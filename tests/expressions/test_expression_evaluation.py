"""Compiled expressions (pbmsim.expressions) evaluate as numpy would, never touch their inputs,
and their params and public types behave as documented."""

from __future__ import annotations

import ast
import pickle
import warnings

import numpy as np
import pytest

from expression_cases import PARAMS, SIZE, VARIABLES, evaluate, make_env, refuse
from pbmsim import expressions
from pbmsim.expressions import CompiledExpression, ExpressionError, compile_expression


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
