"""The committed JSON Schema is current, and every example scene is valid and runs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pbmsim.model.build import build
from pbmsim.scene.scene_file import load_scene
from pbmsim.scene.schema import schema_text

ROOT = Path(__file__).resolve().parents[2]
SCENES = sorted((ROOT / "scenes").glob("*.yaml"))
HEADER = "# yaml-language-server: $schema=../schemas/scene.schema.json"


def test_the_committed_schema_is_what_pbmsim_schema_prints_now():
    committed = (ROOT / "schemas" / "scene.schema.json").read_text(encoding="utf-8")
    assert committed == schema_text(), "regenerate it: pbmsim schema -o schemas/scene.schema.json"


def test_the_schema_installed_with_the_package_is_the_same_and_pbmsim_schema_path_names_it():
    from typer.testing import CliRunner

    from pbmsim.cli.app import app
    from pbmsim.scene.schema import installed_path

    assert installed_path().read_text(encoding="utf-8") == schema_text()
    assert installed_path().parent == ROOT / "pbmsim" / "scene"  # inside the package, so it is installed with it
    result = CliRunner().invoke(app, ["schema", "--path"])
    assert (result.exit_code, result.output) == (0, f"{installed_path()}\n")


def test_the_schema_is_draft_07_with_definitions_and_an_id():
    schema = json.loads(schema_text())
    assert schema["$schema"] == "http://json-schema.org/draft-07/schema#"
    assert schema["$id"] and "definitions" in schema and "$defs" not in schema_text()


@pytest.mark.parametrize("scene", SCENES, ids=[s.stem for s in SCENES])
def test_every_example_scene_starts_with_the_schema_header_and_builds(scene: Path):
    assert scene.read_text(encoding="utf-8").splitlines()[0] == HEADER
    built = build(load_scene(scene))
    assert built.system.n_particles > 0


def test_the_examples_cover_two_and_three_dimensions():
    dims = {load_scene(s).spec.dim for s in SCENES}
    assert dims == {2, 3}


def test_the_example_scenes_validate_against_the_json_schema_too():
    import jsonschema
    import yaml

    schema = json.loads(schema_text())
    for scene in SCENES:
        jsonschema.validate(yaml.safe_load(scene.read_text()), schema)
