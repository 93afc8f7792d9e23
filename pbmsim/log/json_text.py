"""JSON from a log (metadata values, event and diagnostics messages), parsed with bounds.

A log is untrusted input: ``[[[[…`` nested 50 000 deep makes ``json.loads`` recurse until
Python gives up, and ``NaN`` literals (which pbmsim never writes) would slip non-finite numbers
past the reader's checks. The nesting is measured before parsing, in one vectorized pass.
"""

from __future__ import annotations

import json
import re
from typing import Any

import numpy as np

#: The deepest nesting of lists and objects a log's JSON may have [levels]; pbmsim writes at
#: most 4 (the fingerprint metadata, nested diagnostics).
MAX_DEPTH = 64

# A JSON string, escapes included: brackets inside strings do not nest.
_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)
_OPEN = np.zeros(256, np.int8)
_OPEN[[ord("["), ord("{")]] = 1
_OPEN[[ord("]"), ord("}")]] = -1


class JsonError(ValueError):
    """Text that is not JSON pbmsim could have written; the message says why, in a few words."""


def depth(data: bytes) -> int:
    """How deeply lists and objects nest in JSON ``data`` (0 for a scalar)."""
    if b"[" not in data and b"{" not in data:
        return 0
    bare = _STRING.sub(b"", data) if b'"' in data else data
    steps = _OPEN[np.frombuffer(bare, np.uint8)]
    return int(np.cumsum(steps, dtype=np.int64).max(initial=0))


def _no_constant(name: str) -> Any:
    raise JsonError(f"{name} is not a JSON number")


def loads(data: bytes | str, *, max_depth: int = MAX_DEPTH) -> Any:
    """Parse JSON written by pbmsim; JsonError for malformed text, ``NaN``/``Infinity``, or
    nesting deeper than ``max_depth``."""
    raw = data.encode("utf-8", "surrogatepass") if isinstance(data, str) else bytes(data)
    levels = depth(raw)
    if levels > max_depth:
        raise JsonError(f"JSON nested {levels} levels deep, more than the {max_depth} a log may have")
    try:
        return json.loads(raw, parse_constant=_no_constant)
    except JsonError:
        raise
    except (ValueError, RecursionError) as exc:  # RecursionError: only if the scan above missed
        raise JsonError(f"not valid JSON ({str(exc)[:80]})") from None
