"""The printer link's own thread: an asyncio loop that owns the serial transport, so the stream
never waits behind HTTP work, JSON and database writes on the daemon's loop.

    lt = LinkThread(); lt.start()
    result = await lt.call(link.command, "M105")   # from another loop: runs there, awaited here
    lt.post(fn, *args)                             # a plain callback there, next loop turn
    lt.stop()

Everything that touches the link (its streamer, transport, futures) runs on this loop; other
threads reach it only through :meth:`call` and :meth:`post`. A callback the link makes (a line,
an event) runs on this thread: whoever wants it on another loop hands it over
(``loop.call_soon_threadsafe``).

One Python thread runs at a time: a link thread woken by a serial line waits for the GIL until
the running thread lets go, which CPython forces after ``sys.getswitchinterval()`` (5 ms by
default). :meth:`start` lowers it to ``SWITCH_INTERVAL``, so a line waits at most about that
long for a busy HTTP loop, not 5 ms.
"""
from __future__ import annotations

import asyncio
import logging
import sys
import threading
from typing import Any, Callable

log = logging.getLogger("c5xd.link")

SWITCH_INTERVAL = 0.0005   # s: how long a woken link thread may wait for the GIL


class LinkThread:
    def __init__(self, name: str = "c5xd-link"):
        self.name = name
        self.loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()

    def start(self) -> None:
        if self._thread is not None:
            return
        if sys.getswitchinterval() > SWITCH_INTERVAL:
            sys.setswitchinterval(SWITCH_INTERVAL)
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()
        self._ready.wait()

    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        self.loop = loop
        self._ready.set()
        try:
            loop.run_forever()
        finally:
            pending = asyncio.all_tasks(loop)
            for task in pending:
                task.cancel()
            if pending:
                loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
            loop.close()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def here(self) -> bool:
        """Called on the link thread itself."""
        return threading.current_thread() is self._thread

    async def call(self, fn: Callable[..., Any], *args, **kwargs) -> Any:
        """``await fn(*args, **kwargs)`` on the link loop; its result (or exception) here.
        Cancelling the caller cancels it there too."""
        if self.here():
            return await fn(*args, **kwargs)
        if not self.running:
            from c5xd.link.results import LinkError
            raise LinkError("the printer link's thread is not running")
        future = asyncio.run_coroutine_threadsafe(fn(*args, **kwargs), self.loop)
        return await asyncio.wrap_future(future)

    def post(self, fn: Callable[..., Any], *args) -> None:
        """Run ``fn(*args)`` on the link loop at its next turn, ahead of anything it has yet to
        read or send (an emergency stop does not queue behind the job's lines)."""
        if self.here():
            fn(*args)
        elif self.running:
            self.loop.call_soon_threadsafe(fn, *args)

    def stop(self, timeout: float = 10.0) -> None:
        if self._thread is None:
            return
        if self._thread.is_alive():
            self.loop.call_soon_threadsafe(self.loop.stop)
            self._thread.join(timeout)
        self._thread = None


def to_loop(loop: asyncio.AbstractEventLoop, fn: Callable[..., Any], *args) -> None:
    """``fn(*args)`` on ``loop`` (another thread's), quietly nothing once that loop is closed."""
    try:
        loop.call_soon_threadsafe(fn, *args)
    except RuntimeError:      # the daemon's loop has shut down
        pass
