"""Fuzzing the scene pipeline with hostile and broken input (issue 8).

Every malformed scene must give clear messages at file:line:col — a ``SceneError`` whose every
problem has a position with line >= 1 — never a traceback, quickly and in bounded memory; a
mutant that still builds must run a very short simulation to success or ``SimulationFailure``.

The mutants come from the example scenes in ``scenes/*.yaml`` and the small scenes below (walls,
every kind of event, generators, expression fields, adaptive and implicit solvers):

* on the data: keys dropped, values replaced by the wrong type (str/int/float/bool/null/list/
  mapping), values swapped between keys, huge/tiny/non-finite numbers (1e308, -1e308, 5e-324,
  .nan, .inf), hostile names (emoji, right-to-left, combining marks, NUL, very long), deep nesting;
  then written back as YAML in block or flow style;
* on the text: duplicated, deleted and moved lines (duplicate keys), YAML tokens spliced in
  (anchors, aliases, tags, merge keys, documents), numbers replaced, truncation at any offset;
* on the bytes: random byte flips (so also invalid UTF-8).

Two hypothesis profiles, applied to the tests of this module only:

* ``ci`` (the default): about 300 examples in all (43 for each of the 7 property tests),
  derandomized so CI runs are deterministic;
* ``fuzz``: the dedicated run, 2 000 examples per property test (14 000 in all), random each run::

      PBMSIM_FUZZ=1 python -m pytest tests/scene/test_fuzz.py

  (``PBMSIM_FUZZ_EXAMPLES=N`` changes the per-test count.) A failure prints a
  ``@reproduce_failure`` blob; keep every crash found as a case in ``REGRESSIONS`` below.
"""

from __future__ import annotations

import copy
import math
import os
import re
import signal
import time
from contextlib import contextmanager
from datetime import timedelta
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis.control import currently_in_test_context, event as _event
from hypothesis import strategies as st

import pbmsim
from pbmsim.engine.build import build
from pbmsim.errors import SceneError, SimulationFailure
from pbmsim.scene.load import parse_scene
from pbmsim.scene import loader
from pbmsim.scene.loader import load_text

FUZZ = os.environ.get("PBMSIM_FUZZ") == "1"
_COMMON = dict(
    database=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
)
settings.register_profile("ci", max_examples=43, derandomize=True, deadline=timedelta(seconds=10), **_COMMON)
settings.register_profile(
    "fuzz", max_examples=int(os.environ.get("PBMSIM_FUZZ_EXAMPLES", "2000")), derandomize=False,
    deadline=timedelta(seconds=10), **_COMMON,
)
#: Applied per test (not loaded globally, so the rest of the suite keeps its own settings).
PROFILE = settings.get_profile("fuzz" if FUZZ else "ci")

#: Loading and building one mutant may take at most this long (a hang or a huge allocation
#: shows up as a failure, with the place it was stuck at). The goal is well under a second; the
#: margin is for a loaded CI machine.
TIME_LIMIT = 2.0 if FUZZ else 5.0
#: The very short run of a mutant that builds must end in success or SimulationFailure. Absurd
#: but valid values can make it slow: walls hit at 1e66 m/s fail only after the collision
#: stepper's 10,000 sub-steps (about 20 s), hence the fixed-step limit. An explicit adaptive
#: method (rk45, dop853) on a mutant made absurdly stiff (kd: 3.6e20) takes steps of 1e-23 s: the
#: step guard (the limit adaptive_steps) stops a hopeless one at once, but one that is merely
#: slow may take its 50,000 steps per frame: after its limit such a run is counted as
#: "stalled", not failed.
RUN_LIMIT = 60.0
ADAPTIVE_RUN_LIMIT = 5.0
#: A message a person can read: one line, not a dump.
MAX_MESSAGE = 1000

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = {p.stem: p.read_text(encoding="utf-8") for p in sorted((ROOT / "scenes").glob("*.yaml"))}

