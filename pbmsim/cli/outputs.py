"""Files that commands write (a PNG, a starter scene): checked before any work, never written
over an existing file without ``--force``, every failure one message at the file."""

from __future__ import annotations

from pathlib import Path

from pbmsim.errors import CommandError, Position


def check_output(path: Path, *, force: bool, what: str, example: str) -> None:
    """Refuse a directory, an existing file (unless ``force``) and a missing directory."""
    at = Position(str(path))
    if path.is_dir():
        raise CommandError.at(at, f"is a directory; give a file name for the {what}, e.g. {example}")
    if path.exists() and not force:
        raise CommandError.at(at, "the file already exists; pass --force to overwrite it")
    if not path.parent.is_dir():
        raise CommandError.at(at, f"the directory {path.parent} does not exist; create it first")


def write_output(path: Path, data: bytes, *, force: bool, what: str) -> Path:
    """Write ``data``; without ``force`` never over a file that appeared since the check."""
    try:
        with open(path, "wb" if force else "xb") as out:
            out.write(data)
    except FileExistsError:
        raise CommandError.at(Position(str(path)), "the file already exists; pass --force to overwrite it") from None
    except OSError as exc:
        raise CommandError.at(Position(str(path)), f"cannot write the {what} ({exc.strerror}); choose another -o") from None
    return path
