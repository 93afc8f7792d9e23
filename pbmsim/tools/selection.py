"""Particles of a log chosen as in a scene: a name, NAME[i], NAME[i,j] with negative indices and
ranges as the scene format allows (``cloth[-1,-1]``, ``cloth[9,*]``), NAME[*] or *, against the
log's particle names and generator groups. Mistakes are said as the scene loader says them, so
"did you mean" names what the log holds."""

from __future__ import annotations

from pbmsim.errors import CommandError, Position
from pbmsim.scene.selectors import Group, Names, SelectorError, resolve


def select_particles(names: list[str], groups: dict[str, dict], texts: list[str]) -> list[str]:
    """The particle names ``texts`` select, in order, each once; CommandError at --particle."""
    table = Names(index={name: row for row, name in enumerate(names)},
                  groups={g: Group(int(v["start"]), tuple(int(s) for s in v["shape"])) for g, v in groups.items()})
    chosen: dict[str, None] = {}
    for text in texts:
        if text in table.index:  # a name as written, whatever characters it holds
            chosen[text] = None
            continue
        try:
            rows = resolve(text, table)
        except SelectorError as error:
            message = str(error)
            if message.startswith("unknown particle"):
                from pbmsim.log.untrusted import plain

                message += "; it has: " + ", ".join(plain(n) for n in names[:12]) + (", …" if len(names) > 12 else "")
            raise CommandError.at(Position("--particle"), message) from None
        chosen.update(dict.fromkeys(names[int(r)] for r in rows))
    return list(chosen)
