"""Crashes the fuzzer found, kept as explicit cases: each is refused with a clear message, said
once, quickly; or, for a valid scene, builds and runs."""

from __future__ import annotations

import time

import pytest

import pbmsim
from fuzz_checks import TIME_LIMIT, assert_clear, check_scene
from pbmsim.model.build import build
from pbmsim.errors import SceneError

HEAD = "version: 1\nname: t\ndim: 2\nduration: 1.0\nsolver: {method: rk4, dt: 0.01}\n"
ONE = HEAD + "particles:\n  - {name: a, x: [0, 0]}\n"
TWO = ONE + "  - {name: b, x: [1, 0]}\n"
CHAIN = "generators:\n  - {type: chain, name: r, n: 3, start: [0, 1], end: [1, 1]}\n"

#: (scene text, a part of the message expected)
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
