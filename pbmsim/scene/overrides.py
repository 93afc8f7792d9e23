"""Scene overrides, ``KEY=VALUE`` (``pbmsim sweep --set``), applied to a scene's data before it
is validated, so that every mistake is reported where it was made: in the file, or at the
option (``--set forces.tie.ks=-1: 'ks' must be >= 0``).

A KEY is a dotted path into the scene as written:

* mapping keys by name: ``solver.dt``, ``output.interval``, ``duration``; the last key may be one
  the file does not give (``solver.rtol``), the others must be there;
* list entries by index (``forces.0.ks`` or ``forces[0].ks``, ``particles.-1.mass``), by their ``name``
  (``forces.tie.ks``, ``walls.floor.restitution``, ``generators.cloth.nx``) or by their
  ``type`` / ``kind`` when exactly one entry has it (``forces.gravity.g``, ``forces.spring.ks``).

A VALUE is YAML read as scene files are (YAML 1.2: ``1e-3`` is a number, ``[0, 1]`` a list,
``'rope[0]'`` a string).

The overridden scene is written out again as YAML (``scene_yaml``): that text is what a run
attaches to its log, so ``pbmsim replay --verify`` re-runs exactly the overridden scene.
"""

from __future__ import annotations

import copy
import re
from dataclasses import dataclass
from typing import Any

import yaml

from pbmsim.errors import CommandError, Position, Problem, SceneError, shown
from pbmsim.scene.document import LoadedDocument
from pbmsim.scene.yaml_data import load_text

#: The keys that identify a list entry, in the order they are tried.
_ENTRY_KEYS = ("name", "type", "kind")


@dataclass(frozen=True)
class Override:
    """One value for one path: ``key`` and ``text`` as written, ``path`` resolved (list indices
    as numbers), ``value`` the YAML value."""

    key: str
    path: tuple
    text: str
    value: Any
    #: How the user gave it, for messages: ``--set`` on the command line, ``set=`` in Python.
    option: str = "--set"

    @property
    def label(self) -> str:
        return f"{self.option} {self.key}={self.text}"


def split_set(option: str) -> tuple[str, list[str]]:
    """``KEY=V1,V2,...`` → (KEY, [V1, V2, ...]); commas inside brackets, braces or quotes do not
    split (``particles.0.x=[0, 1],[0, 2]`` gives two lists)."""
    key, sep, values = option.partition("=")
    key = key.strip()
    if not sep or not key:
        raise CommandError.at(Position(f"--set {shown(option, 60)}"), "give KEY=VALUE or KEY=V1,V2,..., e.g. --set solver.dt=0.01,0.005")
    parts, depth, quote, start = [], 0, "", 0
    for i, c in enumerate(values):
        if quote:
            quote = "" if c == quote else quote
        elif c in "'\"":
            quote = c
        elif c in "[{":
            depth += 1
        elif c in "]}":
            depth -= 1
        elif c == "," and depth == 0:
            parts.append(values[start:i])
            start = i + 1
    parts.append(values[start:])
    parts = [p.strip() for p in parts]
    if any(not p for p in parts):
        raise CommandError.at(Position(f"--set {shown(option, 60)}"), "a value is empty; give KEY=V1,V2,... without empty values")
    return key, parts


def resolve(data: Any, key: str, option: str = "--set") -> tuple:
    """The path of ``key`` in the scene data (list entries as indices); CommandError naming the
    key and what is there instead."""
    segments = re.sub(r"\[([^\]]*)\]", r".\1", key).split(".")  # forces[1].ks is forces.1.ks
    where = Position(f"{option} {shown(key, 80)}")
    path: list = []
    node = data
    for depth, segment in enumerate(segments):
        last = depth == len(segments) - 1
        here = ".".join(str(p) for p in path) or "the scene"
        if isinstance(node, dict):
            if segment not in node:
                if last:
                    path.append(segment)  # a key the file does not give: validation judges it
                    return tuple(path)
                from pbmsim.errors import did_you_mean

                raise CommandError.at(where, f"{here} has no '{shown(segment)}'{did_you_mean(segment, list(node))}; "
                                             f"it has: {', '.join(map(str, node))}")
            path.append(segment)
            node = node[segment]
        elif isinstance(node, list):
            index = _entry(node, segment, here, where)
            path.append(index)
            node = node[index]
        else:
            raise CommandError.at(where, f"{here} is a single value ({shown(node)}), so it has no '{shown(segment)}'; "
                                         f"set {here} itself")
    return tuple(path)