# Small scenes that together use every part of the format.
EXTRA = {
    "walls_and_events": """\
version: 1
name: walls_and_events
dim: 2
duration: 1.0
solver: {method: rk4, dt: 0.01}
output: {interval: 0.1, diagnostics: true}
defaults: {mass: 0.5, spring: {ks: 50, kd: 0.1}}
particles:
  - {name: nail, x: [0, 2], fixed: true}
  - {name: bob, x: [1, 2], v: [0, 0], mass: 1}
  - {name: ball, x: [2, 1]}
generators:
  - {type: chain, name: rope, n: 4, start: [-1, 1], end: [-2, 1], pin: ['rope[0]'], rest: 0.3}
forces:
  - {type: gravity, name: g, g: [0, -9.81]}
  - {type: drag, name: air, k: 0.1, applies_to: [bob, ball]}
  - {type: spring, name: tie, a: nail, b: bob, ks: 100, kd: 1, rest: 1.0}
  - {type: field, kind: wind, name: wind, amplitude: [1, 0], omega: 2.0, phase: 0.5}
walls:
  - {name: floor, point: [0, 0], normal: [0, 1], restitution: 0.5, friction: 0.3}
  - {name: side, point: [5, 0], normal: [-1, 0], applies_to: '*', epsilon: 1.0e-6, rest_speed: 0.01}
events:
  - {kind: create, at: 0.1, particle: {name: drop, x: [0.5, 1.5], v: [0, -1], mass: 0.2}}
  - kind: create
    at: 0.2
    generator: {type: chain, name: net, n: 3, start: [3, 1], end: [4, 1], pin: ['net[-1]']}
  - {kind: attach, at: 0.2, spring: hang, a: drop, b: 'net[0]', ks: 20, kd: 0.05, rest: 0.3}
  - {kind: detach, at: 0.5, spring: tie}
  - {kind: nail, at: 0.3, particle: ball, point: [2, 1.5]}
  - {kind: release, at: 0.6, particle: [ball], v: [1, 0]}
  - kind: drag
    from: 0.1
    until: 0.8
    particle: 'rope[-1]'
    ks: 40
    kd: 1
    path:
      - {t: 0.1, x: [-2, 1]}
      - {t: 0.8, x: [-2, 2]}
  - {kind: set, at: 0.4, target: g, values: {g: [0, -5]}}
  - {kind: set, at: 0.4, target: floor, values: {restitution: 0.2, friction: 0.1}}
  - {kind: disable, at: 0.3, force: wind}
  - {kind: enable, at: 0.7, force: wind}
check: {atol: 1.0e-9, rtol: 0}
""",
    "cloth_fields_3d": """\
version: 1
name: cloth_fields_3d
description: every built-in field on a small cloth, with an adaptive solver
dim: 3
duration: 0.5
solver: {method: rk45, rtol: 1.0e-5, atol: 1.0e-8, max_step: 0.01}
output: {interval: 0.05}
generators:
  - type: grid
    name: cloth
    nx: 3
    ny: 4
    origin: [0, 1, 0]
    along_i: [1, 0, 0]
    along_j: [0, 0, 1]
    mass: 0.01
    structural: {ks: 60, kd: 0.02}
    shear: true
    bend: {ks: 5}
    pin: ['cloth[0,*]', 'cloth[-1,0]']
forces:
  - {type: field, kind: vortex, name: swirl, center: [0, 0, 0], axis: [0, 1, 0], strength: 0.5, falloff: 2, core: 0.1}
  - {type: field, kind: radial, center: [0.5, 2, 0.5], strength: -0.1, falloff: 2, core: 0.05, mass_scaled: true}
  - {type: field, kind: uniform, force: [0, -0.05, 0], applies_to: 'cloth[1:3,*]'}
walls:
  - {name: floor, point: [0, 0, 0], normal: [0, 1, 0], restitution: 0.1, friction: 0.5, static_friction: 0.6}
events:
  - {kind: set, at: 0.2, target: swirl, values: {strength: 1.0, axis: [0, 0, 1]}}
""",
    "expressions": """\
version: 1
name: expressions
dim: 2
duration: 0.5
solver: {method: verlet, dt: 0.005}
output: {interval: 0.05, diagnostics: false}
particles:
  - {name: p, x: [1, 0], v: [0, 1]}
  - {name: q, x: [0, 1], mass: 2}
forces:
  - type: field
    kind: expression
    name: trap
    params: {k: 4.0, c: 0.5, n: 2}
    fx: "-k*x - c*vx + where(t > 0.2, 0.1, 0)"
    fy: "-k*y*abs(y)**n + clip(sin(t), -0.5, 0.5) if y < 1 else -m*9.81"
    applies_to: [p, q]
events:
  - {kind: set, at: 0.25, target: trap, values: {params: {k: 1.0, c: 0.1, n: 1}}}
  - {kind: set, at: 0.3, target: trap, values: {fx: "-x"}}
""",
    "implicit_chain": """\
version: 1
name: implicit_chain
dim: 3
duration: 0.2
solver: {method: implicit_euler, dt: 0.01}
particles:
  - {name: anchor, x: [0, 0, 0], fixed: true}
generators:
  - {type: chain, name: rope, n: 5, start: [0.1, 0, 0], end: [1, 0, 0], mass: 0.1, ks: 1000, kd: 1}
forces:
  - {type: gravity}
  - {type: spring, a: anchor, b: 'rope[0]', rest: 0, ks: 500}
""",
}
BASES = {**EXAMPLES, **EXTRA}
BASE_DATA = {name: load_text(text, name).data for name, text in BASES.items()}


