"""The allow-list compiler (pbmsim.expressions) refuses what is not allowed: each attack, with a
message and the offset it points at, in a scene too; bad names, sizes, nesting and powers."""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest

from expression_cases import SIZE, VARIABLES, evaluate, make_env, refuse
from pbmsim import expressions
from pbmsim.expressions import MAX_EXPONENT, MAX_LENGTH, MAX_NODES, ExpressionError, compile_expression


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
    from pbmsim.model.build import build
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
    assert time.perf_counter() - start < 30  # a hang guard, not a timing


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
