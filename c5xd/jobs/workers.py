"""Worker processes for batch work: slicing, checks, replays, time tables.

One start method for all of them (a forkserver that has the geometry stack imported once), a
lower CPU priority so the event loop and the print stream come first, and a watch on the
daemon's pid so a killed daemon leaves no worker behind.
"""
from __future__ import annotations

import asyncio
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Callable

PRELOAD = ["c5xd.jobs.slicer", "c5xd.jobs.gcode_check", "numpy", "scipy.spatial", "trimesh", "slicing", "kinematics",
           "kinematics.gcode"]
_context = None


def worker_context(method: str = "forkserver"):
    global _context
    if _context is None:
        _context = multiprocessing.get_context(method)
        if method == "forkserver":
            _context.set_forkserver_preload(PRELOAD)
    return _context



def noop() -> None:
    return None


def init_worker(daemon_pid: int, nice: int) -> None:
    """Worker initializer. Slicing is batch work: at a lower CPU priority it takes what the
    daemon's event loop (status answers, the print stream) leaves, on a busy machine too."""
    if nice:
        try:
            os.nice(nice)
        except OSError:
            pass
    _exit_with_daemon(daemon_pid)


def _exit_with_daemon(daemon_pid: int) -> None:
    """End this worker when the daemon is gone.

    A pool worker forked by the forkserver is not the daemon's child, and it holds both ends
    of its task pipe, so a killed daemon would leave it waiting for work forever (and keep the
    forkserver alive). A thread that polls the daemon's pid ends it instead.
    """
    import threading

    def watch():
        while True:
            time.sleep(1.0)
            try:
                os.kill(daemon_pid, 0)
            except ProcessLookupError:
                os._exit(1)
            except PermissionError:
                pass
    threading.Thread(target=watch, daemon=True, name="c5xd-daemon-watch").start()


def batch_pool(nice: int = 10) -> ProcessPoolExecutor:
    """A one-worker pool for the daemon's other batch work (replays, time tables): the same
    start method and the same watch on the daemon, so a killed daemon leaves no worker (nor,
    through it, a forkserver) behind."""
    return ProcessPoolExecutor(max_workers=1, mp_context=worker_context(),
                               initializer=init_worker, initargs=(os.getpid(), nice))


async def in_pool(pool: ProcessPoolExecutor, fn: Callable, *args):
    """``fn(*args)`` in ``pool``'s worker. A pool starts its process on its first submit (a
    forkserver fork; the first time, the forkserver's imports: seconds on a busy machine), so
    the submit is made in a thread: on the event loop it held every request meanwhile."""
    return await asyncio.wrap_future(await asyncio.to_thread(pool.submit, fn, *args))
