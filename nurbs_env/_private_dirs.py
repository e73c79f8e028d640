"""Cache folders that no other user can write: the one check for every folder the package caches into.

A cache holds data the package reads back without recomputing it (numba's compiled code, whose index is a
pickle; the random scenario pool), so a folder that another user can write, or one that another user owns, is a
way to plant data into this user's process. :func:`private_dir` makes a missing folder with mode 0700 and vets
an existing one: a directory (a symbolic link to one counts only when the link, too, is this user's), owned by
this user, not writable by group or others. On systems without POSIX users (Windows) only the directory check
applies.
"""

from __future__ import annotations

import os
import stat

__all__ = ["private_dir", "unsafe_reason"]


def unsafe_reason(folder: str | os.PathLike) -> str | None:
    """Why ``folder`` may not hold a cache (a short phrase, e.g. ``"is writable by group or others (mode
    0o777)"``), or None when it is a private directory of this user.

    Raises:
        OSError: ``folder`` cannot be examined (missing, no permission).
    """
    link = os.lstat(folder)
    target = os.stat(folder)
    if not stat.S_ISDIR(target.st_mode):
        return "is not a directory"
    if not hasattr(os, "getuid"):  # no POSIX owners or mode bits to check
        return None
    uid = os.getuid()
    for what, st in (("is", target), ("is a link", link)):
        if st.st_uid != uid:
            return f"{what} owned by uid {st.st_uid}, not by this user (uid {uid})"
    if target.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"is writable by group or others (mode {oct(stat.S_IMODE(target.st_mode))})"
    return None


def private_dir(folder: str | os.PathLike) -> str | None:
    """Make ``folder`` with mode 0700 where it is missing (its missing parent too), then vet it.

    Returns:
        None when ``folder`` is a private directory of this user (see :func:`unsafe_reason`), else why not.

    Raises:
        OSError: ``folder`` cannot be made or examined (a read-only parent, a file in the way of a parent).
    """
    folder = os.fspath(folder)
    try:
        os.mkdir(folder, 0o700)
    except FileNotFoundError:
        os.makedirs(os.path.dirname(os.path.abspath(folder)), mode=0o700, exist_ok=True)
        os.mkdir(folder, 0o700)
    except FileExistsError:
        pass  # someone's folder (or a file): vetted below
    return unsafe_reason(folder)
