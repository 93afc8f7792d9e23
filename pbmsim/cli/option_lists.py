"""Options that take several names (``--solver``, ``--problem``): given repeated, as a comma
list, or both (``--solver rk4,verlet --solver dop853``), the same on every command."""

from __future__ import annotations


def names_given(values: list[str] | None) -> list[str]:
    """Every name in ``values``, comma lists split, in order, each once."""
    out: dict[str, None] = {}
    for value in values or []:
        out.update(dict.fromkeys(part.strip() for part in value.split(",") if part.strip()))
    return list(out)
