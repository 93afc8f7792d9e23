"""A scene's source: its bytes, read within the size limit, and their text, decoded as UTF-8.

Reading never blocks or reads past the limit (a FIFO, a device or a huge file is refused from what
its descriptor says), and text that is not UTF-8 is refused at the first byte that is not.
"""

from __future__ import annotations

import os
from pathlib import Path

from pbmsim.errors import Position, SceneError
from pbmsim.limits import Limits, current, how_to_raise
from pbmsim.scene.document import position_at


def read_scene_bytes(path: Path, *, limits: Limits | None = None) -> bytes:
    """Read a scene file's bytes, refusing directories, FIFOs, devices and files larger than
    ``limits.file_bytes`` (from their size, without reading them).

    The file is opened non-blocking and checked through its descriptor, so a FIFO (even one
    swapped in after a check of the path) never blocks, and at most the limit + 1 bytes are read
    whatever the size says (files in /proc report 0)."""
    import stat as stat_mod

    limit = (current() if limits is None else limits).file_bytes
    where = Position(str(path))
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise SceneError.at(where, "no such file; check the path") from None
    except IsADirectoryError:  # Windows; elsewhere a directory opens and fstat tells
        raise SceneError.at(where, "this is a directory, not a scene file; give a .yaml file") from None
    except OSError as exc:
        raise SceneError.at(where, f"cannot read the file ({exc.strerror}); check the path and its permissions") from None
    try:
        info = os.fstat(fd)
        if stat_mod.S_ISDIR(info.st_mode):
            raise SceneError.at(where, "this is a directory, not a scene file; give a .yaml file")
        if not stat_mod.S_ISREG(info.st_mode):
            raise SceneError.at(where, "this is not a regular file (a FIFO or device?); give a .yaml file")
        if info.st_size > limit:
            raise SceneError.at(where, _too_big(f"is {info.st_size:,} bytes", limit))
        data = _read_up_to(fd, limit + 1)
    except OSError as exc:
        raise SceneError.at(where, f"cannot read the file ({exc.strerror}); check its permissions") from None
    finally:
        os.close(fd)
    if len(data) > limit:
        raise SceneError.at(where, _too_big(f"is more than {limit:,} bytes", limit))
    return data


def _too_big(what: str, limit: int) -> str:
    return (f"the file {what}; scenes are limited to {limit:,} bytes: "
            f"use generators (chain, grid) instead of long lists, or {how_to_raise('file_bytes')}")


def check_scene_size(data: bytes | str, file: str, limits: Limits) -> None:
    """A scene that did not come from a file (``loads``, a log's attachment) is held to the same
    size limit (text of more characters than the limit has more bytes too)."""
    if len(data) > limits.file_bytes:
        unit = "characters" if isinstance(data, str) else "bytes"
        raise SceneError.at(Position(file), _too_big(f"is {len(data):,} {unit}", limits.file_bytes))


def _read_up_to(fd: int, size: int) -> bytes:
    chunks, left = [], size
    while left > 0:
        chunk = os.read(fd, min(left, 1 << 20))
        if not chunk:
            break
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def decode_scene_text(data: bytes, file: str) -> str:
    """Decode UTF-8 scene bytes, pointing at the first undecodable byte."""
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise SceneError.at(
            Position(file, 1, 1), "the file is UTF-16 text (it starts with a UTF-16 byte order mark); save it as UTF-8"
        )
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        before = data[: exc.start].decode("utf-8")  # the text before the first bad byte is UTF-8
        raise SceneError.at(
            position_at(file, before, len(before)), "the file is not UTF-8 text; save it as UTF-8"
        ) from None
    if "\x00" in text:
        raise SceneError.at(
            position_at(file, text, text.index("\x00")), "the file contains a NUL byte; it is not a text file"
        )
    return text.removeprefix("\ufeff")
