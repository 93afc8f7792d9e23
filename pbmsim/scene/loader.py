"""Read a YAML scene into plain Python data, keeping the position of every node.

Why not ``yaml.safe_load``: it forgets where things were, silently keeps the last of two duplicate
keys, and follows YAML 1.1 rules in which ``no``/``on``/``off`` are booleans and ``1e3`` is a string.
Here the document is composed with PyYAML's safe composer (no Python tags can be constructed) and
turned into data by our own small walk that

* resolves scalars by the YAML 1.2 core schema (``true``/``false``, ``null``/``~``, ints, floats
  including ``1e3``, ``.inf``, ``.nan``); anything else is a string;
* refuses explicit tags other than the core ones (``!!python/object`` …), duplicate keys and
  non-scalar keys, with the position of the offender;
* bounds the input (``pbmsim.limits``): file size, nesting, and the number of nodes, counted as they
  are composed and again after alias expansion (a "billion laughs" file is refused instead of
  exhausting memory).
"""

from __future__ import annotations

import bisect
import math
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from pbmsim.errors import Position, Problem, SceneError, shown
from pbmsim.limits import Limits, capped, current, how_to_raise

Path_ = tuple  # a path into the data: keys (str) and list indices (int)

_CORE = "tag:yaml.org,2002:"
_ALLOWED_TAGS = {_CORE + t for t in ("str", "int", "float", "bool", "null", "seq", "map")} | {
    "tag:pbmsim,2026:plain"
}

#: The tags each kind of node may carry (`!!seq e` or `!!str [1]` do not fit).
_FITTING_TAGS = {
    yaml.ScalarNode: {_CORE + t for t in ("str", "int", "float", "bool", "null")} | {"tag:pbmsim,2026:plain"},
    yaml.SequenceNode: {_CORE + "seq"},
    yaml.MappingNode: {_CORE + "map"},
}
_KIND_WORDS = {yaml.ScalarNode: "a single value", yaml.SequenceNode: "a list", yaml.MappingNode: "a mapping"}


def _tag_problem(node: yaml.Node) -> str | None:
    """What is wrong with the node's tag, if anything."""
    if node.tag in _FITTING_TAGS[type(node)]:
        return None
    tag = shown(node.tag.replace(_CORE, "!!"), 60)
    if node.tag not in _ALLOWED_TAGS:
        return f"the YAML tag '{tag}' is not allowed (scenes are plain data); remove it"
    return f"the YAML tag '{tag}' does not fit {_KIND_WORDS[type(node)]}; remove the tag"


_SURROGATE = re.compile("[\ud800-\udfff]")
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


_EDITOR_BREAK = re.compile(r"\r\n|\r|\n")
_YAML_ONLY_BREAKS = ("\x85", "\u2028", "\u2029")


def position_at(file: str, text: str, index: int) -> Position:
    """The position of ``text[index]`` as editors show it: lines end at \\n, \\r\\n or \\r."""
    line, start = 1, 0
    for match in _EDITOR_BREAK.finditer(text, 0, index):
        line, start = line + 1, match.end()
    return Position(file, line, index - start + 1)


class _Lines:
    """Positions of YAML marks as editors show them. YAML also ends lines at NEL, LS and PS
    (U+0085, U+2028, U+2029), which editors show as characters: in a text that has any, marks are
    placed again from their character index."""

    def __init__(self, file: str, text: str):
        self.file = file
        self.starts = None
        if any(c in text for c in _YAML_ONLY_BREAKS):
            self.starts = [0] + [m.end() for m in _EDITOR_BREAK.finditer(text)]

    def __call__(self, mark: yaml.Mark) -> Position:
        if self.starts is None:
            return Position(self.file, mark.line + 1, mark.column + 1)
        line = bisect.bisect_right(self.starts, mark.index)
        return Position(self.file, line, mark.index - self.starts[line - 1] + 1)


