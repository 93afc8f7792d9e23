"""Force-field formulas from scene files, compiled once into closures by an allow-list.

A scene is untrusted text, so its formulas (``fx: "-k*y"``) are never given to ``eval`` (Python
objects reach ``__class__`` and from there anything; eval sandboxes such as numexpr or asteval
have each had escapes). The source is parsed with ``ast``, each node checked against the small
grammar below, anything else refused with a message and its offset. Accepted nodes become
nested closures over numpy's exact ufuncs and pbmsim.portable's functions on float64.
"""

from __future__ import annotations

import ast
import difflib
import keyword
import math
import numbers
import operator
import re
import warnings
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from pbmsim import portable
from pbmsim.limits import DEFAULT_LIMITS, how_to_raise

#: The default of ``max_length`` (the limit ``expression_chars``, see ``pbmsim.limits``).
MAX_LENGTH = DEFAULT_LIMITS.expression_chars
MAX_NODES = 300
MAX_DEPTH = 50
MAX_EXPONENT = 64.0

VELOCITIES = frozenset({"vx", "vy", "vz"})
CONSTANTS = {"pi": np.float64(np.pi), "e": np.float64(np.e)}
# name -> (function, number of arguments): pbmsim.portable's where numpy's bits depend on the CPU.
_ONE = {portable: "sin cos tan arcsin arccos arctan sinh cosh tanh exp log log10 log2", np: "sqrt abs floor ceil sign"}
_TWO = {portable: "arctan2 hypot", np: "minimum maximum"}
FUNCTIONS: dict[str, tuple[Callable[..., Any], int]] = {
    **{name: (getattr(module, name), 1) for module, names in _ONE.items() for name in names.split()},
    **{name: (getattr(module, name), 2) for module, names in _TWO.items() for name in names.split()},
    "where": (np.where, 3),
    "clip": (np.clip, 3),
}
ALIASES = {"asin": "arcsin", "acos": "arccos", "atan": "arctan", "atan2": "arctan2",
           "min": "minimum", "max": "maximum"}

_BINARY = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply,
           ast.Div: np.true_divide, ast.Mod: np.remainder}
_COMPARE = {ast.Lt: np.less, ast.LtE: np.less_equal, ast.Gt: np.greater,
            ast.GtE: np.greater_equal, ast.Eq: np.equal, ast.NotEq: np.not_equal}
# Operators people reach for by habit, with what to write instead.
_REFUSED_OPERATORS = {
    ast.FloorDiv: "'//' is not allowed; write floor(a / b)",
    ast.BitXor: "'^' is not allowed; write '**' for a power",
    ast.BitAnd: "'&' is not allowed; write 'and'",
    ast.BitOr: "'|' is not allowed; write 'or'",
    ast.Invert: "'~' is not allowed; write 'not'",
    ast.MatMult: "'@' is not allowed in expressions",
    ast.LShift: "'<<' is not allowed in expressions",
    ast.RShift: "'>>' is not allowed in expressions",
    ast.Is: "'is' is not allowed; write '=='",
    ast.IsNot: "'is not' is not allowed; write '!='",
    ast.In: "'in' is not allowed in expressions",
    ast.NotIn: "'not in' is not allowed in expressions",
}
_REFUSED_NODES = {
    ast.Lambda: "lambda functions", ast.ListComp: "comprehensions", ast.SetComp: "comprehensions",
    ast.DictComp: "comprehensions", ast.GeneratorExp: "comprehensions",
    ast.NamedExpr: "assignments ':='", ast.Starred: "'*' unpacking", ast.Dict: "dicts",
    ast.List: "lists", ast.Set: "sets", ast.Tuple: "tuples", ast.JoinedStr: "f-strings",
    ast.Slice: "slices",
}
_POWER_HELP = (f"'**' needs a number literal or a declared param as exponent, at most "
               f"{MAX_EXPONENT:g} in size")
_NEWLINE = re.compile(r"\r\n|\r|\n")


