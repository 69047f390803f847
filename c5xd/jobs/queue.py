"""The job queue: its order, whether it runs, and starting the next job when the printer is free.

The order is persisted (``jobs.position``) and so is whether the queue runs. Jobs print strictly
in queue order: a head job still slicing holds the ones behind it.

This part alone writes the order. It hears of jobs from the job store on the bus: a new one
(``job:created``) goes last unless it is stored, one that goes to the printer or ends
(``job:state_changed``) leaves the order, a finished one re-sliced goes last again; the
slicer and the print run never touch positions, so a reorder made while a job slices holds.
It is also the only sender of the clients' ``queue_changed``.

Review, then print: with ``queue.autostart`` off (the default) nothing prints that nobody asked
to print. Each job waits at ``ready``, its preview and quality report in front of the operator,
until someone starts it (``POST /api/jobs/{id}/start``, ``c5x start``, the dashboard's Print,
``print=true`` on an upload) or starts the queue, which then prints the next ready job only and
pauses again as it starts it. With ``queue.autostart: true`` the queue runs on by itself, a job
after another, until it is paused (or a print fails).

A *stored* job (a G-code upload sent without ``print``, as OctoPrint keeps a file) waits at
``ready`` outside the order (its position is empty): the queue never starts it. It prints only
when asked by name (``POST /api/jobs/{id}/start``, OctoPrint's select-and-print, ``/api/job``
start); so does a queued one asked for by name: now if the printer is free, else next.
"""
from __future__ import annotations

import asyncio
import logging
from typing import TYPE_CHECKING

from aiohttp import web

from c5xd.http.bodies import PAGE, PAGING, page
from c5xd.http.errors import bad_request, conflict, not_found
from c5xd.jobs.store import ACTIVE, FINAL, WAITING

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

log = logging.getLogger("c5xd.jobs.queue")

HELD = ("queue.autostart is off: each job waits at ready until it is started (Print on the job, "
        "or Start queue for the next one)")


