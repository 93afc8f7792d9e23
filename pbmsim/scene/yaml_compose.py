"""Compose YAML text into PyYAML's node tree within the node and nesting limits.

The composer is PyYAML's safe one (no Python tags can be constructed), over libyaml's events when
PyYAML has libyaml. Nesting and the number of nodes are counted as the nodes arrive, so an
oversized document is refused before all of it is composed. Every way the text can fail to be
YAML becomes a ``SceneError`` at its position, in our words.
"""

from __future__ import annotations

import re

import yaml

from pbmsim.errors import Position, SceneError, shown
from pbmsim.limits import Limits, how_to_raise
from pbmsim.scene.document import EditorLines, position_at
from pbmsim.scene.yaml_scalars import CORE, PLAIN


class _Bounded:
    """Composing with bounds checked as the nodes arrive, at the place they start: nesting (the
    composer recurses once per level, so it is kept well below the interpreter's stack; a scene
    needs about 6 levels) and the number of nodes, keys included (so an oversized document is
    refused before all of it is composed). Composing costs time per node, which is what
    ``yaml_nodes`` bounds; the resolver is cut to what the walk needs."""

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
    # and is resolved by the 1.2 core rules in ``scalar_value``; there are no path resolvers.
    def resolve(self, kind, value, implicit):
        if kind is yaml.ScalarNode:
            return PLAIN if implicit[0] else CORE + "str"
        return CORE + ("seq" if kind is yaml.SequenceNode else "map")

    def descend_resolver(self, current_node, current_index):
        pass

    def ascend_resolver(self):
        pass


class _TooLarge(Exception):
    def __init__(self, mark: yaml.Mark, *, deep: bool):
        super().__init__("too deep" if deep else "too many nodes")
        self.mark = mark
        self.deep = deep


class PythonComposer(_Bounded, yaml.SafeLoader):
    """PyYAML's safe composer with our resolver: no YAML 1.1 implicit types."""


try:  # libyaml's parser, when PyYAML has it, makes the events much faster than PyYAML's own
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


#: The composer scenes are read with: libyaml's where PyYAML was built with it, else
#: ``PythonComposer`` (the same nodes and limits; set it to take an install's path without libyaml).
COMPOSER = _FastComposeOnly if _CParser is not None else PythonComposer

#: Characters YAML does not allow anywhere in a stream (the C0 controls but tab and line
#: breaks, DEL, the C1 controls but NEL, surrogates, U+FFFE and U+FFFF).
_NOT_YAML = re.compile("[^\x09\x0A\x0D\x20-\x7E\x85\xA0-\uD7FF\uE000-\uFFFD\U00010000-\U0010FFFF]")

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
    if COMPOSER is PythonComposer:
        return _compose_with(PythonComposer, text, limits)
    try:
        return _compose_with(COMPOSER, text, limits)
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
            _compose_with(PythonComposer, text[:cut], limits)
        except yaml.MarkedYAMLError as slow:
            raise slow from None
        raise


def compose_scene(text: str, file: str, lines: EditorLines, limits: Limits) -> yaml.Node:
    """The node tree of ``text`` (a scene's YAML); raise SceneError at the place it is not YAML,
    is too large or too deep, or when it holds no document."""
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
        raise _syntax_error(exc, file, text, lines, limits) from None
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
        raise _too_large_error(exc, lines, limits) from None
    except RecursionError:
        raise SceneError.at(Position(file, 1, 1), "the YAML is nested too deeply; flatten it") from None
    if node is None:
        raise SceneError.at(Position(file, 1, 1), "the scene file is empty; see the scene format reference for a minimal scene")
    return node


def _syntax_error(exc: yaml.MarkedYAMLError, file: str, text: str, lines: EditorLines, limits: Limits) -> SceneError:
    mark = exc.problem_mark or exc.context_mark
    where = lines(mark) if mark else Position(file, 1, 1)
    what = shown((exc.problem or exc.context or "invalid YAML").strip(), 200)
    if exc.context and exc.context_mark and exc.context_mark is not mark:
        context = lines(exc.context_mark)
        what += f" ({exc.context} at line {context.line}, column {context.col})"
    at = text[mark.index] if mark is not None and 0 <= mark.index < len(text) else ""
    if "nesting depth" in (exc.problem or ""):  # the YAML reader's own bound on [ ] and { }
        deepest = min(limits.yaml_depth, _FLOW_DEPTH)
        return SceneError.at(where, (
            f"the YAML is nested more than {deepest} levels deep here; a scene needs about 6: flatten it"
            + (f", or {how_to_raise('yaml_depth')}" if deepest < _FLOW_DEPTH else
               f" (in [ ] and {{ }}, YAML is read at most {_FLOW_DEPTH} levels deep)")))
    if at in ("[", "]") and "flow" in (exc.context or ""):  # `[rope[0]]`: an unquoted selector
        what += " (inside [ ], a selector such as rope[0] must be quoted: ['rope[0]', 'rope[-1]'], or write a block list)"
    return SceneError.at(where, f"YAML syntax error: {what}; fix the YAML at this place")


def _too_large_error(exc: _TooLarge, lines: EditorLines, limits: Limits) -> SceneError:
    if exc.deep:
        message = (f"the YAML is nested more than {limits.yaml_depth} levels deep here; "
                   f"a scene needs about 6: flatten it, or {how_to_raise('yaml_depth')}")
    else:
        message = (f"the document has more than {limits.yaml_nodes:,} YAML nodes; use "
                   f"generators (chain, grid) instead of long lists, or {how_to_raise('yaml_nodes')}")
    return SceneError.at(lines(exc.mark), message)