def _entry(entries: list, segment: str, here: str, where: Position) -> int:
    """The index of the list entry that ``segment`` names: a number, a name, a unique type."""
    try:
        index = int(segment)
    except ValueError:
        index = None
    if index is not None:
        if not -len(entries) <= index < len(entries):
            raise CommandError.at(where, f"{here} has {len(entries)} entries, so no entry {index}; give 0 to {len(entries) - 1}")
        return index % len(entries)
    for field in _ENTRY_KEYS:
        found = [i for i, e in enumerate(entries) if isinstance(e, dict) and e.get(field) == segment]
        if len(found) == 1:
            return found[0]
        if len(found) > 1:
            raise CommandError.at(where, f"{len(found)} entries of {here} have {field} '{shown(segment)}' ({', '.join(map(str, found))}); "
                                         f"pick one by index, e.g. {here}.{found[0]}, or give them names")
    labels = [f"{i} ({_describe(e)})" for i, e in enumerate(entries)]
    raise CommandError.at(where, f"{here} has no entry named or of type '{shown(segment)}'; "
                                 f"its entries: {', '.join(labels) or 'none'}")


def _describe(entry) -> str:
    if not isinstance(entry, dict):
        return shown(entry, 20)
    return " ".join(f"{k} {shown(entry[k], 20)}" for k in _ENTRY_KEYS if k in entry) or "unnamed"


def parse_value(key: str, text: str) -> Any:
    """The YAML value of ``text``, read like a scene file; SceneError at the option if bad."""
    try:
        return load_text(text, f"--set {key}={text}").data
    except SceneError as error:
        problems = [Problem(Position(f"--set {key}={text}"), p.message) for p in error.problems]
        raise SceneError(problems) from None


def apply(document: LoadedDocument, overrides: list[Override]) -> LoadedDocument:
    """A copy of ``document`` with the overrides' values at their paths; positions inside them
    are the option's, so validation reports them there."""
    data = copy.deepcopy(document.data)
    values, keys, quoted = dict(document.values), dict(document.keys), dict(document.quoted)
    for override in overrides:
        parent = data
        for segment in override.path[:-1]:
            parent = parent[segment]
        parent[override.path[-1]] = copy.deepcopy(override.value)
        n = len(override.path)
        for table in (values, keys, quoted):
            for path in [p for p in table if p[:n] == override.path]:
                del table[path]
        values[override.path] = keys[override.path] = Position(override.label)
    return LoadedDocument(file=document.file, data=data, text=document.text, values=values, keys=keys, quoted=quoted)


class _Dumper(yaml.SafeDumper):
    """Block-style YAML whose strings read back as strings under pbmsim's YAML 1.2 rules."""


def _represent_str(dumper: yaml.SafeDumper, value: str):
    try:
        plain = load_text(value, "value").data == value
    except SceneError:
        plain = False
    return dumper.represent_scalar("tag:yaml.org,2002:str", value, style=None if plain else "'")


def _represent_list(dumper: yaml.SafeDumper, value: list):
    flat = all(not isinstance(item, (list, dict)) for item in value)  # [0, 1] on one line
    return dumper.represent_sequence("tag:yaml.org,2002:seq", value, flow_style=flat)


_Dumper.add_representer(str, _represent_str)
_Dumper.add_representer(list, _represent_list)


def scene_yaml(data: Any, *, header: str) -> str:
    """The scene data as YAML text after a comment ``header``."""
    comment = "".join(f"# {line}\n" for line in header.splitlines())
    return comment + yaml.dump(data, Dumper=_Dumper, sort_keys=False, allow_unicode=True, width=100)


def validated(base, document: LoadedDocument, source: bytes, limits):
    """The overridden scene ``document`` of the scene ``base``, as a ``Scene`` whose bytes are
    ``source`` (the YAML a log will carry), validated with the positions of ``document`` (the
    file's, and the overrides' for the values they set)."""
    from pydantic import ValidationError

    from pbmsim.scene.messages import problems_from_validation
    from pbmsim.scene.scene_file import Scene, parse_scene
    from pbmsim.scene.spec import SceneSpec

    try:
        spec = SceneSpec.model_validate(document.data)
    except ValidationError as exc:
        raise SceneError(problems_from_validation(exc, document, SceneSpec)) from None
    # The YAML the log will carry must read back as the same scene, or --verify would differ.
    again = parse_scene(source, base.path.name, limits=limits)
    if again.spec.model_dump_json() != spec.model_dump_json():
        raise RuntimeError(f"the overridden scene does not read back as written:\n{source.decode()}")
    return Scene(path=base.path, source=source, document=document, spec=spec, limits=limits)


def with_values(base, values: dict[str, Any], *, by: str):
    """``base`` (a ``Scene``) with ``values`` (KEY → a Python value, KEY as for ``--set``) set,
    as a new Scene whose bytes say what was set (a header comment naming ``by`` and the keys):
    a run of it logs the scene it ran."""
    if not isinstance(values, dict):
        raise TypeError(f"set= takes a dict of KEY: value, got {type(values).__name__}")
    plain = {key: value.tolist() if hasattr(value, "tolist") else value for key, value in values.items()}  # numpy
    chosen = [Override(key, resolve(base.document.data, key, "set="), repr(value), value, "set=")
              for key, value in plain.items()]
    document = apply(base.document, chosen)
    changes = ", ".join(f"{o.key}={o.text}" for o in chosen)
    body = scene_yaml(document.data, header=f"{by} of {base.path.name}: {changes}")
    return validated(base, document, body.encode("utf-8"), base.limits)
