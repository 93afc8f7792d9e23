"""How the fuzz tests break scenes: hostile values, and mutations of a scene's data (then
written back as YAML), of its text and of its bytes."""

from __future__ import annotations

import copy
import math

import yaml
from hypothesis import strategies as st

from fuzz_scenes import BASE_DATA, BASES, NAMES

# ----------------------------------------------------------------------------------------------
# Hostile values

NUMBERS = [
    0, -0.0, 1, -1, 2, 3, 4, 64, 65, 2**31, 2**63, 2**64, 10**18, 10**30, 10**400, -(10**400),
    1e308, -1e308, 1.7976931348623157e308, 5e-324, -5e-324, 1e-300, 1e-12, 0.5, 1e9,
    math.nan, math.inf, -math.inf,
]
UNICODE_NAMES = [
    "😀", "rope😀", "\u202eedor", "שלום", "مرحبا", "e\u0301", "a\u0300\u0301\u0302\u0303", "a\x00b", "\x00",
    "a" * 64, "a" * 65, "a" * 10_000, "\u200b", "\ufeffname", "名前", "Ω", "a\nb", "a\tb", "-a", "1a", "_",
    "rope\u0000[0]", "x\u2028y",
]
TEXTS = [
    "", " ", "x", "-k*x", "*", "rope[0]", "rope[-1]", "rope[2:5]", "cloth[0,*]", "cloth[*,-1]", "cloth[*]",
    "rope[", "rope[]", "rope[,]", "rope[0,0]", "cloth[0]", "rope[99999999999999999999999]",
    "rope[0:99999999999999999999]", "rope[-99999999999999999999:]", "cloth[1:0,*]", " rope [ 1 ] ",
    "1e3", "true", "null", "~", "0x10", ".nan", "__import__('os').system('true')", "x.__class__",
    "()" * 300, "(" * 200 + "x" + ")" * 200, "9" * 400 + "**9", "x**1e308", "x**n", "10**400",
    "sin(" * 60 + "x" + ")" * 60, "-" * 499 + "x", "x if y else", "lambda: 0", "[x]", "{}",
    "%", "'", '"', "${x}", "&a", "*a", "!!str", "? a", "<<", "euler", "chain", "grid", "field",
    "expression", "vortex", "create", "drag", "set", "from",
] + UNICODE_NAMES
STRUCTS = [
    [], {}, [[]], [{}], {"a": 1}, {"": None}, [1, 2], [1, 2, 3], [1, 2, 3, 4], [math.nan, 0],
    [1e308, -1e308], [5e-324, 0, 0], [0, 0], [0, 0, 0], [[0, 0]], [0] * 100, {"ks": 1, "kd": 1},
    {"type": "chain"}, {"kind": "uniform"}, {"t": 0, "x": [0, 0]}, ["a", "b"], [True, False], [None],
    {"name": "x", "x": [0, 0]},
]


def nested(depth: int, leaf):
    value = leaf
    for k in range(depth):
        value = [value] if k % 2 else {"k": value}
    return value


hostile = st.one_of(
    st.sampled_from(NUMBERS),
    st.sampled_from(TEXTS),
    st.sampled_from(STRUCTS),
    st.sampled_from(NAMES),
    st.booleans(),
    st.none(),
    st.integers(),
    st.floats(),
    st.text(max_size=30),
    st.builds(nested, st.integers(2, 150), st.sampled_from([0, "x", None, [0, 0]])),
    st.recursive(
        st.none() | st.booleans() | st.floats() | st.text(max_size=5),
        lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=4),
        max_leaves=8,
    ),
)


def retyped(value):
    """The same value in other types: the mistakes people make by hand."""
    out = [None, True, False, [value], {"value": value}, str(value)]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        out += [float(value)] + ([int(value)] if math.isfinite(value) else [])
        out += [-value, value * 1e300, value * 1e-300]
    if isinstance(value, list):
        out += [value[:-1], value + value, value[:1], {str(i): v for i, v in enumerate(value)}]
    if isinstance(value, dict):
        out += [list(value.values()), list(value)]
    if isinstance(value, str):
        out += [value * 200, value + "\x00", value[::-1], value.upper(), "😀" + value]
    return out


# ----------------------------------------------------------------------------------------------
# Mutations of the data


