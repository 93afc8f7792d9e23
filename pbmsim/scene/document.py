"""A scene document: its plain data and where each piece of it stands, as editors show it."""

from __future__ import annotations

import bisect
import re
from dataclasses import dataclass, field
from typing import Any

import yaml

from pbmsim.errors import Position

Path_ = tuple  # a path into the data: keys (str) and list indices (int)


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


class EditorLines:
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