class ExpressionError(ValueError):
    """A refused expression. `offset` is the 0-based character index in the source where the problem starts."""

    def __init__(self, message: str, offset: int = 0):
        super().__init__(message)
        self.message = message
        self.offset = offset

    def __reduce__(self):  # keep the offset across pickling (e.g. to worker processes)
        return type(self), (self.message, self.offset)


@dataclass(frozen=True)
class CompiledExpression:
    source: str
    names: frozenset[str]
    depends_on_velocity: bool
    _run: Callable[[Mapping[str, Any]], Any] = field(repr=False, compare=False)

    def __call__(self, env: Mapping[str, np.ndarray], size: int) -> np.ndarray:
        """env maps variable names to float64 arrays of shape (size,) (t may be a Python float).

        Returns a NEW float64 array of shape (size,) — constants are broadcast (np.full)."""
        # Non-finite results are expected input here; the run loop reports them by force name.
        with np.errstate(all="ignore"):
            out = self._run(env)
        if type(out) is np.ndarray and out.shape == (size,) and out.dtype == np.float64:
            return out  # every node makes a new array; a bare variable was copied at compile time
        out = np.asarray(out)
        if out.ndim == 0:
            return np.full(size, out, dtype=np.float64)
        if out.shape != (size,):
            raise ValueError(f"expression {self.source!r} gave shape {out.shape}, expected "
                             f"({size},); the env arrays must all have {size} elements")
        return out.astype(np.float64)


class _Code(NamedTuple):
    """One compiled node: a closure ``run(env)``, or the folded constant ``value`` when run is None."""

    run: Callable[[Mapping[str, Any]], Any] | None
    value: Any = None
    boolean: bool = False      # comparisons and logic give bool arrays; arithmetic wants floats
    variable: str | None = None  # set for a bare variable read, whose result is the env array itself


def _apply(function: Callable[..., Any], args: list[_Code], boolean: bool = False) -> _Code:
    """Call `function` on the nodes' values: at compile time if all are constant, else in a closure."""
    if all(arg.run is None for arg in args):
        with np.errstate(all="ignore"):
            return _Code(None, function(*(arg.value for arg in args)), boolean)
    # Binary nodes with one constant side are the common case (-k*x); skip a call for the constant.
    if len(args) == 2 and args[0].run is None:
        left, g = args[0].value, args[1].run
        return _Code(lambda env: function(left, g(env)), boolean=boolean)
    if len(args) == 2 and args[1].run is None:
        f, right = args[0].run, args[1].value
        return _Code(lambda env: function(f(env), right), boolean=boolean)
    runs = [arg.run or (lambda env, value=arg.value: value) for arg in args]
    if len(runs) == 1:
        (f,) = runs
        return _Code(lambda env: function(f(env)), boolean=boolean)
    if len(runs) == 2:
        f, g = runs
        return _Code(lambda env: function(f(env), g(env)), boolean=boolean)
    return _Code(lambda env: function(*[run(env) for run in runs]), boolean=boolean)


def _as_float(code: _Code) -> _Code:
    """Make a comparison result usable in arithmetic as 0.0/1.0 (numpy refuses -bool, bool-bool)."""
    if not code.boolean:
        return code
    return _apply(lambda value: value.astype(np.float64), [code])


def _reduce(function: Callable[..., Any], codes: list[_Code]) -> _Code:
    result = codes[0]
    for code in codes[1:]:
        result = _apply(function, [result, code], boolean=True)
    return result


def _listing(names: Collection[str]) -> str:
    return ", ".join(names) if names else "none"