def paths_in(node, prefix=()):
    if isinstance(node, dict):
        for key, value in node.items():
            yield prefix + (key,)
            yield from paths_in(value, prefix + (key,))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield prefix + (i,)
            yield from paths_in(value, prefix + (i,))


def get_at(data, path):
    for key in path:
        data = data[key]
    return data


def set_at(data, path, value):
    get_at(data, path[:-1])[path[-1]] = value


OPERATIONS = ["drop", "replace", "retype", "swap", "nest", "rename", "add_key", "copy_in"]
KEYS = sorted({"version", "name", "dim", "duration", "solver", "method", "dt", "x", "v", "mass", "fixed", "type",
               "kind", "n", "nx", "ny", "start", "end", "pin", "a", "b", "ks", "kd", "rest", "at", "from", "until",
               "particle", "generator", "path", "t", "values", "target", "normal", "point", "fx", "fz", "params",
               "applies_to", "axis", "force", "spring", "g", "k", "particles", "generators", "forces", "walls",
               "events", "output", "interval", "defaults", "check", "zz", ""} | set(UNICODE_NAMES[:6]))


@st.composite
def mutated_data(draw):
    name = draw(st.sampled_from(sorted(BASES)))
    data = copy.deepcopy(BASE_DATA[name])
    for _ in range(draw(st.integers(1, 4))):
        paths = list(paths_in(data))
        if not paths or not isinstance(data, dict):
            break
        op = draw(st.sampled_from(OPERATIONS))
        path = draw(st.sampled_from(paths))
        parent = get_at(data, path[:-1])
        value = parent[path[-1]]
        if op == "drop":
            del parent[path[-1]]
        elif op == "replace":  # (copies: a later operation may change the value in place)
            set_at(data, path, copy.deepcopy(draw(hostile)))
        elif op == "retype":
            set_at(data, path, copy.deepcopy(draw(st.sampled_from(retyped(value)))))
        elif op == "swap":
            other = draw(st.sampled_from(paths))
            if other[: len(path)] != path and path[: len(other)] != other:  # neither inside the other
                other_value = get_at(data, other)
                set_at(data, path, other_value)
                set_at(data, other, value)
        elif op == "nest":
            set_at(data, path, nested(draw(st.integers(1, 120)), copy.deepcopy(value)))
        elif op == "rename" and isinstance(parent, dict):
            new = draw(st.sampled_from(KEYS) | st.text(max_size=8))
            if new not in parent:
                parent[new] = parent.pop(path[-1])
        elif op == "add_key" and isinstance(value, dict):
            value[draw(st.sampled_from(KEYS))] = copy.deepcopy(draw(hostile))
        elif op == "copy_in":  # a subtree of another scene where this one had something else
            donor = BASE_DATA[draw(st.sampled_from(sorted(BASES)))]
            donor_paths = list(paths_in(donor))
            set_at(data, path, copy.deepcopy(get_at(donor, draw(st.sampled_from(donor_paths)))))
    return dump_yaml(data, draw(st.sampled_from([False, True, None])), draw(st.booleans()))


def dump_yaml(data, flow, unicode) -> str:
    return yaml.safe_dump(data, default_flow_style=flow, allow_unicode=unicode, sort_keys=False, width=100)


# ----------------------------------------------------------------------------------------------
# Mutations of the text and the bytes

TOKENS = [
    "&a ", "*a", "*nope", "!!python/object:os.system ", "!!python/name:os.system", "!!binary ", "!!set ",
    "!!float ", "!!int ", "!!str ", "!!bool ", "!!null ", "!!map ", "!!seq ", "!custom ", "<<: *a\n", "? ",
    "- ", "{", "}", "[", "]", ",", ":", ": ", '"', "'", "|", ">", "%YAML 1.1\n", "%TAG ! tag:x,2000:\n",
    "---\n", "...\n", "\t", "# ", "@", "`", "\ufeff", "\x85", "\u2028", "\r", "\r\n", "\x07", "\x00", "\\",
    "\ufffd", "~", "null", " : ", "&a [*a]", "a: &b {x: *b}",
]
NUMBER_TEXTS = [
    "1e308", "-1e308", "5e-324", "1e-400", "1e400", ".nan", ".inf", "-.inf", "+.inf", "NaN", "inf",
    "0x7fffffffffffffffffff", "0o777", "0b101", "1_000", "1" + "0" * 400, "-" + "9" * 5000, "+.5", "-0",
    "0e0", "1.", ".", "1e", "1e+", "--1", "0x", "1,5", "１２", "٣",
]


