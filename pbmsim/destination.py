"""Where pbmsim writes a file (a log, a scene, a schema, a CSV, a PNG): the checks made before
any work, and the lock that keeps two runs off one log.

The rules (docs/limits.md, *Output paths*):

- the target names a file in an existing, writable directory;
- an existing target is replaced only with ``--force``, and only a regular file (or a symbolic
  link to one: the link is replaced, the file it pointed to is left as it was); a directory, a
  FIFO, a device or a socket never is, nor a link that leads nowhere;
- the target is never one of the command's own inputs, compared as files (``st_dev`` and
  ``st_ino``), so a hard link or a bind mount of the input is recognized too;
- a log is written to ``<log>.partial`` under an exclusive ``flock`` held for the writer's life:
  a second run on the same log is refused while the first writes, and ``--force`` removes a
  stale partial log only when its lock can be taken;
- a finished log is renamed into place (``publish``) without overwriting what it must not.
"""

from __future__ import annotations

import errno
import fcntl
import os
import stat
from pathlib import Path
from typing import BinaryIO, Callable, Iterable

#: Refusals raise ``error(path, message)``: a LogError for logs, a CommandError for the rest.
Refuse = Callable[[Path, str], Exception]

BUSY = "another pbmsim run is writing this log now; wait for it to finish or write to another file"

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def kind(mode: int) -> str:
    """What a file of this ``st_mode`` is, in words: "a FIFO (named pipe)", "a regular file" …"""
    return next((name for test, name in _KINDS if test(mode)), "a regular file" if stat.S_ISREG(mode) else "a special file")


