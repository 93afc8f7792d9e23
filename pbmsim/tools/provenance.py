"""Why two runs' bits may differ, from their ``pbmsim.run`` metadata: the versions that wrote
them, how their platforms differ (``pbmsim.fingerprint``), and which of them is not bit-portable."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from pbmsim import fingerprint
from pbmsim.errors import shown


def version_notes(theirs: dict[str, str], *, label: str = "log") -> list[str]:
    """A line for each of pbmsim and numpy when the run was written by another version than
    this installation's."""
    notes = []
    for package in ("pbmsim", "numpy"):
        try:
            here = version(package)
        except PackageNotFoundError:
            continue
        there = theirs.get(package)
        if there and there != here:
            notes.append(f"the {label} was written with {package} {shown(there)}; this is {package} {here}")
    return notes


def platform_notes(theirs: dict[str, str], ours: dict[str, str] | None = None, *,
                   labels: tuple[str, str] = ("log", "here")) -> list[str]:
    """How the platform of ``theirs`` differs from that of ``ours`` (None: this machine), and a
    line for each run that is not bit-portable (its ``portable`` metadata says why)."""
    here = fingerprint.parse(ours.get("fingerprint")) if ours else None
    # The fingerprints' values (a CPU model …) come from the logs: escaped like every log text.
    notes = [shown(fingerprint.summary(fingerprint.parse(theirs.get("fingerprint")), here or fingerprint.fingerprint(),
                                       labels=labels), 2000)]
    for label, meta in zip(labels, (theirs, ours or {})):
        portable = meta.get("portable", "")
        if portable.startswith("no"):
            notes.append(f"the {label} is not bit-portable: {shown(portable.partition(':')[2].strip(), 200)}")
    return notes
