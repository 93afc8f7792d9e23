"""Fuzzing the scene pipeline with hostile and broken input (issue 8).

Every malformed scene must give clear messages at file:line:col — a ``SceneError`` whose every
problem has a position with line >= 1 — never a traceback, quickly and in bounded memory; a
mutant that still builds must run a very short simulation to success or ``SimulationFailure``.

The mutants come from the example scenes in ``scenes/*.yaml`` and the small scenes of
``fuzz_scenes.py`` (walls, every kind of event, generators, expression fields, adaptive and
implicit solvers); ``fuzz_mutations.py`` makes them:

* on the data: keys dropped, values replaced by the wrong type (str/int/float/bool/null/list/
  mapping), values swapped between keys, huge/tiny/non-finite numbers (1e308, -1e308, 5e-324,
  .nan, .inf), hostile names (emoji, right-to-left, combining marks, NUL, very long), deep nesting;
  then written back as YAML in block or flow style;
* on the text: duplicated, deleted and moved lines (duplicate keys), YAML tokens spliced in
  (anchors, aliases, tags, merge keys, documents), numbers replaced, truncation at any offset;
* on the bytes: random byte flips (so also invalid UTF-8).

Two hypothesis profiles (defined in ``fuzz_checks.py``), applied to the tests of this module only:

* ``ci`` (the default): about 300 examples in all (43 for each of the 7 property tests),
  derandomized so CI runs are deterministic;
* ``fuzz``: the dedicated run, 2 000 examples per property test (14 000 in all), random each run::

      PBMSIM_FUZZ=1 python -m pytest tests/scene/test_fuzz.py

  (``PBMSIM_FUZZ_EXAMPLES=N`` changes the per-test count.) A failure prints a
  ``@reproduce_failure`` blob; keep every crash found as a case in ``REGRESSIONS``
  (``test_fuzz_regressions.py``).
"""

from __future__ import annotations

import copy

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fuzz_checks import PROFILE, check_scene
from fuzz_mutations import (
    KEYS,
    dump_yaml,
    extreme_numbers,
    flipped_bytes,
    hostile,
    mutated_data,
    mutated_text,
    paths_in,
    set_at,
)
from fuzz_scenes import BASE_DATA, BASES
from pbmsim.scene import yaml_compose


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
    composer = yaml_compose.COMPOSER
    yaml_compose.COMPOSER = yaml_compose.PythonComposer if pure_python else composer
    try:
        check_scene(text)
    finally:
        yaml_compose.COMPOSER = composer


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
    paths = [p for p in paths_in(data) if p[-1] == key] or [(key,)]
    for path in paths:
        set_at(data, path, value)
    check_scene(dump_yaml(data, None, True))


@PROFILE
@given(extreme_numbers())
def test_extreme_numbers_and_other_selectors_are_refused_clearly_or_run(text):
    check_scene(text)
