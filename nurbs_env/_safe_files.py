"""Output files written only as regular files: the one check before the package replaces a file.

Every file the package writes (figures, animations, study records, tables, reports, the random pool's cache)
is written to a temporary file in the same folder and renamed onto its path. A rename replaces whatever is at
the path: a symbolic link (the link, not its target), a device such as ``/dev/null`` (as root, the system's own),
a FIFO or socket. :func:`check_regular` refuses every such path with :class:`UnsafeOutputError`, so only a missing
path or a regular file is ever replaced; :func:`atomic_write_bytes` checks before it writes and again just before
the rename, and creates its temporary file exclusively without following links.
"""

from __future__ import annotations

import errno
import os
import stat
import time
from pathlib import Path

__all__ = ["UnsafeOutputError", "atomic_write_bytes", "check_regular", "replace_with"]


class UnsafeOutputError(OSError):
    """An output path that holds something other than a regular file (a link, a device, a folder...); the
    message (``strerror``) says what, ``filename`` names the path. Nothing was written."""


_KINDS = ((stat.S_ISLNK, "a symbolic link"), (stat.S_ISDIR, "a folder"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"))


def check_regular(path: str | os.PathLike) -> Path:
    """``path`` as a :class:`~pathlib.Path` when nothing is there or a regular file is (it may be replaced).

    Raises:
        UnsafeOutputError: ``path`` is a symbolic link (even to a regular file), a folder, a device, a FIFO or
            a socket; the message says which and that it was not replaced.
    """
    path = Path(path)
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return path
    if stat.S_ISREG(mode):
        return path
    kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
    raise UnsafeOutputError(errno.EEXIST, f"is {kind}, not a regular file; refused to replace it (choose another "
                            "path)", os.fspath(path))


def atomic_write_bytes(path: str | os.PathLike, data: bytes, *, sync: bool = True) -> None:
    """Write ``data`` to ``path`` atomically (a temporary file in the same folder, fsynced unless ``sync`` is
    False, then renamed onto ``path``); only a missing path or a regular file is replaced.

    Raises:
        UnsafeOutputError: see :func:`check_regular` (nothing written).
        OSError: the folder cannot be written.
    """
    path = check_regular(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{time.monotonic_ns()}.tmp")
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_BINARY", 0)
    made = False
    try:
        fd = os.open(tmp, flags, 0o666)
        made = True
        with open(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            if sync:
                os.fsync(fh.fileno())
        check_regular(path)
        os.replace(tmp, path)
        made = False
    finally:
        if made:
            tmp.unlink(missing_ok=True)


def replace_with(tmp: str | os.PathLike, path: str | os.PathLike) -> Path:
    """Rename the finished temporary file ``tmp`` onto ``path`` after :func:`check_regular`; ``tmp`` is removed
    when the check refuses."""
    try:
        path = check_regular(path)
    except UnsafeOutputError:
        Path(tmp).unlink(missing_ok=True)
        raise
    os.replace(tmp, path)
    return path