class JobQueue:
    def __init__(self, server: "Daemon"):
        self.server = server
        self.storage = server.storage
        self.autostart = server.config.queue.autostart
        self._pending: asyncio.Handle | None = None
        self._publishing: asyncio.Handle | None = None
        server.bus.subscribe("print:finished", lambda id, state: self.print_finished(id, state))
        server.bus.subscribe("printer:ready", self.kick)
        server.bus.subscribe("job:created", self._job_created)
        server.bus.subscribe("job:state_changed", self._job_changed)
        server.bus.subscribe("job:removed", self._job_removed)
        reg = server.register_endpoint
        reg("GET", "/api/queue", self.handle_get, tag="queue", params=PAGING,
            summary="The queue: whether it runs, and its jobs in print order (paged: limit, "
                    "offset, total)")
        reg("POST", "/api/queue/start", self.handle_start, tag="queue",
            summary="Start (or resume) the queue: the next ready job prints when the printer is "
                    "free (with queue.autostart off, that one job only)")
        reg("POST", "/api/queue/pause", self.handle_pause, tag="queue",
            summary="Pause the queue: the current print goes on, no new one starts")
        reg("PUT", "/api/queue/order", self.handle_order, tag="queue",
            summary="Reorder the queue",
            body={"application/json": {"schema": {"type": "object", "required": ["jobs"],
                  "properties": {"jobs": {"type": "array", "uniqueItems": True,
                                          "items": {"type": "string"},
                                          "description": "waiting jobs' ids in the new order: "
                                          "they go to the head of the queue, the jobs not "
                                          "listed keep their order behind them"}}}}})

    @property
    def running(self) -> bool:
        default = "running" if self.autostart else "paused"
        return self.storage.get_setting("queue.state", default) == "running"

    def _reason(self) -> str | None:
        reason = self.storage.get_setting("queue.reason")
        if reason is None and not self.running and not self.autostart:
            reason = HELD
        return reason

    def describe(self, limit: int = PAGE, offset: int = 0) -> dict:
        """The queue in print order (a page of it: ``total`` says how many there are) and the
        stored jobs (waiting, which the queue does not start)."""
        queued = self.storage.brief_jobs(WAITING, limit, offset, queued=True)
        stored = self.storage.brief_jobs(WAITING, PAGE, 0, queued=False)
        current = self.server.printer.current_job_id
        return {"state": "running" if self.running else "paused",
                "reason": self._reason(),
                "autostart": self.autostart, "current_job": current,
                "jobs": queued, "total": self.storage.count_jobs(WAITING, queued=True),
                "limit": limit, "offset": offset,
                "stored": stored, "stored_total": self.storage.count_jobs(WAITING, queued=False)}

    def _set(self, state: str, reason: str | None = None) -> None:
        self.storage.set_setting("queue.state", state)
        self.storage.set_setting("queue.reason", reason)
        self.server.events.publish("queue_changed", self.describe())

    def hold(self, reason: str) -> None:
        """Pause the queue for a reason a person must look at (e.g. after a crashed print)."""
        log.warning("queue paused: %s", reason)
        self._set("paused", reason)

    async def start(self) -> None:
        self.storage.compact_order(WAITING)
        self.kick()

    async def stop(self) -> None:
        for handle in (self._pending, self._publishing):
            if handle:
                handle.cancel()

    def publish_soon(self) -> None:
        """``queue_changed`` once the change under way is complete (after its ``job_changed``;
        the changes of one loop pass in one event)."""
        if self._publishing is None:
            self._publishing = asyncio.get_running_loop().call_soon(self._publish)

    def _publish(self) -> None:
        self._publishing = None
        self.server.events.publish("queue_changed", self.describe())

    def kick(self) -> None:
        """Look for a job to start, soon (several kicks in one loop pass coalesce)."""
        if self._pending is None:
            self._pending = asyncio.get_running_loop().call_soon(self._advance)

    def _printer_free(self) -> bool:
        """Connected, idle, no print, no console command or calibration routine under way."""
        return self.server.printer.can_start()

    def _advance(self) -> None:
        self._pending = None
        if not self.running or not self._printer_free():
            return
        order = self.storage.list_jobs(states=WAITING, limit=1)
        if not order or order[0]["position"] is None or order[0]["state"] != "ready":
            return
        job = order[0]
        self.server.printer.start_job(job)
        if not self.autostart:  # one job per start: the next waits to be asked for
            self._set("paused", f"queue.autostart is off: job {job['id']} started; start the "
                                f"queue again to print the next")

    def print_now_or_next(self, job: dict) -> str:
        """Print this job: at once if it is ready and the printer is free, else first in the
        queue. Without autostart the queue is started for it, so it prints once it is sliced
        and the printer is free (with autostart the queue runs already, unless someone paused
        it). Returns "started" or "next"."""
        # the job as it is now: a caller's copy may be from before an await (a body, a copy)
        fresh = self.storage.get_job(job["id"])
        if fresh is None:
            raise not_found(f"no job with id {job['id']!r}")
        job = fresh
        if job["state"] not in ("queued", "slicing", "ready"):
            raise conflict(f"job {job['id']} is {job['state']}: only a waiting job can be "
                           f"started", "not_waiting")
        if job["state"] == "ready" and self._printer_free():
            self.server.printer.start_job(job)
            return "started"
        others = [i for i in self.storage.queued_ids() if i != job["id"]]
        self.storage.set_order([job["id"], *others])
        if not self.autostart and not self.running:
            self._set("running")   # publishes the queue
        else:
            self.server.events.publish("queue_changed", self.describe())
        self.kick()
        return "next"

    # -- the job store's events: the order follows them, synchronously (before the store tells
    # the clients of the job, whose queue_position is read from it)
    def _job_created(self, id: str, queued: bool) -> None:
        if queued:
            self.storage.append_to_queue(id)
        self.publish_soon()
        self.kick()

    def _job_changed(self, id: str, old: str | None, new: str) -> None:
        if new in ACTIVE or new in FINAL:
            self.storage.leave_queue(id)
        elif new == "queued" and old in FINAL:    # a finished job re-sliced: last in the queue
            self.storage.append_to_queue(id)
        if not (old in ACTIVE and new in ACTIVE):    # a pause changes nothing here
            self.publish_soon()
        if new == "ready":      # sliced (or re-sliced): it may be next
            self.kick()

    def _job_removed(self, id: str) -> None:
        self.publish_soon()
        self.kick()

    def print_finished(self, job_id: str, state: str) -> None:
        if state == "failed":
            # Whatever failed it (a lost port, a firmware halt, a daemon stop), a half-printed
            # part may be on the bed: someone must look before the next job starts.
            self.hold(f"job {job_id} failed while printing: check the printer, then start the queue")
            return
        # the printer is free: clients following the queue see its current job go (and a queue
        # started during the print, without autostart, prints its next job now)
        self.server.events.publish("queue_changed", self.describe())
        self.kick()

    async def handle_get(self, request: web.Request) -> web.Response:
        limit, offset = page(request)
        return web.json_response(self.describe(limit, offset))

    async def handle_start(self, request: web.Request) -> web.Response:
        self._set("running")
        self.kick()
        return web.json_response(self.describe())

    async def handle_pause(self, request: web.Request) -> web.Response:
        self._set("paused", "paused by request")
        return web.json_response(self.describe())

    async def handle_order(self, request: web.Request) -> web.Response:
        from c5xd.http.bodies import json_body
        body = await json_body(request)
        ids = body.get("jobs")
        if not isinstance(ids, list) or not all(isinstance(i, str) for i in ids):
            raise bad_request("'jobs' must be a list of job ids")
        waiting = self.storage.queued_ids()
        known = set(waiting)
        unknown = [i for i in ids if i not in known]
        if unknown:
            shown = ", ".join(unknown[:10]) + (f" and {len(unknown) - 10} more" if len(unknown) > 10 else "")
            raise conflict(f"job(s) {shown} are not waiting in the queue", "not_in_queue")
        if len(set(ids)) != len(ids):
            raise bad_request("a job id appears twice in 'jobs'")
        # The listed jobs go first, in that order; the rest keep theirs behind them, so a client
        # that sees one page of a long queue can still move jobs to its head.
        listed = set(ids)
        ids = ids + [i for i in waiting if i not in listed]
        self.storage.set_order(ids)
        self.server.events.publish("queue_changed", self.describe())
        self.server.slicer.kick()
        self.kick()
        return web.json_response(self.describe())
