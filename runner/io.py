"""File I/O for nodes and the engine: atomic output (a previous output is never left
half-overwritten) and input read only from regular files (a FIFO or a device is refused
before it can block or flood the reader)."""
from __future__ import annotations

import contextlib
import errno
import os
import stat
import uuid
from pathlib import Path

from .errors import InputError

__all__ = ["atomic_path", "regular_file", "read_regular"]

_SPECIAL = ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a character device"),
            (stat.S_ISBLK, "a block device"))


def _refuse_special(path, st: os.stat_result) -> None:
    for test, kind in _SPECIAL:
        if test(st.st_mode):
            raise InputError(f"{path}: {kind}, not a regular file (kagura reads only files and folders)")


def regular_file(path: str) -> os.stat_result:
    """``os.stat(path)`` of a regular file or folder; anything else is refused before it is
    opened (a FIFO blocks the reader forever, ``/dev/zero`` never ends).

    Raises
    ------
    InputError
        `path` is (or links to) a FIFO, socket or device.
    """
    st = os.stat(path)
    _refuse_special(path, st)
    return st


def read_regular(path) -> bytes:
    """The bytes of the regular file `path`, refused (as :func:`regular_file`) before reading.

    The file is opened non-blocking and checked again on the open descriptor, so a FIFO put
    in its place after the first check is refused too instead of waiting for a writer.

    Raises
    ------
    InputError
        `path` is (or links to) a FIFO, socket or device.
    OSError
        It cannot be read (missing, a folder, no permission).
    """
    regular_file(path)
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    try:
        st = os.fstat(fd)
        _refuse_special(path, st)
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(path))
    except BaseException:
        os.close(fd)
        raise
    with open(fd, "rb") as f:
        return f.read()


@contextlib.contextmanager
def atomic_path(path, *, durable: bool = True):
    """Yield a temporary path beside `path`; rename it onto `path` only if the block succeeds.

    The temporary name keeps the suffix, so writers that pick a format by extension (USD's
    ``.usda``/``.usdc``, matplotlib's ``.png``) still do the right thing. ``durable=False``
    skips the fsync before the rename: readers still see the old file or the new one whole,
    but a power cut may lose the new one; for files remade by every run (the run report),
    where the fsync was a third of a cached rerun.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}-{uuid.uuid4().hex[:6]}{path.suffix}")
    try:
        yield tmp
        if durable:
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
