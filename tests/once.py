"""What the whole run needs built once (a compiled Klipper, the example jobs sliced for it),
shared by every pytest-xdist worker of the run: the first worker to ask builds it, the others
wait for it and use the same files. Nothing lasts past the run: the folder is under the run's
own temporary root, so a changed checkout is built afresh in the next run."""
from __future__ import annotations

import fcntl
import os
import shutil
from pathlib import Path
from typing import Callable


def run_folder(tmp_path_factory) -> Path:
    """The run's temporary root that every worker sees (a worker's own is a folder in it)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def once(tmp_path_factory, name: str, make: Callable[[Path], None]) -> Path:
    """``<the run's root>/<name>``, made by ``make(folder)`` the first time any worker asks (a
    lock file keeps the others waiting meanwhile; a make that failed is tried again by the
    next one to ask, and fails there as it did)."""
    folder = run_folder(tmp_path_factory) / name
    done = folder.with_name(f"{name}.done")
    with open(folder.with_name(f"{name}.lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir(parents=True)
            make(folder)
            done.touch()
    return folder
