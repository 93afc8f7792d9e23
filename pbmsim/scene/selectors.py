"""Selectors: how a scene refers to particles — by name, never by global index.

Grammar (``NAME`` is a particle or a group made by a generator)::

    *                every particle
    NAME             a particle, or every member of a group
    NAME[*]          every member of a group
    NAME[i]          chain member i (negative counts from the end, as in Python)
    NAME[i:j]        chain members i … j-1 (either bound may be omitted)
    NAME[i,j]        grid member (i, j); each index may be *, an integer or a slice
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from pbmsim.errors import shown

_SELECTOR = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_\-]*)\s*(?:\[([^\[\]]*)\])?\s*$")
_INDEX = re.compile(r"^-?\d+$")
_SLICE = re.compile(r"^(-?\d+)?\s*:\s*(-?\d+)?$")


class SelectorError(ValueError):
    """A selector that does not parse or names nothing; the message says what to write instead."""


@dataclass(frozen=True)
class Group:
    """Particles made by one generator: global indices start … start+size-1, row-major in ``shape``."""

    start: int
    shape: tuple[int, ...]

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))


@dataclass(frozen=True)
class Names:
    """The particle names of a scene and its groups, to resolve selectors against.

    ``suggestions`` is made at the first unknown name: "did you mean" for the names a selector may
    give, indexed once per scene, for at most the limit ``problems`` of messages."""

    index: dict[str, int]
    groups: dict[str, Group]
    suggestions: list = field(default_factory=list, compare=False, repr=False)

    @property
    def count(self) -> int:
        return len(self.index)

    def did_you_mean(self, name: str) -> str:
        if not self.suggestions:
            from pbmsim.limits import current
            from pbmsim.scene.messages import Suggestions

            # Members (`rope[3]`) are not offered: their group is, and they are most of the names.
            known = list(self.groups) + [n for n in self.index if "[" not in n]
            self.suggestions.append(Suggestions(known, current().problems))
        return self.suggestions[0](name)


def _axis(part: str, length: int, text: str) -> range:
    """The members one index of a selector picks, as a range: a slice costs what it picks, not
    the group's size."""
    part = part.strip()
    quoted = shown(text, 60)  # selectors are user text: one line in a message, and not too long
    if part == "*":
        return range(length)
    if _INDEX.match(part):
        i = int(part)
        if not -length <= i < length:
            raise SelectorError(f"index {shown(i)} in '{quoted}' is out of range: valid are 0 … {length - 1} (or -{length} … -1)")
        return range(i % length, i % length + 1)
    match = _SLICE.match(part)
    if match:
        lo, hi = (int(g) if g is not None else None for g in match.groups())
        picked = range(length)[slice(lo, hi)]
        if not picked:
            raise SelectorError(f"the slice '{shown(part)}' in '{quoted}' selects no particle")
        return picked
    raise SelectorError(f"'{shown(part)}' in '{quoted}' is not an index: write an integer, a slice i:j or *")


def _members(picked: range) -> np.ndarray:
    return np.arange(picked.start, picked.stop, picked.step, dtype=np.int64)


def resolve(text: str, names: Names) -> np.ndarray:
    """Global particle indices selected by ``text``, in order, as an int64 array."""
    if text.strip() == "*":
        return np.arange(names.count, dtype=np.int64)
    match = _SELECTOR.match(text)
    if not match:
        raise SelectorError(
            f"'{shown(text, 60)}' is not a selector: write a name, NAME[i], NAME[i,j], NAME[*] or *"
        )
    name, inside = match.groups()
    label = shown(name, 64)
    if name in names.groups:
        group = names.groups[name]
        if inside is None or inside.strip() == "*":
            return np.arange(group.start, group.start + group.size, dtype=np.int64)
        parts = inside.split(",")
        if len(parts) != len(group.shape):
            form = "NAME[i]" if len(group.shape) == 1 else "NAME[i,j]"
            raise SelectorError(
                f"'{label}' has {len(group.shape)} index{'es' if len(group.shape) > 1 else ''} "
                f"(shape {'x'.join(map(str, group.shape))}); write {form.replace('NAME', label)}"
            )
        axes = [_axis(p, n, text) for p, n in zip(parts, group.shape)]
        if len(axes) == 1:
            return group.start + _members(axes[0])
        flat = np.ravel_multi_index(np.ix_(*map(_members, axes)), group.shape).ravel()
        return group.start + flat.astype(np.int64)
    if name in names.index:
        if inside is not None:
            raise SelectorError(f"'{label}' is a single particle, not a group; write '{label}' without [ ]")
        return np.array([names.index[name]], dtype=np.int64)
    raise SelectorError(f"unknown particle or group '{label}'{names.did_you_mean(name)}")


def resolve_one(text: str, names: Names) -> int:
    """The single particle selected by ``text``; an error if it selects none or several."""
    picked = resolve(text, names)
    if len(picked) != 1:
        raise SelectorError(f"'{shown(text, 60)}' selects {len(picked)} particles; a spring end must be exactly one")
    return int(picked[0])
