"""Worker processes for batch work: slicing, checks, replays, time tables.

One start method for all of them (a forkserver that has the geometry stack imported once), a
lower CPU priority so the event loop and the print stream come first, and a watch on the
daemon's pid so a killed daemon leaves no worker behind.
"""
from __future__ import annotations

import asyncio
import atexit
import multiprocessing
import os
import signal
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Callable, TypeVar

PRELOAD = ["c5xd.jobs.slicer", "c5xd.jobs.gcode_check", "numpy", "scipy.spatial", "trimesh", "slicing", "kinematics",
           "kinematics.gcode"]
_context = None
T = TypeVar("T")


def worker_context(method: str = "forkserver"):
    global _context
    if _context is None:
        _context = multiprocessing.get_context(method)
        if method == "forkserver":
            _context.set_forkserver_preload(PRELOAD)
            atexit.register(_end_forkserver)
    return _context


def _end_forkserver() -> None:
    """At exit, the forkserver is ended: if it is still importing (a daemon stopped in its
    first seconds), it would then fork the worker a start asked for to a daemon that is gone,
    and that orphan's traceback would end the daemon's log. An idle one would end by itself."""
    from multiprocessing import forkserver
    pid = getattr(forkserver._forkserver, "_forkserver_pid", None)
    if pid:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass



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


async def off_loop(start: Callable[[], T], abandon: Callable[[T], None]) -> T:
    """``start()``, which starts a worker process, in a thread of its own: starting one waits
    for the forkserver to fork it (and, the first time, for the forkserver's imports: seconds
    on a busy machine), never on the event loop. Not in the loop's default executor either:
    ``asyncio.run`` ends by waiting for that, so a daemon stopped in its first seconds waited
    for the forkserver's imports (4-6 s at load 15, over 20 s at 25) to start a worker it would
    never use. What is started for nobody (the daemon stopped, or whoever awaited it was
    cancelled) goes to ``abandon``."""
    loop = asyncio.get_running_loop()
    waiter = loop.create_future()

    def deliver(result) -> None:
        if waiter.done():       # cancelled meanwhile
            abandon(result)
        else:
            waiter.set_result(result)

    def fail(exc: BaseException) -> None:
        if not waiter.done():
            waiter.set_exception(exc)

    def run() -> None:
        try:
            result = start()
        except BaseException as exc:
            try:
                loop.call_soon_threadsafe(fail, exc)
            except RuntimeError:    # the loop is closed: nobody to tell
                pass
            return
        try:
            loop.call_soon_threadsafe(deliver, result)
        except RuntimeError:        # the loop is closed: the daemon has stopped
            abandon(result)
    threading.Thread(target=run, name="c5xd-worker-start", daemon=True).start()
    return await waiter


def discard(executor: ProcessPoolExecutor) -> None:
    """End a one-worker pool's process at once, whatever it is doing."""
    for proc in list((getattr(executor, "_processes", None) or {}).values()):
        if proc.is_alive():
            proc.kill()
    executor.shutdown(wait=False, cancel_futures=True)


def batch_pool(nice: int = 10) -> ProcessPoolExecutor:
    """A one-worker pool for the daemon's other batch work (replays, time tables): the same
    start method and the same watch on the daemon, so a killed daemon leaves no worker (nor,
    through it, a forkserver) behind."""
    return ProcessPoolExecutor(max_workers=1, mp_context=worker_context(),
                               initializer=init_worker, initargs=(os.getpid(), nice))


def close_pool(pool: ProcessPoolExecutor) -> None:
    """A batch pool ended at a daemon's stop: its worker killed (what it computes is for a
    daemon that is going: a shut-down pool's running call is still waited for at exit, the
    time table of a 900,000-line print seconds of CPU), without blocking the loop: while a
    submit is still starting the pool's process (``in_pool``: the forkserver importing,
    seconds), ``shutdown`` waits for its lock, so it is made in a thread of its own, which the
    daemon's stop does not wait for either."""
    threading.Thread(target=discard, args=(pool,), name="c5xd-pool-close", daemon=True).start()


async def in_pool(pool: ProcessPoolExecutor, fn: Callable, *args):
    """``fn(*args)`` in ``pool``'s worker. A pool starts its process on its first submit (a
    forkserver fork; the first time, the forkserver's imports: seconds on a busy machine), so
    the submit is made off the loop (``off_loop``): on the event loop it held every request
    meanwhile."""
    return await asyncio.wrap_future(await off_loop(lambda: pool.submit(fn, *args),
                                                    abandon=lambda future: future.cancel()))
