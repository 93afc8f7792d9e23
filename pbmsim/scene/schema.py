"""The scene format's JSON Schema (draft-07), generated from the pydantic models.

pydantic writes 2020-12 style ``$defs``; draft-07 tools (and the YAML language server) expect
``definitions``, so references are moved there. ``schemas/scene.schema.json`` is this output, and
so is the copy installed with the package (``installed_path``), which editors can point at
outside a checkout."""

from __future__ import annotations

import json
from pathlib import Path

from pbmsim.scene.spec import SceneSpec

SCHEMA_ID = "urn:pbmsim:schema:scene:1"
DRAFT_07 = "http://json-schema.org/draft-07/schema#"


def _to_draft07(node):
    if isinstance(node, dict):
        out = {}
        for key, value in node.items():
            if key == "$ref" and isinstance(value, str):
                value = value.replace("#/$defs/", "#/definitions/")
            if key == "discriminator":
                continue  # an OpenAPI keyword, not JSON Schema; the `const` tags carry the same
            out["definitions" if key == "$defs" else key] = _to_draft07(value)
        return out
    if isinstance(node, list):
        return [_to_draft07(item) for item in node]
    return node


def scene_schema() -> dict:
    schema = _to_draft07(SceneSpec.model_json_schema(mode="validation"))
    return {"$schema": DRAFT_07, "$id": SCHEMA_ID, **schema}


def schema_text() -> str:
    return json.dumps(scene_schema(), indent=2, ensure_ascii=False) + "\n"


def installed_path() -> Path:
    """The scene schema installed with pbmsim (``pbmsim/scene/scene.schema.json``)."""
    return Path(__file__).resolve().with_name("scene.schema.json")


def modeline() -> str:
    """The first line that lets the YAML language server check a scene against the schema."""
    return f"# yaml-language-server: $schema={installed_path().as_uri()}\n"
