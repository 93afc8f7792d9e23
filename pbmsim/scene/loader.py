"""Read a YAML scene into plain Python data, keeping the position of every node.

Why not ``yaml.safe_load``: it forgets where things were, silently keeps the last of two duplicate
keys, and follows YAML 1.1 rules in which ``no``/``on``/``off`` are booleans and ``1e3`` is a string.
Here the document is composed with PyYAML's safe composer (no Python tags can be constructed) and
turned into data by our own small walk that

* resolves scalars by the YAML 1.2 core schema (``true``/``false``, ``null``/``~``, ints, floats
  including ``1e3``, ``.inf``, ``.nan``); anything else is a string;
* refuses explicit tags other than the core ones (``!!python/object`` …), duplicate keys and
  non-scalar keys, with the position of the offender;
* bounds the input: file size, and the number of nodes after alias expansion (a "billion laughs"
  file is refused instead of exhausting memory).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from pbmsim.errors import Position, Problem, SceneError

MAX_FILE_BYTES = 16 * 1024 * 1024
MAX_NODES = 1_000_000
#: Nodes reached again through aliases: a few shared anchors are fine, a "billion laughs" is not.
MAX_ALIAS_NODES = 100_000

Path_ = tuple  # a path into the data: keys (str) and list indices (int)

_CORE = "tag:yaml.org,2002:"
_ALLOWED_TAGS = {_CORE + t for t in ("str", "int", "float", "bool", "null", "seq", "map")} | {
    "tag:pbmsim,2026:plain"
}

_NULL = re.compile(r"^(?:~|null|Null|NULL|)$")
_BOOL = {"true": True, "True": True, "TRUE": True, "false": False, "False": False, "FALSE": False}
_INT = re.compile(r"^[-+]?[0-9]+$|^0o[0-7]+$|^0x[0-9a-fA-F]+$")
_FLOAT = re.compile(r"^[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?$")
_INF = re.compile(r"^[-+]?\.(?:inf|Inf|INF)$")
_NAN = re.compile(r"^\.(?:nan|NaN|NAN)$")


@dataclass
class LoadedDocument:
    """The data of a scene file and where each piece of it stands.

    ``values[path]`` is the position of the value at ``path``; ``keys[path]`` the position of the
    mapping key that introduces it (for "unknown field" messages); ``quoted[path]`` is the column
    offset of a string's first character relative to its node (1 for quoted scalars), so errors
    inside expressions can point into the string.
    """

    file: str
    data: Any
    text: str
    values: dict[Path_, Position] = field(default_factory=dict)
    keys: dict[Path_, Position] = field(default_factory=dict)
    quoted: dict[Path_, int] = field(default_factory=dict)

    def position(self, path: Path_, *, key: bool = False) -> Position:
        """The position of ``path`` or, if that exact node is absent, of its nearest ancestor."""
        path = tuple(path)
        while True:
            table = self.keys if key and path in self.keys else self.values
            if path in table:
                return table[path]
            if not path:
                return Position(self.file, 1, 1)
            path = path[:-1]


def _position(file: str, mark: yaml.Mark) -> Position:
    return Position(file, mark.line + 1, mark.column + 1)


class _ComposeOnly(yaml.SafeLoader):
    """PyYAML's safe composer with the YAML 1.1 implicit resolvers removed: every plain scalar
    arrives tagged ``str`` and is resolved by the 1.2 core rules in ``_scalar``."""


_PLAIN = "tag:pbmsim,2026:plain"
# Every plain scalar gets a private tag (so an explicit `!!str 123` stays distinguishable).
_ComposeOnly.yaml_implicit_resolvers = {}
_ComposeOnly.add_implicit_resolver(_PLAIN, re.compile(r".*", re.DOTALL), None)


def _scalar(node: yaml.ScalarNode) -> Any:
    """A scalar by the YAML 1.2 core schema; raises ValueError when an explicit tag does not fit."""
    text = node.value
    if node.tag == _CORE + "str" or (node.style in ("'", '"', "|", ">") and node.tag == _PLAIN):
        return text
    if node.tag != _PLAIN:
        value = _scalar_plain(text)
        wanted = {_CORE + "int": int, _CORE + "float": (int, float), _CORE + "bool": bool, _CORE + "null": type(None)}[node.tag]
        if not isinstance(value, wanted) or (wanted is int and isinstance(value, bool)):
            raise ValueError(f"'{text}' is not a valid {node.tag.replace(_CORE, '!!')}")
        return float(value) if node.tag == _CORE + "float" else value
    return _scalar_plain(text)


def _scalar_plain(text: str) -> Any:
    if _NULL.match(text):
        return None
    if text in _BOOL:
        return _BOOL[text]
    if _INT.match(text):
        return int(text, 0) if text.startswith(("0o", "0x")) else int(text)
    if _FLOAT.match(text):
        return float(text)
    if _INF.match(text):
        return -math.inf if text.startswith("-") else math.inf
    if _NAN.match(text):
        return math.nan
    return text


class _Walker:
    def __init__(self, doc: LoadedDocument):
        self.doc = doc
        self.count = 0
        self.aliased = 0
        self.seen: set[int] = set()
        self.problems: list[Problem] = []

    def walk(self, node: yaml.Node, path: Path_, *, via_alias: bool = False) -> Any:
        self.count += 1
        via_alias = via_alias or id(node) in self.seen
        self.seen.add(id(node))
        self.aliased += via_alias
        if self.count > MAX_NODES or self.aliased > MAX_ALIAS_NODES:
            limit = f"{MAX_NODES:,} nodes" if self.count > MAX_NODES else f"{MAX_ALIAS_NODES:,} nodes through aliases"
            raise SceneError.at(
                _position(self.doc.file, node.start_mark),
                f"the document expands to more than {limit}; a scene this large is refused "
                "— use generators (chain, grid) instead of long lists",
            )
        here = _position(self.doc.file, node.start_mark)
        self.doc.values[path] = here
        if node.tag not in _ALLOWED_TAGS:
            self.problems.append(Problem(here, f"the YAML tag '{node.tag.replace(_CORE, '!!')}' is not allowed (scenes are plain data); remove it"))
            return None
        if isinstance(node, yaml.ScalarNode):
            if node.style in ("'", '"'):
                self.doc.quoted[path] = 1
            try:
                return _scalar(node)
            except ValueError as exc:
                self.problems.append(Problem(here, f"{exc}; remove the tag or fix the value"))
                return None
        if isinstance(node, yaml.SequenceNode):
            return [self.walk(item, path + (i,), via_alias=via_alias) for i, item in enumerate(node.value)]
        result: dict[str, Any] = {}
        for key_node, value_node in node.value:
            key_pos = _position(self.doc.file, key_node.start_mark)
            if not isinstance(key_node, yaml.ScalarNode):
                self.problems.append(Problem(key_pos, "a mapping key must be a plain name"))
                continue
            # Keys are names, never numbers or booleans: keep their text (YAML 1.1 reads `on:` as True).
            key = key_node.value
            if key == "<<":
                self.problems.append(Problem(key_pos, "merge keys '<<' are not supported; write the fields out"))
                continue
            if key in result:
                first = self.doc.keys[path + (key,)]
                self.problems.append(
                    Problem(key_pos, f"duplicate key '{key}' (first given at line {first.line}); keep one")
                )
                continue
            self.doc.keys[path + (key,)] = key_pos
            result[key] = self.walk(value_node, path + (key,), via_alias=via_alias)
        return result


def load_text(text: str, file: str) -> LoadedDocument:
    """Compose ``text`` (YAML) into data with positions; raise SceneError listing every problem."""
    doc = LoadedDocument(file=file, data=None, text=text)
    try:
        node = yaml.compose(text, Loader=_ComposeOnly)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = _position(file, mark) if mark else Position(file, 1, 1)
        what = (exc.problem or exc.context or "invalid YAML").strip()
        if exc.context and exc.context_mark and exc.context_mark is not mark:
            what += f" ({exc.context} at line {exc.context_mark.line + 1}, column {exc.context_mark.column + 1})"
        if "got '['" in what or "got ']'" in what:
            what += " (inside [ ], a selector such as rope[0] must be quoted: ['rope[0]', 'rope[-1]'], or write a block list)"
        raise SceneError.at(where, f"YAML syntax error: {what}; fix the YAML at this place") from None
    except yaml.YAMLError as exc:  # e.g. a second document or a reader error on odd characters
        raise SceneError.at(Position(file, 1, 1), f"YAML error: {exc}".replace("\n", " ")) from None
    except RecursionError:
        raise SceneError.at(Position(file, 1, 1), "the YAML is nested too deeply; flatten it") from None
    if node is None:
        raise SceneError.at(Position(file, 1, 1), "the scene file is empty; see the scene format reference for a minimal scene")
    walker = _Walker(doc)
    try:
        doc.data = walker.walk(node, ())
    except RecursionError:
        raise SceneError.at(Position(file, 1, 1), "the YAML is nested too deeply; flatten it") from None
    if walker.problems:
        raise SceneError(walker.problems)
    return doc


def read_scene_bytes(path: Path, *, max_bytes: int = MAX_FILE_BYTES) -> bytes:
    """Read a scene file's bytes, refusing directories, FIFOs, devices and oversized files."""
    where = Position(str(path))
    try:
        stat = path.stat()
    except FileNotFoundError:
        raise SceneError.at(where, "no such file; check the path") from None
    except OSError as exc:
        raise SceneError.at(where, f"cannot read the file ({exc.strerror}); check the path") from None
    import stat as stat_mod

    if stat_mod.S_ISDIR(stat.st_mode):
        raise SceneError.at(where, "this is a directory, not a scene file; give a .yaml file")
    if not stat_mod.S_ISREG(stat.st_mode):
        raise SceneError.at(where, "this is not a regular file (a FIFO or device?); give a .yaml file")
    if stat.st_size > max_bytes:
        raise SceneError.at(
            where, f"the file is {stat.st_size:,} bytes; scenes are limited to {max_bytes:,} bytes"
        )
    try:
        with path.open("rb") as stream:
            data = stream.read(max_bytes + 1)
    except OSError as exc:
        raise SceneError.at(where, f"cannot read the file ({exc.strerror}); check its permissions") from None
    if len(data) > max_bytes:
        raise SceneError.at(where, f"the file is larger than the limit of {max_bytes:,} bytes")
    return data


def decode_scene_text(data: bytes, file: str) -> str:
    """Decode UTF-8 scene bytes, pointing at the first undecodable byte."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        before = data[: exc.start]
        line = before.count(b"\n") + 1
        col = exc.start - (before.rfind(b"\n") + 1) + 1
        raise SceneError.at(
            Position(file, line, col), "the file is not UTF-8 text; save it as UTF-8"
        ) from None
    if "\x00" in text:
        index = text.index("\x00")
        line = text.count("\n", 0, index) + 1
        col = index - (text.rfind("\n", 0, index) + 1) + 1
        raise SceneError.at(Position(file, line, col), "the file contains a NUL byte; it is not a text file")
    return text.removeprefix("\ufeff")
