"""The daemon's internal event bus: part-to-part events, apart from the clients' event stream.

    bus.subscribe("print:finished", fn)      # fn(**data), called in emit order
    bus.emit("print:finished", job_id=..., state=...)

Events (the names a part may rely on):

========================  ==================================================================
``job:created``           ``id, queued`` — the job store accepted a job (``queued``: it goes in
                          the queue's order; a stored one does not). Queue, slicer listen
``job:state_changed``     ``id, old, new`` — written by the job store, the only writer of state.
                          Queue (the order follows), slicer, progress listen
``job:removed``           ``id`` — the job store removed a job and its files. Queue listens
``print:finished``        ``id, state`` — a print run ended (done, failed, cancelled)
``printer:ready``         the printer is connected and free (after a connect, a reconnect, a
                          stop, a console command, a calibration routine, a print Klipper ran
                          for another client). Queue listens
``printer:lost``          ``reason`` — the link is gone
``machine:changed``       the machine model was re-derived (calibration)
``file:moved``            ``path, dest, folder, paths`` — an OctoPrint client moved a file or
                          folder (``paths``: every file's old and new path; the
                          jobs' stored path changed, no job event). Moonraker's file list
                          listens
========================  ==================================================================

Listeners run synchronously, in the order they subscribed; one that raises is logged and the
others still run, so a faulty listener cannot stop a print from being recorded.
"""
from __future__ import annotations

import logging
from collections import defaultdict
from typing import Callable

log = logging.getLogger("c5xd.bus")

EVENTS = ("job:created", "job:state_changed", "job:removed", "print:finished", "printer:ready",
          "printer:lost", "machine:changed", "file:moved")


class Bus:
    def __init__(self):
        self._listeners: dict[str, list[Callable[..., None]]] = defaultdict(list)

    def subscribe(self, event: str, listener: Callable[..., None]) -> None:
        if event not in EVENTS:
            raise ValueError(f"unknown bus event {event!r} (known: {', '.join(EVENTS)})")
        self._listeners[event].append(listener)

    def emit(self, event: str, **data) -> None:
        if event not in EVENTS:
            raise ValueError(f"unknown bus event {event!r} (known: {', '.join(EVENTS)})")
        for listener in list(self._listeners[event]):
            try:
                listener(**data)
            except Exception:
                log.exception("%s listener %s", event, getattr(listener, "__qualname__", listener))