class _Compiler:
    def __init__(self, text: str, shift: int, variables: list[str], params: dict[str, np.float64]):
        self.text, self.shift = text, shift  # text is the source without leading whitespace
        self.variables, self.params = variables, params
        self.names: set[str] = set()

    # --- positions: ast gives 1-based lines and UTF-8 byte columns; users want characters ---
    def offset(self, lineno: int, col: int) -> int:
        starts = [0] + [m.end() for m in _NEWLINE.finditer(self.text)]
        start = starts[min(max(lineno, 1), len(starts)) - 1]
        line = self.text[start:]
        chars = len(line.encode("utf-8")[:max(col, 0)].decode("utf-8", "ignore"))
        return self.shift + min(start + chars, len(self.text))

    def error(self, message: str, node: ast.AST) -> ExpressionError:
        return ExpressionError(message, self.offset(node.lineno, node.col_offset))

    def after(self, node: ast.expr, char: str) -> int:
        """Offset of `char` after `node`, e.g. the dot of an attribute access."""
        end = self.offset(node.end_lineno, node.end_col_offset) - self.shift
        found = self.text.find(char, end)
        return self.shift + (found if found >= 0 else end)

    def refused_operator(self, op: ast.AST, left: ast.expr) -> ExpressionError:
        message = _REFUSED_OPERATORS[type(op)]
        return ExpressionError(message, self.after(left, message[1]))  # message starts "'op'"

    # --- the grammar ---
    def compile(self, node: ast.expr, depth: int) -> _Code:
        if depth > MAX_DEPTH:  # evaluation recurses once per level; keep it far from the stack limit
            raise self.error(f"expression is nested more than {MAX_DEPTH} levels deep; the limit is "
                             f"{MAX_DEPTH}; split it into simpler terms", node)
        depth += 1
        if isinstance(node, ast.Constant):
            return _Code(None, self.number(node))
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.BinOp):
            if isinstance(node.op, ast.Pow):
                base = _as_float(self.compile(node.left, depth))
                return _apply(portable.power_of, [base, _Code(None, self.exponent(node.right))])
            if type(node.op) not in _BINARY:
                raise self.refused_operator(node.op, node.left)
            args = [_as_float(self.compile(side, depth)) for side in (node.left, node.right)]
            return _apply(_BINARY[type(node.op)], args)
        if isinstance(node, ast.UnaryOp):
            operand = self.compile(node.operand, depth)
            if isinstance(node.op, ast.Not):
                return _apply(np.logical_not, [operand], boolean=True)
            if isinstance(node.op, ast.USub):
                return _apply(np.negative, [_as_float(operand)])
            if isinstance(node.op, ast.UAdd):
                return _as_float(operand)
            raise self.error(_REFUSED_OPERATORS[type(node.op)], node)
        if isinstance(node, ast.Compare):
            for op, left in zip(node.ops, (node.left, *node.comparators)):
                if type(op) not in _COMPARE:
                    raise self.refused_operator(op, left)
            sides = [self.compile(side, depth) for side in (node.left, *node.comparators)]
            # a < b < c means (a < b) and (b < c), as in Python
            pairs = [_apply(_COMPARE[type(op)], [left, right], boolean=True)
                     for op, left, right in zip(node.ops, sides, sides[1:])]
            return _reduce(np.logical_and, pairs)
        if isinstance(node, ast.BoolOp):
            function = np.logical_and if isinstance(node.op, ast.And) else np.logical_or
            return _reduce(function, [self.compile(value, depth) for value in node.values])
        if isinstance(node, ast.IfExp):
            test = self.compile(node.test, depth)
            branches = [_as_float(self.compile(side, depth)) for side in (node.body, node.orelse)]
            return _apply(np.where, [test, *branches])
        if isinstance(node, ast.Call):
            return self.call(node, depth)
        if isinstance(node, ast.Attribute):
            raise ExpressionError(f"attribute access '.{node.attr}' is not allowed in expressions",
                                  self.after(node.value, "."))
        if isinstance(node, ast.Subscript):
            raise ExpressionError("indexing with '[...]' is not allowed in expressions",
                                  self.after(node.value, "["))
        what = _REFUSED_NODES.get(type(node), f"'{type(node).__name__}' nodes")
        raise self.error(f"{what} are not allowed in expressions; use numbers, names, operators "
                         f"and functions such as sin(x)", node)

    def number(self, node: ast.Constant) -> np.float64:
        value = node.value
        if isinstance(value, (str, bytes)):
            raise self.error("strings are not allowed in expressions", node)
        if type(value) not in (int, float):  # bool, None, complex, Ellipsis
            raise self.error(f"{value!r} is not allowed in expressions; only real numbers are", node)
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):
            raise self.error("number is too large for a float64; write a smaller literal", node)
        return np.float64(number)

    def name(self, node: ast.Name) -> _Code:
        name = node.id
        if name.startswith("__"):
            raise self.error(f"names with double underscores such as '{name}' are not allowed "
                             f"in expressions", node)
        if name in self.variables:
            self.names.add(name)
            return _Code(operator.itemgetter(name), variable=name)
        if name in self.params:
            return _Code(None, self.params[name])
        if name in CONSTANTS:
            return _Code(None, CONSTANTS[name])
        if name in FUNCTIONS or name in ALIASES:
            raise self.error(f"'{name}' is a function; call it with arguments, e.g. {name}(x)", node)
        known = [*self.variables, *self.params, *CONSTANTS, *FUNCTIONS, *ALIASES]
        close = difflib.get_close_matches(name, known, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        raise self.error(f"unknown name '{name}'{hint}; the known names are variables: "
                         f"{_listing(self.variables)}; params: {_listing(list(self.params))}", node)

    def exponent(self, node: ast.expr) -> np.float64:
        # Only a known, small exponent: x**y with an unknown y is where powers explode or hang.
        sign, inner = 1.0, node
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            sign, inner = (-1.0 if isinstance(node.op, ast.USub) else 1.0), node.operand
        if isinstance(inner, ast.Constant):
            value = sign * self.number(inner)
        elif isinstance(inner, ast.Name) and inner.id in self.params:
            value = sign * self.params[inner.id]
        else:
            raise self.error(f"{_POWER_HELP}; for a variable exponent write exp(y*log(x))", node)
        if abs(value) > MAX_EXPONENT:
            raise self.error(f"{_POWER_HELP}; {value:g} is too large", node)
        return np.float64(value)

    def call(self, node: ast.Call, depth: int) -> _Code:
        if isinstance(node.func, ast.Attribute):  # 'x'.format(...), x.tofile(...)
            return self.compile(node.func, depth)
        if not isinstance(node.func, ast.Name):
            raise self.error("only functions named directly can be called, e.g. sin(x)", node)
        name = node.func.id
        if name.startswith("__"):
            return self.name(node.func)
        if name in self.variables or name in self.params or name in CONSTANTS:
            raise self.error(f"'{name}' is not a function; write {name}*(...) for a product", node)
        canonical = ALIASES.get(name, name)
        if canonical not in FUNCTIONS:
            close = difflib.get_close_matches(name, [*FUNCTIONS, *ALIASES], n=1)
            hint = f" did you mean '{close[0]}'?" if close else ""
            raise self.error(f"function '{name}' is not available;{hint} allowed: "
                             f"{', '.join(FUNCTIONS)} (also {', '.join(ALIASES)})", node)
        for keyword_arg in node.keywords:
            raise self.error(f"keyword arguments are not allowed; call {name}(...) with "
                             f"positional arguments only", keyword_arg)
        for arg in node.args:
            if isinstance(arg, ast.Starred):
                raise self.error("'*' unpacking is not allowed in expressions", arg)
        function, arity = FUNCTIONS[canonical]
        if len(node.args) != arity:
            raise self.error(f"function '{name}' takes {arity} argument{'s' * (arity > 1)}, "
                             f"got {len(node.args)}", node)
        args = [self.compile(arg, depth) for arg in node.args]
        if canonical != "where":  # where's first argument is a condition; others want floats
            args = [_as_float(arg) for arg in args]
        else:
            args = [args[0], *map(_as_float, args[1:])]
        return _apply(function, args)


def _check_params(params: Mapping[str, float], variables: list[str]) -> dict[str, np.float64]:
    checked = {}
    for name, value in params.items():
        if not isinstance(name, str) or not name.isidentifier() or keyword.iskeyword(name):
            raise ExpressionError(f"param name {name!r} is not a valid name; use letters, digits "
                                  f"and '_', not starting with a digit")
        if name.startswith("__"):
            raise ExpressionError(f"param name '{name}' must not start with '__'")
        for kind, taken in (("variable", variables), ("constant", CONSTANTS),
                            ("function", [*FUNCTIONS, *ALIASES])):
            if name in taken:
                raise ExpressionError(f"param '{name}' shadows the {kind} '{name}'; rename it")
        if isinstance(value, bool) or not isinstance(value, numbers.Real) \
                or not math.isfinite(float(value)):
            raise ExpressionError(f"param '{name}' must be a finite number, got {value!r}")
        checked[name] = np.float64(value)
    return checked


def compile_expression(source: str, *, variables: Collection[str],
                       params: Mapping[str, float] | None = None,
                       max_length: int = MAX_LENGTH) -> CompiledExpression:
    """Check `source` against the allow-list and compile it; raises ExpressionError if refused.
    ``max_length`` [characters] bounds the source (the scene's limit ``expression_chars``)."""
    variables = sorted(variables) if isinstance(variables, (set, frozenset)) else list(variables)
    for name in variables:  # the caller's own list: a clash here is a bug, not a user mistake
        if not name.isidentifier() or name in CONSTANTS or name in FUNCTIONS or name in ALIASES:
            raise ValueError(f"{name!r} cannot be an expression variable")
    checked_params = _check_params(params or {}, variables)
    if not isinstance(source, str):
        raise ExpressionError(f"expression must be text, got {type(source).__name__}")
    # Length first: it bounds the time and memory everything after it (the parser included) can take.
    if len(source) > max_length:
        raise ExpressionError(f"expression is {len(source)} characters long; the limit is {max_length}: "
                              f"shorten it (move constants into params), or {how_to_raise('expression_chars')}")
    for index, char in enumerate(source):
        if char == "\0" or "\ud800" <= char <= "\udfff":  # NUL or a lone surrogate (not UTF-8)
            raise ExpressionError(f"expression contains the invalid character {char!r}", index)
    text = source.lstrip()  # ast refuses leading indentation, which YAML may leave in
    if not text.strip():
        raise ExpressionError("expression is empty; write a formula such as '-k*x'")
    compiler = _Compiler(text, len(source) - len(text), variables, checked_params)
    try:
        with warnings.catch_warnings():  # SyntaxWarnings would print, or fail under -W error
            warnings.simplefilter("ignore")
            tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        offset = compiler.offset(exc.lineno or 1, 0) + max((exc.offset or 1) - 1, 0)
        raise ExpressionError(f"not a valid expression: {exc.msg}",
                              min(offset, len(source))) from None
    except (RecursionError, MemoryError, ValueError, OverflowError):
        raise ExpressionError("expression is too complex to parse; simplify it") from None
    size = sum(isinstance(node, ast.expr) for node in ast.walk(tree))
    if size > MAX_NODES:
        raise ExpressionError(f"expression has {size} parts; the limit is {MAX_NODES}; "
                              f"split it or move constant parts into params")
    for node in ast.walk(tree):  # a dunder anywhere is the mark of an escape attempt: say so first
        if isinstance(node, ast.Name) and node.id.startswith("__"):
            compiler.name(node)
    code = _as_float(compiler.compile(tree.body, 1))
    if code.run is None:
        value = code.value
        run = lambda env: value  # noqa: E731 - __call__ broadcasts it to a new array
    elif code.variable is not None:
        name = code.variable
        run = lambda env: np.array(env[name], dtype=np.float64)  # noqa: E731 - never hand out env's array
    else:
        run = code.run
    names = frozenset(compiler.names)
    return CompiledExpression(source, names, bool(names & VELOCITIES), run)
