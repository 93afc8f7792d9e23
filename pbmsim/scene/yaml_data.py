"""Read a YAML scene into plain Python data, keeping the position of every node.

Why not ``yaml.safe_load``: it forgets where things were, silently keeps the last of two duplicate
keys, and follows YAML 1.1 rules in which ``no``/``on``/``off`` are booleans and ``1e3`` is a string.
Here the document is composed with PyYAML's safe composer (``pbmsim.scene.yaml_compose``: no
Python tags can be constructed) and turned into data by our own small walk that

* resolves scalars by the YAML 1.2 core schema (``pbmsim.scene.yaml_scalars``); anything else is
  a string;
* refuses explicit tags other than the core ones (``!!python/object`` …), duplicate keys and
  non-scalar keys, with the position of the offender;
* bounds the input (``pbmsim.limits``): nesting and the number of nodes, counted as they are
  composed and again after alias expansion (a "billion laughs" file is refused instead of
  exhausting memory).
"""

from __future__ import annotations

import re
from typing import Any

import yaml

from pbmsim.errors import Position, Problem, SceneError, shown
from pbmsim.limits import Limits, capped, current, how_to_raise
from pbmsim.scene.document import EditorLines, LoadedDocument, Path_
from pbmsim.scene.yaml_compose import compose_scene
from pbmsim.scene.yaml_scalars import scalar_value, tag_problem

_SURROGATE = re.compile("[\ud800-\udfff]")


class _Walker:
    def __init__(self, doc: LoadedDocument, lines: EditorLines, limits: Limits):
        self.doc = doc
        self.lines = lines
        self.limits = limits
        self.count = 0
        self.aliased = 0
        self.seen: set[int] = set()
        self.inside: set[int] = set()  # the collections being walked, from the root down
        self.problems: list[Problem] = []

    def walk(self, node: yaml.Node, path: Path_, *, via_alias: bool = False) -> Any:
        # Nodes as the composer counts them, a mapping's keys included, but now with what aliases
        # expand to: only an alias can make this count pass the limit.
        size = 1 + len(node.value) if isinstance(node, yaml.MappingNode) else 1
        self.count += size
        via_alias = via_alias or id(node) in self.seen
        self.seen.add(id(node))
        self.aliased += size if via_alias else 0
        limits = self.limits
        if self.count > limits.yaml_nodes or self.aliased > limits.yaml_aliases:
            name = "yaml_nodes" if self.count > limits.yaml_nodes else "yaml_aliases"
            raise SceneError.at(
                self.lines(node.start_mark),
                f"the document expands to more than {getattr(limits, name):,} nodes through aliases; "
                f"write the values out, use generators (chain, grid) instead of "
                f"long lists, or {how_to_raise(name)}",
            )
        here = self.lines(node.start_mark)
        depth = self.limits.yaml_depth
        if len(path) >= depth:  # deeper than the text itself, through aliases of nested anchors
            raise SceneError.at(here, f"the data is nested more than {depth} levels deep through aliases; flatten it, "
                                      f"or {how_to_raise('yaml_depth')}")
        self.doc.values[path] = here
        wrong_tag = tag_problem(node)
        if wrong_tag:
            self.problems.append(Problem(here, wrong_tag))
            return None
        if isinstance(node, yaml.ScalarNode):
            if node.style in ("'", '"'):
                self.doc.quoted[path] = 1
            if node.style == '"' and _SURROGATE.search(node.value):  # an escape such as "\udfff"
                self.problems.append(Problem(here, (
                    "the text holds a lone surrogate (an escape \\ud800 … \\udfff), which is not a character; "
                    "remove it or escape the whole character, e.g. \\U0001F600")))
                return None
            try:
                return scalar_value(node)
            except ValueError as exc:
                self.problems.append(Problem(here, str(exc)))
                return None
        if id(node) in self.inside:
            raise SceneError.at(
                here, "this anchored value contains an alias of itself (a recursive structure); remove the alias"
            )
        self.inside.add(id(node))
        try:
            return self._collection(node, path, via_alias)
        finally:
            self.inside.discard(id(node))

    def _collection(self, node: yaml.Node, path: Path_, via_alias: bool) -> Any:
        if isinstance(node, yaml.SequenceNode):
            return [self.walk(item, path + (i,), via_alias=via_alias) for i, item in enumerate(node.value)]
        result: dict[str, Any] = {}
        for key_node, value_node in node.value:
            key_pos = self.lines(key_node.start_mark)
            if not isinstance(key_node, yaml.ScalarNode):
                self.problems.append(Problem(key_pos, "a mapping key must be a plain name"))
                continue
            wrong_tag = tag_problem(key_node)
            if wrong_tag:
                self.problems.append(Problem(key_pos, wrong_tag))
                continue
            # Keys are names, never numbers or booleans: keep their text (YAML 1.1 reads `on:` as True).
            key = key_node.value
            if key == "<<":
                self.problems.append(Problem(key_pos, "merge keys '<<' are not supported; write the fields out"))
                continue
            if key in result:
                first = self.doc.keys[path + (key,)]
                self.problems.append(
                    Problem(key_pos, f"duplicate key '{shown(key, 64)}' (first given at line {first.line}); keep one")
                )
                continue
            self.doc.keys[path + (key,)] = key_pos
            result[key] = self.walk(value_node, path + (key,), via_alias=via_alias)
        return result


def load_text(text: str, file: str, *, limits: Limits | None = None) -> LoadedDocument:
    """Compose ``text`` (YAML) into data with positions; raise SceneError listing every problem.
    ``limits`` bound nodes and nesting (``pbmsim.limits.current()`` when not given)."""
    limits = current() if limits is None else limits
    doc = LoadedDocument(file=file, data=None, text=text)
    lines = EditorLines(file, text)
    node = compose_scene(text, file, lines, limits)
    walker = _Walker(doc, lines, limits)
    try:
        doc.data = walker.walk(node, ())
    except RecursionError:
        raise SceneError.at(Position(file, 1, 1), "the YAML is nested too deeply; flatten it") from None
    if walker.problems:
        raise SceneError(capped(walker.problems, limits.problems))
    return doc