def _names(data) -> list[str]:
    """Names and selectors that appear in a scene (values to swap in)."""
    out: set[str] = set()

    def visit(node):
        if isinstance(node, dict):
            for key, value in node.items():
                if key in ("name", "a", "b", "particle", "target", "force", "spring") and isinstance(value, str):
                    out.add(value)
                visit(value)
        elif isinstance(node, list):
            for item in node:
                visit(item)

    visit(data)
    return sorted(out)


NAMES = sorted({n for data in BASE_DATA.values() for n in _names(data)})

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


def _nested(depth: int, leaf):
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
    st.builds(_nested, st.integers(2, 150), st.sampled_from([0, "x", None, [0, 0]])),
    st.recursive(
        st.none() | st.booleans() | st.floats() | st.text(max_size=5),
        lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=4),
        max_leaves=8,
    ),
)


def _retyped(value):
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


def _paths(node, prefix=()):
    if isinstance(node, dict):
        for key, value in node.items():
            yield prefix + (key,)
            yield from _paths(value, prefix + (key,))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield prefix + (i,)
            yield from _paths(value, prefix + (i,))


def _get(data, path):
    for key in path:
        data = data[key]
    return data


def _set(data, path, value):
    _get(data, path[:-1])[path[-1]] = value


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
        paths = list(_paths(data))
        if not paths or not isinstance(data, dict):
            break
        op = draw(st.sampled_from(OPERATIONS))
        path = draw(st.sampled_from(paths))
        parent = _get(data, path[:-1])
        value = parent[path[-1]]
        if op == "drop":
            del parent[path[-1]]
        elif op == "replace":  # (copies: a later operation may change the value in place)
            _set(data, path, copy.deepcopy(draw(hostile)))
        elif op == "retype":
            _set(data, path, copy.deepcopy(draw(st.sampled_from(_retyped(value)))))
        elif op == "swap":
            other = draw(st.sampled_from(paths))
            if other[: len(path)] != path and path[: len(other)] != other:  # neither inside the other
                other_value = _get(data, other)
                _set(data, path, other_value)
                _set(data, other, value)
        elif op == "nest":
            _set(data, path, _nested(draw(st.integers(1, 120)), copy.deepcopy(value)))
        elif op == "rename" and isinstance(parent, dict):
            new = draw(st.sampled_from(KEYS) | st.text(max_size=8))
            if new not in parent:
                parent[new] = parent.pop(path[-1])
        elif op == "add_key" and isinstance(value, dict):
            value[draw(st.sampled_from(KEYS))] = copy.deepcopy(draw(hostile))
        elif op == "copy_in":  # a subtree of another scene where this one had something else
            donor = BASE_DATA[draw(st.sampled_from(sorted(BASES)))]
            donor_paths = list(_paths(donor))
            _set(data, path, copy.deepcopy(_get(donor, draw(st.sampled_from(donor_paths)))))
    return _dump(data, draw(st.sampled_from([False, True, None])), draw(st.booleans()))