class _Bounded:
    """Composing with bounds checked as the nodes arrive, at the place they start: nesting (the
    composer recurses once per level, so it is kept well below the interpreter's stack; a scene
    needs about 6 levels) and the number of nodes, keys included (so an oversized document is
    refused before all of it is composed). Composing costs about 4 µs a node, which is what
    ``yaml_nodes`` bounds; the resolver is cut to what the walk needs, for speed."""

    depth = 0
    nodes = 0
    max_depth = 0
    max_nodes = 0

    def compose_node(self, parent, index):
        self.nodes += 1
        if self.depth >= self.max_depth or self.nodes > self.max_nodes:
            raise _TooLarge(self.peek_event().start_mark, deep=self.depth >= self.max_depth)
        self.depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1

    # Every plain scalar gets a private tag (so an explicit `!!str 123` stays distinguishable)
    # and is resolved by the 1.2 core rules in ``_scalar``; there are no path resolvers.
    def resolve(self, kind, value, implicit):
        if kind is yaml.ScalarNode:
            return _PLAIN if implicit[0] else _CORE + "str"
        return _CORE + ("seq" if kind is yaml.SequenceNode else "map")

    def descend_resolver(self, current_node, current_index):
        pass

    def ascend_resolver(self):
        pass


class _TooLarge(Exception):
    def __init__(self, mark: yaml.Mark, *, deep: bool):
        super().__init__("too deep" if deep else "too many nodes")
        self.mark = mark
        self.deep = deep


class _ComposeOnly(_Bounded, yaml.SafeLoader):
    """PyYAML's safe composer with our resolver: no YAML 1.1 implicit types."""


try:  # libyaml's parser, when PyYAML has it, makes the events ~20 times faster
    from yaml.cyaml import CParser as _CParser
except ImportError:  # pragma: no cover - PyYAML built without libyaml
    _CParser = None

if _CParser is not None:

    class _FastComposeOnly(_Bounded, yaml.composer.Composer, yaml.resolver.Resolver, _CParser):
        """The same composer and resolver (in Python) over libyaml's events."""

        def __init__(self, stream):
            _CParser.__init__(self, stream)
            yaml.composer.Composer.__init__(self)
            yaml.resolver.Resolver.__init__(self)


_PLAIN = "tag:pbmsim,2026:plain"
_COMPOSER = _FastComposeOnly if _CParser is not None else _ComposeOnly

#: Characters YAML does not allow anywhere in a stream (the C0 controls but tab and line
#: breaks, DEL, the C1 controls but NEL, surrogates, U+FFFE and U+FFFF).
_NOT_YAML = re.compile("[^\x09\x0A\x0D\x20-\x7E\x85\xA0-\uD7FF\uE000-\uFFFD\U00010000-\U0010FFFF]")


def _scalar(node: yaml.ScalarNode) -> Any:
    """A scalar by the YAML 1.2 core schema; raises ValueError when an explicit tag does not fit."""
    text = node.value
    if node.tag == _CORE + "str" or (node.style in ("'", '"', "|", ">") and node.tag == _PLAIN):
        return text
    if node.tag != _PLAIN:
        value = _scalar_plain(text)
        wanted = {_CORE + "int": int, _CORE + "float": (int, float), _CORE + "bool": bool, _CORE + "null": type(None)}[node.tag]
        if not isinstance(value, wanted) or (wanted is int and isinstance(value, bool)):
            raise ValueError(f"'{shown(text)}' is not a valid {node.tag.replace(_CORE, '!!')}; remove the tag or fix the value")
        return float(value) if node.tag == _CORE + "float" else value
    return _scalar_plain(text)


def _scalar_plain(text: str) -> Any:
    if _NULL.match(text):
        return None
    if text in _BOOL:
        return _BOOL[text]
    if _INT.match(text):
        # Every number of a scene ends up a float64: refuse one beyond its range here, before a
        # decimal literal of thousands of digits even reaches int() (which refuses those itself).
        # Leading zeros do not count (nor reach int(), whose own bound counts them).
        prefixed = text.startswith(("0o", "0x"))
        digits = (text[2:] if prefixed else text.lstrip("+-")).lstrip("0")
        if len(digits) > _MAX_DIGITS:
            raise _OutOfRange(text)
        value = int(digits or "0", {"0o": 8, "0x": 16}.get(text[:2], 10))
        value = -value if text.startswith("-") else value
        if abs(value) > _FLOAT_MAX:
            raise _OutOfRange(text)
        return value
    if _FLOAT.match(text):
        value = float(text)
        if math.isinf(value):
            raise _OutOfRange(text)
        return value
    if _INF.match(text):
        return -math.inf if text.startswith("-") else math.inf
    if _NAN.match(text):
        return math.nan
    return text


_FLOAT_MAX = int(sys.float_info.max)
_MAX_DIGITS = 400  # hexadecimal digits of the largest float64 are 256, decimal ones 309


class _OutOfRange(ValueError):
    def __init__(self, text: str):
        super().__init__(
            f"the number {shown(text)} is out of range: scene numbers are float64 (at most about 1.8e308 "
            "in size); write a smaller number"
        )


