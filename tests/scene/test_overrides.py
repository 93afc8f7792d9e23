"""Scene overrides (`--set KEY=V1,V2`): keys resolve to paths by name, index or type, values are
YAML read as scene files are, mistakes point at the option, and the overridden scene written back
as YAML reads as the same scene."""

from __future__ import annotations

import pytest

import pbmsim
from helpers import SWING
from pbmsim.errors import CommandError, SceneError
from pbmsim.scene import overrides as O
from pbmsim.scene.yaml_data import load_text

DATA = load_text(SWING.replace("  - {type: gravity}\n", "  - {type: gravity}\n  - {type: drag, k: 0.1, name: air}\n"), "s.yaml").data


@pytest.mark.parametrize(
    ("key", "path"),
    [
        ("solver.dt", ("solver", "dt")),
        ("forces.2.ks", ("forces", 2, "ks")),
        ("forces.-1.kd", ("forces", 2, "kd")),
        ("forces.spring.ks", ("forces", 2, "ks")),
        ("forces.air.k", ("forces", 1, "k")),
        ("particles.bob.mass", ("particles", 1, "mass")),
        ("solver.rtol", ("solver", "rtol")),
    ],
)
def test_keys_name_mapping_fields_and_list_entries_by_index_name_or_type(key, path):
    assert O.resolve(DATA, key) == path


@pytest.mark.parametrize(
    ("key", "message"),
    [
        ("solvr.dt", "--set solvr.dt: the scene has no 'solvr' (did you mean 'solver'?); it has: version, name, dim, "
                     "duration, solver, output, particles, forces"),
        ("forces.7.ks", "--set forces.7.ks: forces has 3 entries, so no entry 7; give 0 to 2"),
        ("forces.wind.k", "--set forces.wind.k: forces has no entry named or of type 'wind'; its entries: 0 (type gravity), "
                          "1 (name air type drag), 2 (type spring)"),
        ("dim.x", "--set dim.x: dim is a single value (2), so it has no 'x'; set dim itself"),
    ],
)
def test_a_key_that_names_nothing_says_what_is_there(key, message):
    with pytest.raises(CommandError) as caught:
        O.resolve(DATA, key)
    assert str(caught.value) == message


def test_a_type_that_several_entries_share_must_be_picked_by_index():
    data = {"forces": [{"type": "spring", "ks": 1}, {"type": "spring", "ks": 2}]}
    with pytest.raises(CommandError, match=r"2 entries of forces have type 'spring' \(0, 1\); pick one by index, e.g. forces.0"):
        O.resolve(data, "forces.spring.ks")


def test_values_split_at_top_level_commas_only():
    assert O.split_set("particles.0.x=[0, 1],[0, 2]") == ("particles.0.x", ["[0, 1]", "[0, 2]"])
    assert O.split_set("forces.0.fx='a,b', c") == ("forces.0.fx", ["'a,b'", "c"])
    with pytest.raises(CommandError, match="a value is empty"):
        O.split_set("solver.dt=0.1,,0.2")


def test_values_are_yaml_1_2_as_in_scene_files():
    assert O.parse_value("k", "1e3") == 1000.0
    assert O.parse_value("k", "[0, 1]") == [0, 1]
    assert O.parse_value("k", "no") == "no"
    with pytest.raises(SceneError, match=r"^--set k=\[0: YAML syntax error"):
        O.parse_value("k", "[0")


def test_an_overridden_scene_written_as_yaml_reads_back_as_the_same_scene():
    tricky = ["1e3", "yes", "null", "0o17", "-k*y", "rope[0]", "a: b", "", " padded "]
    data = {**DATA, "description": "\n".join(tricky), "name": "1e3"}
    text = O.scene_yaml(data, header="a header\nof two lines")
    assert text.startswith("# a header\n# of two lines\n")
    assert load_text(text, "back.yaml").data == data
    assert "x: [1, 0]" in text  # short lists stay on one line


def test_validation_reports_an_overridden_value_at_the_option():
    scene = pbmsim.loads(SWING, file="s.yaml")
    override = O.Override("solver.dt", ("solver", "dt"), "-1", -1)
    document = O.apply(scene.document, [override])
    assert document.data["solver"]["dt"] == -1 and scene.document.data["solver"]["dt"] == 0.001
    assert str(document.position(("solver", "dt"))) == "--set solver.dt=-1"
    assert str(document.position(("duration",))) == "s.yaml:4:11"
