"""Files that commands write (a PNG, a starter scene, the schema, a CSV): checked before any
work by the rules of :mod:`pbmsim.destination` (never over an existing file without
``--force``, and ``--force`` replaces regular files only), every failure one message at the
file. The bytes go to a temporary file beside the target, renamed over it when complete, so a
failed write (a full disk) never leaves a truncated file or harms the one that was there."""

from __future__ import annotations

import os
from contextlib import suppress
from pathlib import Path
from typing import Iterable

from pbmsim.errors import CommandError, Position

EXISTS = "the file already exists; pass --force to overwrite it"


def _refuse(path: Path, message: str) -> CommandError:
    return CommandError.at(Position(str(path)), message)


def check_output(path: Path, *, force: bool, what: str, example: str,
                 inputs: Iterable[tuple[Path, str]] = ()) -> None:
    """Refuse a directory, a FIFO or device, a dangling link, an existing file (unless
    ``force``), a missing or unwritable directory, and any of ``inputs`` ((path, "its own
    input") pairs, compared as files)."""
    # Here, not at the top: importing pbmsim.log loads numpy and mcap, which `pbmsim --help` needs not.
    from pbmsim import destination

    destination.check_target(path, force=force, refuse=_refuse, what=what, example=example, inputs=inputs)


def write_output(path: Path, data: bytes, *, force: bool, what: str) -> Path:
    """Write ``data`` to ``path`` whole or not at all; without ``force`` never over a file that
    appeared since the check, with it only over a regular file."""
    check_output(path, force=force, what=what, example=path.name or "out")  # again: things change meanwhile
    import tempfile  # for the commands that write a file this way only

    try:
        fd, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise _refuse(path, f"cannot write the {what} in {path.parent} ({exc.strerror}); choose another -o") from None
    try:
        with os.fdopen(fd, "wb") as out:
            out.write(data)
            out.flush()
            os.fsync(out.fileno())
        os.chmod(temporary, 0o666 & ~_umask())  # mkstemp makes it 0600; a written file is the usual 0644
        _rename(Path(temporary), path, force=force)
    except FileExistsError:
        raise _refuse(path, EXISTS) from None
    except OSError as exc:
        raise _refuse(path, f"cannot write the {what} ({exc.strerror}); nothing was written; choose another -o") from None
    finally:
        with suppress(OSError):
            os.unlink(temporary)
    return path


def _rename(temporary: Path, path: Path, *, force: bool) -> None:
    from pbmsim import destination

    if force:
        if not destination.replaceable(path):  # a FIFO or device swapped in since the check
            raise _refuse(path, "is no longer a regular file; --force replaces regular files only; nothing was written")
        os.replace(temporary, path)
        return
    try:
        os.link(temporary, path, follow_symlinks=False)  # fails if the target exists, atomically
    except FileExistsError:
        raise
    except OSError:  # a file system without hard links: look, then rename
        if os.path.lexists(path):
            raise FileExistsError(str(path)) from None
        os.replace(temporary, path)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