class _Walker:
    def __init__(self, doc: LoadedDocument, lines: _Lines, limits: Limits):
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
        wrong_tag = _tag_problem(node)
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
                return _scalar(node)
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
            wrong_tag = _tag_problem(key_node)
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


#: Text up to a syntax error that libyaml found which PyYAML parses again for its wording
#: (PyYAML's parser is ~20 times slower: past this, libyaml's own wording is kept).
_REPARSE_CHARS = 64 * 1024
#: The nesting of [ ] and { } past which the YAML reader stops with its own error.
_FLOW_DEPTH = 1000


def _compose_with(loader_class, text: str, limits: Limits) -> yaml.Node | None:
    loader = loader_class(text)
    loader.max_nodes, loader.max_depth = limits.yaml_nodes, limits.yaml_depth
    try:
        return loader.get_single_node()
    finally:
        loader.dispose()


def _compose(text: str, limits: Limits) -> yaml.Node | None:
    """The document's node tree. A syntax error found by libyaml is found again by PyYAML's own
    parser in the text up to it (when that is short), whose messages are the ones we word."""
    if _COMPOSER is _ComposeOnly:
        return _compose_with(_ComposeOnly, text, limits)
    try:
        return _compose_with(_COMPOSER, text, limits)
    except yaml.MarkedYAMLError as fast:
        mark = fast.problem_mark or fast.context_mark
        cut = len(text)
        if mark is not None:  # the lines up to the error, and a few after it for look-ahead
            cut, line = 0, 0
            while line < mark.line + 20 and cut < len(text) and cut <= _REPARSE_CHARS:
                found = text.find("\n", cut)
                cut = len(text) if found < 0 else found + 1
                line += 1
        if cut > _REPARSE_CHARS:
            raise
        try:
            _compose_with(_ComposeOnly, text[:cut], limits)
        except yaml.MarkedYAMLError as slow:
            raise slow from None
        raise


def load_text(text: str, file: str, *, limits: Limits | None = None) -> LoadedDocument:
    """Compose ``text`` (YAML) into data with positions; raise SceneError listing every problem.
    ``limits`` bound nodes and nesting (``pbmsim.limits.current()`` when not given)."""
    limits = current() if limits is None else limits
    doc = LoadedDocument(file=file, data=None, text=text)
    lines = _Lines(file, text)
    bad = _NOT_YAML.search(text)
    if bad:
        raise SceneError.at(
            position_at(file, text, bad.start()),
            f"the character U+{ord(bad.group()):04X} is not allowed in YAML (a control character or a "
            "non-character); remove it, or write it as an escape inside a double-quoted string",
        )
    try:
        node = _compose(text, limits)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = lines(mark) if mark else Position(file, 1, 1)
        what = shown((exc.problem or exc.context or "invalid YAML").strip(), 200)
        if exc.context and exc.context_mark and exc.context_mark is not mark:
            context = lines(exc.context_mark)
            what += f" ({exc.context} at line {context.line}, column {context.col})"
        at = text[mark.index] if mark is not None and 0 <= mark.index < len(text) else ""
        if "nesting depth" in (exc.problem or ""):  # the YAML reader's own bound on [ ] and { }
            deepest = min(limits.yaml_depth, _FLOW_DEPTH)
            raise SceneError.at(where, (
                f"the YAML is nested more than {deepest} levels deep here; a scene needs about 6: flatten it"
                + (f", or {how_to_raise('yaml_depth')}" if deepest < _FLOW_DEPTH else
                   f" (in [ ] and {{ }}, YAML is read at most {_FLOW_DEPTH} levels deep)"))) from None
        if at in ("[", "]") and "flow" in (exc.context or ""):  # `[rope[0]]`: an unquoted selector
            what += " (inside [ ], a selector such as rope[0] must be quoted: ['rope[0]', 'rope[-1]'], or write a block list)"
        raise SceneError.at(where, f"YAML syntax error: {what}; fix the YAML at this place") from None
    except yaml.reader.ReaderError as exc:  # a character YAML does not allow, such as U+0007
        index = exc.position if isinstance(exc.position, int) else 0
        code = exc.character if isinstance(exc.character, int) else ord(str(exc.character)[:1] or "?")
        raise SceneError.at(
            position_at(file, text, index),
            f"the character U+{code:04X} is not allowed in YAML (a control or non-character); remove it",
        ) from None
    except yaml.YAMLError as exc:  # anything else PyYAML refuses
        raise SceneError.at(Position(file, 1, 1), f"YAML error: {shown(exc, 300)}; fix the YAML") from None
    except _TooLarge as exc:
        if exc.deep:
            message = (f"the YAML is nested more than {limits.yaml_depth} levels deep here; "
                       f"a scene needs about 6: flatten it, or {how_to_raise('yaml_depth')}")
        else:
            message = (f"the document has more than {limits.yaml_nodes:,} YAML nodes; use "
                       f"generators (chain, grid) instead of long lists, or {how_to_raise('yaml_nodes')}")
        raise SceneError.at(lines(exc.mark), message) from None
    except RecursionError:
        raise SceneError.at(Position(file, 1, 1), "the YAML is nested too deeply; flatten it") from None
    if node is None:
        raise SceneError.at(Position(file, 1, 1), "the scene file is empty; see the scene format reference for a minimal scene")
    walker = _Walker(doc, lines, limits)
    try:
        doc.data = walker.walk(node, ())
    except RecursionError:
        raise SceneError.at(Position(file, 1, 1), "the YAML is nested too deeply; flatten it") from None
    if walker.problems:
        raise SceneError(capped(walker.problems, limits.problems))
    return doc


