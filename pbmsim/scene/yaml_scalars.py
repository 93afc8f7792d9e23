"""YAML tags and scalars by the YAML 1.2 core schema, not PyYAML's YAML 1.1 rules.

``true``/``false``, ``null``/``~``, ints and floats (``1e3`` included, ``.inf``, ``.nan``) are
resolved; anything else is a string (so ``no``/``on``/``off`` stay text). Only the core tags are
allowed, each on the kind of node it fits, and numbers beyond float64's range are refused.
"""

from __future__ import annotations

import math
import re
import sys
from typing import Any

import yaml

from pbmsim.errors import shown

#: The prefix of YAML's own tags (``!!str`` is ``tag:yaml.org,2002:str``).
CORE = "tag:yaml.org,2002:"
#: The tag every plain (unquoted, untagged) scalar gets, resolved by ``scalar_value``.
PLAIN = "tag:pbmsim,2026:plain"

_ALLOWED_TAGS = {CORE + t for t in ("str", "int", "float", "bool", "null", "seq", "map")} | {PLAIN}

#: The tags each kind of node may carry (`!!seq e` or `!!str [1]` do not fit).
_FITTING_TAGS = {
    yaml.ScalarNode: {CORE + t for t in ("str", "int", "float", "bool", "null")} | {PLAIN},
    yaml.SequenceNode: {CORE + "seq"},
    yaml.MappingNode: {CORE + "map"},
}
_KIND_WORDS = {yaml.ScalarNode: "a single value", yaml.SequenceNode: "a list", yaml.MappingNode: "a mapping"}


def tag_problem(node: yaml.Node) -> str | None:
    """What is wrong with the node's tag, if anything."""
    if node.tag in _FITTING_TAGS[type(node)]:
        return None
    tag = shown(node.tag.replace(CORE, "!!"), 60)
    if node.tag not in _ALLOWED_TAGS:
        return f"the YAML tag '{tag}' is not allowed (scenes are plain data); remove it"
    return f"the YAML tag '{tag}' does not fit {_KIND_WORDS[type(node)]}; remove the tag"


_NULL = re.compile(r"^(?:~|null|Null|NULL|)$")
_BOOL = {"true": True, "True": True, "TRUE": True, "false": False, "False": False, "FALSE": False}
_INT = re.compile(r"^[-+]?[0-9]+$|^0o[0-7]+$|^0x[0-9a-fA-F]+$")
_FLOAT = re.compile(r"^[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?$")
_INF = re.compile(r"^[-+]?\.(?:inf|Inf|INF)$")
_NAN = re.compile(r"^\.(?:nan|NaN|NAN)$")


def scalar_value(node: yaml.ScalarNode) -> Any:
    """A scalar by the YAML 1.2 core schema; raises ValueError when an explicit tag does not fit."""
    text = node.value
    if node.tag == CORE + "str" or (node.style in ("'", '"', "|", ">") and node.tag == PLAIN):
        return text
    if node.tag != PLAIN:
        value = _scalar_plain(text)
        wanted = {CORE + "int": int, CORE + "float": (int, float), CORE + "bool": bool, CORE + "null": type(None)}[node.tag]
        if not isinstance(value, wanted) or (wanted is int and isinstance(value, bool)):
            raise ValueError(f"'{shown(text)}' is not a valid {node.tag.replace(CORE, '!!')}; remove the tag or fix the value")
        return float(value) if node.tag == CORE + "float" else value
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