@st.composite
def mutated_text(draw):
    if draw(st.booleans()):
        text = BASES[draw(st.sampled_from(sorted(BASES)))]
    else:
        text = draw(mutated_data())
    for _ in range(draw(st.integers(1, 3))):
        lines = text.splitlines(keepends=True) or [""]
        op = draw(st.sampled_from(["dup_line", "del_line", "move_line", "indent", "token", "number", "truncate",
                                   "char"]))
        i = draw(st.integers(0, len(lines) - 1))
        if op == "dup_line":  # a duplicated key, or an item twice
            lines.insert(draw(st.integers(0, len(lines))), lines[i])
        elif op == "del_line":
            del lines[i]
        elif op == "move_line":
            lines.insert(draw(st.integers(0, len(lines))), lines.pop(i))
        elif op == "indent":
            lines[i] = draw(st.sampled_from([" ", "  ", "    ", "\t", "- "])) + lines[i]
        text = "".join(lines)
        if op in ("token", "number", "char"):
            at = draw(st.integers(0, len(text)))
            end = at + draw(st.integers(0, 6))
            piece = {
                "token": lambda: draw(st.sampled_from(TOKENS)),
                "number": lambda: draw(st.sampled_from(NUMBER_TEXTS)),
                # (no lone surrogates: they cannot come from a file, and pbmsim.loads cannot encode them)
                "char": lambda: draw(st.characters(codec="utf-8")),
            }[op]()
            if op == "number":  # replace a number that is there, when the text has one
                digits = [k for k, c in enumerate(text) if c.isdigit()]
                if digits:
                    at = draw(st.sampled_from(digits))
                    end = at
                    while end < len(text) and (text[end].isalnum() or text[end] in ".-+"):
                        end += 1
            text = text[:at] + piece + text[end:]
        elif op == "truncate":
            text = text[: draw(st.integers(0, len(text)))]
    return text


@st.composite
def flipped_bytes(draw):
    data = bytearray(BASES[draw(st.sampled_from(sorted(BASES)))].encode("utf-8"))
    for _ in range(draw(st.integers(1, 8))):
        at = draw(st.integers(0, len(data) - 1))
        data[at] = draw(st.sampled_from([data[at] ^ (1 << draw(st.integers(0, 7))), draw(st.integers(0, 255))]))
    if draw(st.booleans()):
        data = data[: draw(st.integers(0, len(data)))]
    return bytes(data)


# ----------------------------------------------------------------------------------------------
# Extreme numbers and other selectors in an intact scene

EXTREMES = [
    0, -0.0, 1, -1, 2, 3, 0.5, 1e-9, 1e9, 1e300, -1e300, 1e308, -1e308, 5e-324, -5e-324, 1e-300,
    1.7976931348623157e308, 2**53 + 1, 10**30, 64, 65, 100, 1000,
]
SELECTORS = ["*", "rope", "rope[*]", "rope[0]", "rope[-1]", "rope[1:]", "rope[:-1]", "rope[2:1]", "cloth",
             "cloth[0,0]", "cloth[-1,*]", "cloth[*,0]", "cloth[1:3,1:]", "net[0]", "nail", "bob", "ball", "drop",
             "planet", "ion", "p", "q", "anchor", "a", "g", "floor"]


@st.composite
def extreme_numbers(draw):
    """A scene with its structure intact: some numbers replaced by extreme ones, some selectors
    by others — so that most mutants still build and run."""
    name = draw(st.sampled_from(sorted(BASES)))
    data = copy.deepcopy(BASE_DATA[name])
    numbers = [p for p in paths_in(data) if type(get_at(data, p)) in (int, float) and p[-1] != "version"]
    selectors = [p for p in paths_in(data) if isinstance(get_at(data, p), str)
                 and any(k in p for k in ("applies_to", "pin", "particle", "a", "b"))]
    for path in draw(st.lists(st.sampled_from(numbers), min_size=1, max_size=4)) if numbers else []:
        set_at(data, path, draw(st.sampled_from(EXTREMES) | st.floats(allow_nan=False, allow_infinity=False)))
    for path in draw(st.lists(st.sampled_from(selectors), max_size=2)) if selectors else []:
        set_at(data, path, draw(st.sampled_from(SELECTORS)))
    return dump_yaml(data, draw(st.sampled_from([False, True, None])), True)
