"""Disk space, said plainly: uploads checked before their bodies are stored, a full disk a 507.

The state folder holds the database and every job's files. An upload is refused (``507
insufficient_storage``, with how much is free) when what it would store leaves less than the
reserve (``limits.disk_reserve_mb``) free: the reserve is for the database (its write-ahead log,
a job's state changes), the print's records and the G-code's time table, so a disk filled by
uploads never fails the print under way or the state change that ends it. A body's size is
checked before it is read (``Content-Length``) and again as it is written (a chunked body, or
another writer on the same disk); a write that still finds no space (``ENOSPC``), and SQLite's
"database or disk is full", are a 507 too, never a 500.
"""
from __future__ import annotations

import errno
import shutil
import sqlite3
from pathlib import Path

from aiohttp import web

DISK_KEY: web.AppKey[tuple] = web.AppKey("disk", tuple)     # (state folder, reserve bytes)


def disk_space(path: Path) -> dict:
    """The file system holding ``path``: free and total bytes."""
    usage = shutil.disk_usage(path)
    return {"free": usage.free, "total": usage.total}


def describe(path: Path, reserve: int) -> dict:
    """Free space as ``GET /api/c5xd/server`` and the dashboard show it."""
    space = disk_space(path)
    return {**space, "reserve": reserve, "free_for_uploads": max(0, space["free"] - reserve)}


def _mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB"


def shortfall(request: web.Request, need: int = 0) -> str | None:
    """Why ``need`` more bytes may not be stored (they would eat into the reserve), or None.
    (A message: c5xd/http/uploads.py and the error middleware make it a 507.)"""
    found = request.app.get(DISK_KEY)
    if found is None:
        return None
    root, reserve = found
    free = shutil.disk_usage(root).free
    if free - need < reserve:
        needs = f"; this needs {_mb(need)}" if need else ""
        return (f"not enough disk space: {_mb(free)} free, of which {_mb(reserve)} are kept "
                f"for the database and the print's records (limits.disk_reserve_mb){needs}")
    return None


def is_disk_full(exc: BaseException) -> bool:
    if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return True
    return isinstance(exc, sqlite3.OperationalError) and "full" in str(exc)


def full_disk_message(request: web.Request) -> str:
    """What a write that found the disk full says: the free space and the reserve."""
    found = request.app.get(DISK_KEY)
    if found is None:
        return "the disk is full"
    root, reserve = found
    return (f"the disk is full: {_mb(shutil.disk_usage(root).free)} free, of which "
            f"{_mb(reserve)} are kept for the database and the print's records "
            f"(limits.disk_reserve_mb)")
