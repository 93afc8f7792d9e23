"""Every mistake of a scene in one round (``pbmsim validate``): the format's own checks stop a
scene from being built, so the whole-scene checks (vector lengths against ``dim``, names that
exist, wall normals …) would only be seen once those are fixed. Here the list entries the format
refuses (a particle, a force, a wall, an event) are set aside, the rest is checked and built,
and what that finds is added, at the file's own positions. A message about a name of an entry
set aside is left out: it would only repeat the first mistake."""

from __future__ import annotations

from pathlib import Path

from pydantic import ValidationError

from pbmsim.errors import Problem, SceneError
from pbmsim.limits import Limits
from pbmsim.model.build import build
from pbmsim.scene.document import LoadedDocument
from pbmsim.scene.scene_file import Scene, parse_scene
from pbmsim.scene.source_text import decode_scene_text, read_scene_bytes
from pbmsim.scene.spec import SceneSpec
from pbmsim.scene.yaml_data import load_text

#: The scene's lists whose entries stand alone enough to be set aside.
LISTS = ("particles", "generators", "forces", "walls", "events")


def every_problem(path: Path, limits: Limits) -> list[Problem]:
    """The problems of the scene file at ``path``, the format's and the whole scene's at once."""
    try:
        source = read_scene_bytes(path, limits=limits)
    except SceneError as error:
        return list(error.problems)
    try:
        scene = parse_scene(source, str(path), path=path, limits=limits)
    except SceneError as error:
        return _ordered(list(error.problems) + _beyond_the_format(source, path, limits))
    try:
        build(scene)
    except SceneError as error:
        return list(error.problems)
    return []


def _beyond_the_format(source: bytes, path: Path, limits: Limits) -> list[Problem]:
    """What the whole-scene checks find in the scene without the entries the format refuses."""
    try:
        document = load_text(decode_scene_text(source, str(path)), str(path), limits=limits)
        SceneSpec.model_validate(document.data)
        return []  # valid as a whole: the format's problem was elsewhere (a limit)
    except ValidationError as exc:
        refused = {(loc[0], loc[1]) for loc in (e["loc"] for e in exc.errors())
                   if len(loc) > 1 and loc[0] in LISTS and isinstance(loc[1], int)}
    except SceneError:
        return []
    if not refused or not isinstance(document.data, dict):
        return []
    kept = _without(document, refused)
    try:
        spec = SceneSpec.model_validate(kept.data)
        build(Scene(path=path, source=source, document=kept, spec=spec, limits=limits))
    except (ValidationError, SceneError) as error:
        found = list(error.problems) if isinstance(error, SceneError) else []
        names = {f"'{entry['name']}'" for key, i in refused for entry in [document.data[key][i]]
                 if isinstance(entry, dict) and isinstance(entry.get("name"), str)}
        if any(key in ("particles", "generators") for key, _ in refused):
            names.add("the scene has no particles")  # it has, but they are refused
        return [p for p in found if not any(name in p.message for name in names)]
    return []


def _without(document: LoadedDocument, refused: set[tuple[str, int]]) -> LoadedDocument:
    """``document`` without the list entries ``refused``, every other path keeping its position."""
    data = dict(document.data)
    for key in {k for k, _ in refused}:
        data[key] = [entry for i, entry in enumerate(data[key]) if (key, i) not in refused]

    def moved(p: tuple) -> tuple | None:
        if len(p) < 2 or p[0] not in LISTS or not isinstance(p[1], int):
            return p
        if (p[0], p[1]) in refused:
            return None
        return (p[0], p[1] - sum(1 for k, i in refused if k == p[0] and i < p[1]), *p[2:])

    tables = []
    for table in (document.values, document.keys, document.quoted):
        tables.append({new: value for old, value in table.items() if (new := moved(old)) is not None})
    return LoadedDocument(file=document.file, data=data, text=document.text, values=tables[0], keys=tables[1],
                          quoted=tables[2])


def _ordered(problems: list[Problem]) -> list[Problem]:
    """Each problem once, in the order of the file."""
    unique = list(dict.fromkeys(problems))
    return sorted(unique, key=lambda p: (p.position.file, p.position.line, p.position.col))