def _dump(data, flow, unicode) -> str:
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
# The property


class TimeLimit(Exception):
    pass


@contextmanager
def time_limit(seconds: float):
    """Fail a mutant that takes too long, with a traceback of where it was stuck."""
    if not hasattr(signal, "setitimer"):
        yield
        return

    def expired(signum, frame):
        raise TimeLimit(f"took more than {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def assert_clear(error: SceneError, text: str | None) -> None:
    """Every problem is positioned (line >= 1, inside the file) and worded for a person."""
    assert error.problems, "a SceneError without problems"
    lines = (len(re.findall(r"\r\n|\r|\n", text)) + 2) if text is not None else None
    for problem in error.problems:
        where = problem.position
        assert where.line >= 1 and where.col >= 1, f"unpositioned problem: {problem}"
        if lines is not None:
            assert where.line <= lines, f"position past the end of the file: {problem}"
        message = problem.message
        assert isinstance(message, str) and message.strip(), f"empty message at {where}"
        assert "\n" not in message, f"a message over several lines: {message!r}"
        assert len(message) <= MAX_MESSAGE, f"a message of {len(message)} characters: {message[:200]}…"
        assert "Traceback" not in message and "Error(" not in message, message


def _short_duration(built) -> float:
    """A very short run: 0.01 s at most, and at most about 20 steps and 20 frames."""
    spec = built.scene.spec
    bounds = [0.01, spec.duration, 20 * spec.output.interval]
    bounds += [20 * h for h in (spec.solver.dt, spec.solver.max_step) if h is not None]
    return min(bounds)


def event(outcome: str) -> None:
    """Count outcomes (see them with --hypothesis-show-statistics), inside hypothesis tests."""
    if currently_in_test_context():
        _event(outcome)


def check_scene(text: str | None = None, *, data: bytes | None = None) -> str:
    """Load, build and briefly run one mutant; return 'refused', 'failed', 'stalled' or 'ran'."""
    from pbmsim.solvers import ADAPTIVE

    with time_limit(TIME_LIMIT):
        try:
            scene = pbmsim.loads(text, file="fuzz.yaml") if data is None else parse_scene(data, "fuzz.yaml")
            built = build(scene)
        except SceneError as error:
            assert_clear(error, text)
            event("refused")
            return "refused"
    adaptive = built.scene.spec.solver.method in ADAPTIVE
    try:
        with time_limit(ADAPTIVE_RUN_LIMIT if adaptive else RUN_LIMIT):
            pbmsim.simulate(built, duration=_short_duration(built))
    except SimulationFailure:
        event("built; the run failed")
        return "failed"
    except TimeLimit:
        if not adaptive:
            raise
        event("built; an adaptive run stalled")
        return "stalled"
    event("built and ran")
    return "ran"


# ----------------------------------------------------------------------------------------------
# The tests


@pytest.mark.parametrize("name", sorted(BASES))
def test_every_base_scene_builds_and_runs(name):
    assert check_scene(BASES[name]) == "ran"


@PROFILE
@given(mutated_data())
def test_mutated_data_is_refused_clearly_or_runs(text):
    check_scene(text)


@PROFILE
@given(mutated_text(), st.booleans())
def test_mutated_text_is_refused_clearly_or_runs(text, pure_python):
    # Half of them through PyYAML's own parser: the path taken where PyYAML has no libyaml.
    composer = loader._COMPOSER
    loader._COMPOSER = loader._ComposeOnly if pure_python else composer
    try:
        check_scene(text)
    finally:
        loader._COMPOSER = composer


@PROFILE
@given(flipped_bytes())
def test_flipped_bytes_are_refused_clearly_or_run(data):
    check_scene(data=data)


@PROFILE
@given(st.sampled_from(sorted(BASES)), st.data())
def test_truncated_scenes_are_refused_clearly_or_run(name, data):
    text = BASES[name]
    check_scene(text[: data.draw(st.integers(0, len(text)))])


@PROFILE
@given(st.sampled_from(sorted(BASES)), st.integers(1, 400), st.sampled_from(["[", "{a: ", "- ", "{a: [", "? "]))
def test_deep_nesting_is_refused_clearly_or_runs(name, depth, opener):
    closer = {"[": "]", "{a: ": "}", "- ": "", "{a: [": "]}", "? ": ""}[opener]
    if opener in ("- ", "? "):  # block nesting: one level per line, indented
        nest = "".join("  " * k + opener + "\n" for k in range(depth)) + "  " * depth + "0\n"
        text = BASES[name] + "particles:\n" + nest
    else:
        text = BASES[name].replace("particles:\n", "particles_:\n") + "particles: " + opener * depth + "0" + closer * depth + "\n"
    check_scene(text)


@PROFILE
@given(st.sampled_from(sorted(BASES)), st.sampled_from(sorted(KEYS)), hostile)
def test_hostile_values_anywhere_are_refused_clearly_or_run(name, key, value):
    data = copy.deepcopy(BASE_DATA[name])
    paths = [p for p in _paths(data) if p[-1] == key] or [(key,)]
    for path in paths:
        _set(data, path, value)
    check_scene(_dump(data, None, True))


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
    numbers = [p for p in _paths(data) if type(_get(data, p)) in (int, float) and p[-1] != "version"]
    selectors = [p for p in _paths(data) if isinstance(_get(data, p), str)
                 and any(k in p for k in ("applies_to", "pin", "particle", "a", "b"))]
    for path in draw(st.lists(st.sampled_from(numbers), min_size=1, max_size=4)) if numbers else []:
        _set(data, path, draw(st.sampled_from(EXTREMES) | st.floats(allow_nan=False, allow_infinity=False)))
    for path in draw(st.lists(st.sampled_from(selectors), max_size=2)) if selectors else []:
        _set(data, path, draw(st.sampled_from(SELECTORS)))
    return _dump(data, draw(st.sampled_from([False, True, None])), True)


@PROFILE
@given(extreme_numbers())
def test_extreme_numbers_and_other_selectors_are_refused_clearly_or_run(text):
    check_scene(text)


# ----------------------------------------------------------------------------------------------
# Crashes the fuzzer found, kept as explicit cases: (scene text, a part of the message expected)

HEAD = "version: 1\nname: t\ndim: 2\nduration: 1.0\nsolver: {method: rk4, dt: 0.01}\n"
ONE = HEAD + "particles:\n  - {name: a, x: [0, 0]}\n"
TWO = ONE + "  - {name: b, x: [1, 0]}\n"
CHAIN = "generators:\n  - {type: chain, name: r, n: 3, start: [0, 1], end: [1, 1]}\n"

REGRESSIONS = [
    # User text pasted raw into a message: a newline or a control character broke the one-line
    # `file:line:col: message` (now escaped and cut by `shown`).
    pytest.param(HEAD.replace("name: t", 'name: "a\\nb"'), "'a\\nb' is not a valid name", id="name-with-newline"),
    pytest.param(ONE + '"x\\ty\\a": 1\n', "unknown field 'x\\ty\\x07'", id="key-with-control-characters"),
    pytest.param(ONE + "forces:\n  - {type: gravity, applies_to: \"a\\nb\"}\n", "'a\\nb' is not a selector", id="selector-with-newline"),
    pytest.param(TWO + "forces:\n  - {type: spring, a: a, b: \"\\n\u00a4x\"}\n", "'\\n\u00a4x' is not a selector", id="spring-end-with-newline"),
    # Numbers beyond float64: Python's int() advice ("use sys.set_int_max_str_digits()") and
    # a 400-digit "got" were the message.
    pytest.param(ONE.replace("x: [0, 0]", "x: [0, 0], mass: 1" + "0" * 5000), "out of range: scene numbers are float64", id="5000-digit-integer"),
    pytest.param(ONE.replace("x: [0, 0]", "x: [0, 0], mass: 1" + "0" * 400), "out of range: scene numbers are float64", id="400-digit-integer"),
    pytest.param(ONE.replace("x: [0, 0]", "x: [1e400, 0]"), "the number 1e400 is out of range", id="float-overflow"),
    pytest.param(ONE.replace("x: [0, 0]", "x: [0x" + "f" * 300 + ", 0]"), "is out of range", id="huge-hex"),
    # YAML structure: a KeyError for a collection tag on a scalar; a key's tag not checked; a
    # RecursionError reported at 1:1 for a recursive alias and deep nesting (which took ~1 s).
    pytest.param(ONE + "output: !!seq e\n", "the YAML tag '!!seq' does not fit a single value", id="seq-tag-on-a-scalar"),
    pytest.param("!!map e", "the YAML tag '!!map' does not fit a single value", id="map-tag-on-the-document"),
    pytest.param(ONE + "? !!python/name:os.system\n: 1\n", "the YAML tag '!!python/name:os.system' is not allowed", id="python-tag-on-a-key"),
    pytest.param(ONE + "output: &x [*x]\n", "contains an alias of itself", id="recursive-alias"),
    pytest.param(ONE + "output: " + "[" * 10_000 + "]" * 10_000 + "\n", "nested more than 100 levels", id="10000-brackets"),
    pytest.param(ONE + "output: " + "{a: " * 5000 + "1" + "}" * 5000 + "\n", "nested more than 100 levels", id="5000-mappings"),
    # Characters YAML refuses were reported at 1:1 as "YAML error: unacceptable character … position 18".
    pytest.param(HEAD.replace("name: t", "name: a\x07b"), "fuzz.yaml:2:8: the character U+0007 is not allowed", id="bell-character"),
    # NEL, LS and PS end lines for YAML but not for editors: positions were past the file's end.
    pytest.param("\x85" * 5 + "version: 1\nname: [\n", "fuzz.yaml:3:1: YAML syntax error", id="nel-line-breaks"),
    # Limits bypassed by the timeline: a 1e8-particle chain created by an event hung, a grid
    # 1e5 x 1e5 asked numpy for 149 GiB.
    pytest.param(ONE + "events:\n  - {kind: create, at: 0.5, generator: {type: chain, name: r, n: 100000000, start: [0, 0], end: [1, 0]}}\n",
                 "the chain 'r' makes 100,000,000 particles; the limit is 2,000,000", id="created-chain-1e8"),
    pytest.param(ONE + "events:\n  - {kind: create, at: 0.5, generator: {type: grid, name: c, nx: 100000, ny: 100000, origin: [0, 0], along_i: [1, 0], along_j: [0, 1]}}\n",
                 "the grid 'c' makes 10,000,000,000 particles", id="created-grid-1e10"),
    pytest.param(ONE + "generators:\n  - {type: chain, name: r, n: 1" + "0" * 30 + ", start: [0, 0], end: [1, 0]}\n",
                 "the chain 'r' makes about 1e+30 particles", id="chain-1e30"),
    # `set` values were validated alone, not against the scene: a wrong dim made the run fail,
    # an unknown selector or a bad expression was silently ignored, a wall's bad point silently
    # dropped every wall for the rest of the run.
    pytest.param(ONE + "forces:\n  - {type: gravity, name: g}\nevents:\n  - {kind: set, at: 0.1, target: g, values: {g: [1, 2, 3]}}\n",
                 "with these values the force 'g' is not valid: 'g' must have 2 components", id="set-wrong-dim"),
    pytest.param(ONE + "forces:\n  - {type: gravity, name: g}\nevents:\n  - {kind: set, at: 0.1, target: g, values: {applies_to: zz}}\n",
                 "with these values the force 'g' is not valid: unknown particle or group 'zz'", id="set-unknown-selector"),
    pytest.param(ONE + "forces:\n  - {type: field, kind: expression, name: e, fx: x}\nevents:\n  - {kind: set, at: 0.1, target: e, values: {fx: 'x.y'}}\n",
                 "in 'fx': attribute access '.y' is not allowed", id="set-bad-expression"),
    pytest.param(TWO + "forces:\n  - {type: spring, name: s, a: a, b: b}\nevents:\n  - {kind: set, at: 0.1, target: s, values: {a: b}}\n",
                 "a spring joins 'b' to itself", id="set-spring-to-itself"),
    pytest.param(ONE + "walls:\n  - {name: w, point: [0, -1], normal: [0, 1]}\nevents:\n  - {kind: set, at: 0.1, target: w, values: {point: [0, 0, 0]}}\n",
                 "with these values the wall 'w' is not valid: 'point' must have 2 components", id="set-wall-point-3d"),
    pytest.param(ONE + "forces:\n  - {type: gravity, name: g}\nevents:\n  - {kind: set, at: 0.1, target: g, values: {g: {a: 1}}}\n",
                 "the new value of 'g' is not valid: 'g' must be a list; got a mapping", id="set-wording"),
    # Wording: a selector too long was "the wrong form"; "between 1 and None"; a drag of an
    # unknown particle said it twice.
    pytest.param(ONE + "forces:\n  - {type: gravity, applies_to: " + "x" * 300 + "}\n", "'applies_to' is too long: at most 200 characters", id="selector-too-long"),
    pytest.param(ONE + "events:\n  - {kind: drag, from: 0, until: 1, particle: a, ks: 1, path: []}\n", "'path' has 0 items; give at least 1", id="empty-path"),
    pytest.param(ONE + "events:\n  - {kind: drag, from: 0, until: 0.5, particle: zz, ks: 1, path: [{t: 0, x: [0, 0]}]}\n",
                 "unknown particle or group 'zz'", id="drag-unknown-particle-once"),
    # A ValueError (np.concatenate of nothing) from an empty selection list in the timeline.
    pytest.param(ONE + "events:\n  - {kind: nail, at: 0.1, particle: []}\n", "'particle' is an empty list; give at least one particle", id="nail-nothing"),
    pytest.param(ONE + "events:\n  - {kind: release, at: 0.1, particle: []}\n", "'particle' is an empty list", id="release-nothing"),
    # An IndexError from a name created twice and a created generator with pins (found in the
    # mask-based selection that replaced sorting every selection).
    pytest.param(ONE + "events:\n  - {kind: create, at: 0.1, particle: {name: d, x: [0, 1]}}\n  - {kind: create, at: 0.1, particle: {name: d, x: [0, 1]}}\n"
                 "  - {kind: create, at: 0.2, generator: {type: chain, name: n, n: 3, start: [3, 1], end: [4, 1], pin: ['n[-1]']}}\n",
                 "the name 'd' is already used", id="duplicate-created-name-then-pins"),
]


@pytest.mark.parametrize("text, expected", REGRESSIONS)
def test_regressions_are_refused_clearly_and_quickly(text, expected):
    started = time.perf_counter()
    with pytest.raises(SceneError) as caught:
        build(pbmsim.loads(text, file="fuzz.yaml"))
    assert time.perf_counter() - started < TIME_LIMIT
    assert_clear(caught.value, text)
    assert str(caught.value).count(expected) == 1, str(caught.value)  # said once, however it is reached
    assert check_scene(text) == "refused"


#: Crashes on scenes that are valid: they must build and run.
VALID_REGRESSIONS = [
    # np.concatenate of nothing: a wall that stops nothing (`applies_to: []`) when a create event
    # checked the free side of the walls.
    pytest.param(ONE + "walls:\n  - {point: [0, -1], normal: [0, 1], applies_to: []}\n"
                 "events:\n  - {kind: create, at: 0.005, particle: {name: c, x: [0, 1]}}\n", id="wall-stopping-nothing-and-a-create"),
]


@pytest.mark.parametrize("text", VALID_REGRESSIONS)
def test_valid_regressions_build_and_run(text):
    assert check_scene(text) == "ran"


def test_many_overlapping_selectors_are_refused_quickly():
    # 100 pins of a whole 1,000,000-particle chain took 113 s (a sort per selection).
    text = HEAD + "generators:\n  - {type: chain, name: r, n: 1000000, start: [0, 0], end: [1, 0], pin: [" + ", ".join(["'r[*]'"] * 100) + "]}\n"
    started = time.perf_counter()
    with pytest.raises(SceneError, match="selectors pick more than 50,000,000 particles"):
        build(pbmsim.loads(text, file="fuzz.yaml"))
    assert time.perf_counter() - started < TIME_LIMIT