def same_file(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` are one file (links followed): the same device and inode, which a
    hard link or a bind mount shares and a comparison of resolved paths misses."""
    try:
        sa, sb = os.stat(a), os.stat(b)
    except (OSError, ValueError):
        return False
    return (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)


def check_target(path: Path, *, force: bool, refuse: Refuse, what: str, example: str,
                 inputs: Iterable[tuple[Path, str]] = (), exists: str = "the file already exists") -> None:
    """Refuse ``path`` as the place to write ``what`` (e.g. "log") unless the rules above allow
    it; ``inputs``: (path, "the scene file") pairs it must not be; ``exists``: how the message for
    an existing file starts."""
    try:
        link = os.lstat(path)
    except FileNotFoundError:
        link = None
    except OSError as exc:  # e.g. a path through a file, or a name too long
        _check_parent(path, refuse, what)
        raise refuse(path, f"cannot use this path ({exc.strerror}); give another file name for the {what}") from None
    if link is not None:
        _check_existing(path, link, force=force, refuse=refuse, what=what, example=example, inputs=inputs, exists=exists)
    _check_parent(path, refuse, what)


def _check_existing(path: Path, link: os.stat_result, *, force: bool, refuse: Refuse, what: str, example: str,
                    inputs: Iterable[tuple[Path, str]], exists: str) -> None:
    target = link
    if stat.S_ISLNK(link.st_mode):
        try:
            target = os.stat(path)
        except OSError as exc:
            leads_to = os.readlink(path)
            why = "which does not exist" if exc.errno == errno.ENOENT else f"which cannot be followed ({exc.strerror})"
            raise refuse(path, f"is a symbolic link to {leads_to}, {why}; remove the link or give another file name "
                               f"for the {what}") from None
    if stat.S_ISDIR(target.st_mode):
        raise refuse(path, f"is a directory; give a file name for the {what}, e.g. {example}")
    for other, name in inputs:
        if same_file(path, other):
            raise refuse(path, f"the {what} would overwrite {name} itself (the same file, perhaps under another "
                               "name); choose another -o")
    if not stat.S_ISREG(target.st_mode):
        raise refuse(path, f"is {kind(target.st_mode)}, not a regular file; pbmsim writes the {what} only to a "
                           "regular file, and --force replaces regular files only; give another file name")
    if not force:
        raise refuse(path, f"{exists}; pass --force to overwrite it")


def _check_parent(path: Path, refuse: Refuse, what: str) -> None:
    parent = path.parent
    if not parent.is_dir():
        if parent.exists():
            raise refuse(path, f"{parent} is a file, not a directory; choose another place for the {what}")
        raise refuse(path, f"the directory {parent} does not exist; create it first")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise refuse(path, f"the directory {parent} is not writable; choose another place")


def replaceable(path: Path) -> bool:
    """Whether ``path`` may be replaced now (just before a rename with ``--force``): absent, a
    regular file, or a link to one. A FIFO or device swapped in since the checks is not."""
    try:
        return stat.S_ISREG(os.stat(path).st_mode)
    except FileNotFoundError:
        return not os.path.islink(path)  # absent, not a dangling link
    except OSError:
        return False


# -- the partial log's lock -------------------------------------------------------------------------


class Busy(Exception):
    """The partial log is locked by a live run."""


class NotRegular(Exception):
    """The partial log's name holds something else (its kind in words: "a FIFO (named pipe)")."""


def lock(fd: int) -> bool:
    """Take the exclusive lock on ``fd`` without waiting; False if another run holds it."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    except OSError as exc:  # a file system without flock (some network ones): no lock to be had
        if exc.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL):
            return True
        raise
    return True


def is_ours(path: Path, fd: int) -> bool:
    """Whether ``path`` is still the file open as ``fd`` (nobody removed or replaced it)."""
    try:
        st, mine = os.stat(path, follow_symlinks=False), os.fstat(fd)
    except OSError:
        return False
    return (st.st_dev, st.st_ino) == (mine.st_dev, mine.st_ino)


def locked_by_a_run(path: Path) -> bool:
    """Whether the existing partial log ``path`` is locked by a run that is writing it."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW)
    except OSError:
        return False
    try:
        return not lock(fd)
    finally:
        os.close(fd)  # also releases the lock just taken


def remove_stale(path: Path) -> None:
    """Remove a stale partial log (``--force``), only if no run holds its lock (else Busy) and
    only a regular file (else NotRegular: a FIFO or a device is not ours to remove)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW)
    except FileNotFoundError:
        return
    except OSError as exc:
        if exc.errno == errno.ELOOP:  # a symbolic link named like a partial log: remove the link
            os.unlink(path)
            return
        raise
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise NotRegular(kind(mode))
        if not lock(fd):
            raise Busy(str(path))
        if is_ours(path, fd):  # the file we locked, not one put there since
            os.unlink(path)
    finally:
        os.close(fd)


def create_partial(partial: Path, *, force: bool, create: Callable[[Path], BinaryIO],
                   refuse: Callable[[str], Exception]) -> BinaryIO:
    """Create the partial log ``partial`` with ``create`` (which fails if it exists) and lock
    it (the lock lasts while the file's descriptor is open);
    with ``force`` first remove a stale one, but never one that a live run holds locked."""
    for _ in range(5):  # a race with another run starting on the same log just now: look again
        try:
            if force:
                remove_stale(partial)
            elif os.path.lexists(partial):
                if locked_by_a_run(partial):
                    raise Busy(str(partial))
                raise refuse(f"a partial log from an interrupted run exists at {partial}; "
                             "pass --force to replace it, or recover it with `pbmsim replay`")
            file = create(partial)
        except FileExistsError:
            continue
        except Busy:
            raise refuse(BUSY) from None
        except NotRegular as what:
            raise refuse(f"{partial} is {what}, not a partial log; remove it or write to another file") from None
        except OSError as exc:
            raise refuse(f"cannot create {partial}: {exc.strerror}; check the directory") from exc
        if lock(file.fileno()) and is_ours(partial, file.fileno()):
            return file
        file.close()  # another run took it between its creation and the lock: look again
    raise refuse(BUSY)


def publish(partial: Path, path: Path, *, ours: Callable[[], bool], force: bool,
            error: Callable[[str], Exception]) -> None:
    """Rename the finished ``partial`` to ``path`` while ``ours()`` (the writer still holds it
    open and locked): over a regular file only with ``force``, else never over anything, then
    fsync the directory so that the rename itself is durable."""
    if not ours():
        raise error(f"{partial} was removed or replaced by something other than pbmsim while this run wrote "
                    "it; this run's log is lost; run again")
    where = f"the complete log is kept at {partial}"
    if force and not replaceable(path):
        raise error(f"is no longer a regular file (it was replaced while this run was writing); --force replaces "
                    f"regular files only; {where}")
    try:
        if force:
            os.replace(partial, path)
        else:
            _link_without_overwriting(partial, path)
    except FileExistsError:
        raise error(f"the log appeared while this run was writing; {where}; move it, or run again with --force") from None
    except OSError as exc:
        kept = where if ours() else "the log could not be kept"
        raise error(f"cannot rename the log ({exc.strerror}); {kept}") from exc
    try:
        fd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _link_without_overwriting(partial: Path, path: Path) -> None:
    # A hard link fails if the target exists (even a dangling symbolic link), atomically;
    # os.replace would overwrite it.
    try:
        os.link(partial, path, follow_symlinks=False)
    except FileExistsError:
        raise
    except OSError:  # a filesystem without hard links: check, then rename
        if os.path.lexists(path):
            raise FileExistsError(str(path)) from None
        os.replace(partial, path)
    else:
        os.unlink(partial)