def read_scene_bytes(path: Path, *, limits: Limits | None = None) -> bytes:
    """Read a scene file's bytes, refusing directories, FIFOs, devices and files larger than
    ``limits.file_bytes`` (from their size, without reading them).

    The file is opened non-blocking and checked through its descriptor, so a FIFO (even one
    swapped in after a check of the path) never blocks, and at most the limit + 1 bytes are read
    whatever the size says (files in /proc report 0)."""
    import stat as stat_mod

    limit = (current() if limits is None else limits).file_bytes
    where = Position(str(path))
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise SceneError.at(where, "no such file; check the path") from None
    except IsADirectoryError:  # Windows; elsewhere a directory opens and fstat tells
        raise SceneError.at(where, "this is a directory, not a scene file; give a .yaml file") from None
    except OSError as exc:
        raise SceneError.at(where, f"cannot read the file ({exc.strerror}); check the path and its permissions") from None
    try:
        info = os.fstat(fd)
        if stat_mod.S_ISDIR(info.st_mode):
            raise SceneError.at(where, "this is a directory, not a scene file; give a .yaml file")
        if not stat_mod.S_ISREG(info.st_mode):
            raise SceneError.at(where, "this is not a regular file (a FIFO or device?); give a .yaml file")
        if info.st_size > limit:
            raise SceneError.at(where, _too_big(f"is {info.st_size:,} bytes", limit))
        data = _read_up_to(fd, limit + 1)
    except OSError as exc:
        raise SceneError.at(where, f"cannot read the file ({exc.strerror}); check its permissions") from None
    finally:
        os.close(fd)
    if len(data) > limit:
        raise SceneError.at(where, _too_big(f"is more than {limit:,} bytes", limit))
    return data


def _too_big(what: str, limit: int) -> str:
    return (f"the file {what}; scenes are limited to {limit:,} bytes: "
            f"use generators (chain, grid) instead of long lists, or {how_to_raise('file_bytes')}")


def check_scene_size(data: bytes | str, file: str, limits: Limits) -> None:
    """A scene that did not come from a file (``loads``, a log's attachment) is held to the same
    size limit (text of more characters than the limit has more bytes too)."""
    if len(data) > limits.file_bytes:
        unit = "characters" if isinstance(data, str) else "bytes"
        raise SceneError.at(Position(file), _too_big(f"is {len(data):,} {unit}", limits.file_bytes))


def _read_up_to(fd: int, size: int) -> bytes:
    chunks, left = [], size
    while left > 0:
        chunk = os.read(fd, min(left, 1 << 20))
        if not chunk:
            break
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def decode_scene_text(data: bytes, file: str) -> str:
    """Decode UTF-8 scene bytes, pointing at the first undecodable byte."""
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise SceneError.at(
            Position(file, 1, 1), "the file is UTF-16 text (it starts with a UTF-16 byte order mark); save it as UTF-8"
        )
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        before = data[: exc.start].decode("utf-8")  # the text before the first bad byte is UTF-8
        raise SceneError.at(
            position_at(file, before, len(before)), "the file is not UTF-8 text; save it as UTF-8"
        ) from None
    if "\x00" in text:
        raise SceneError.at(
            position_at(file, text, text.index("\x00")), "the file contains a NUL byte; it is not a text file"
        )
    return text.removeprefix("\ufeff")
