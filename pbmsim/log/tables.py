"""Checks that a particle table read from a log (the ``pbmsim.run`` metadata or a layout event)
has the documented shape, so that replay, diff, check and plot can trust every value of it:

* ``particle_names``: a list of distinct strings;
* ``groups``: an object mapping each group name to ``{"start": row, "shape": [n, …]}``, whole
  numbers, the rows inside the table;
* ``fixed``: a list of rows (whole numbers) of the table.
"""

from __future__ import annotations


def _whole(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def names_problem(names, *, distinct: bool = True) -> str | None:
    """Why ``names`` is not a valid list of particle names (None if it is); ``distinct``: also
    that no name is repeated (a layout event's repeats are reported by the layout check)."""
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        return "particle_names is not a list of strings"
    if distinct and len(set(names)) != len(names):
        return "particle_names names a particle twice"
    return None


def groups_problem(groups, count: int) -> str | None:
    """Why ``groups`` is not a valid group table for ``count`` particles (None if it is)."""
    if not isinstance(groups, dict):
        return f"groups is a {type(groups).__name__}, not an object of groups"
    for name, group in groups.items():
        if not isinstance(group, dict):
            return f"the group '{name[:40]}' is a {type(group).__name__}, not {{start, shape}}"
        start, shape = group.get("start"), group.get("shape")
        if not _whole(start) or not 0 <= start <= count:
            return f"the group '{name[:40]}' starts at {str(start)[:20]!r}, not a row of the {count} particles"
        if not isinstance(shape, list) or not all(_whole(s) and 0 <= s <= count for s in shape):
            return f"the group '{name[:40]}' has the shape {str(shape)[:40]!r}, not a list of whole numbers"
    return None


def fixed_problem(fixed, count: int) -> str | None:
    """Why ``fixed`` is not a valid list of nailed rows for ``count`` particles (None if it is)."""
    if not isinstance(fixed, list) or not all(_whole(i) and 0 <= i < count for i in fixed):
        return f"fixed is not a list of rows of the {count} particles"
    return None


def table_problem(names, groups, fixed, *, distinct: bool = True) -> str | None:
    """The first problem of a particle table, or None."""
    problem = names_problem(names, distinct=distinct)
    if problem is None:
        problem = groups_problem(groups, len(names)) or fixed_problem(fixed, len(names))
    return problem
