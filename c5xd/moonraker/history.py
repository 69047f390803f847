"""Moonraker's print history (``server.history.*``) from c5xd's job store: every job that
printed is an entry, so Mainsail's and Fluidd's history shows what c5xd's own API does.

A job prints once (printing a file again makes a fresh job: c5xd/octoprint/files.py), so a job
is an entry: ``job_id`` is the job's id, ``filename`` its path in the gcodes root, ``status``
Moonraker's word for its state (``in_progress``, ``completed``, ``cancelled``, ``error``, and
``interrupted`` for a print the daemon's stop cut short, ``klippy_shutdown`` for one an
emergency stop ended), ``start_time``/``end_time`` its
times, ``print_duration`` the time spent printing (pauses out), ``total_duration`` start to
end, ``filament_used`` the planner's filament of its file (the share of its commands run, for a
print that stopped early), ``metadata`` its file's (files.py), ``exists`` whether the file is
still in the gcodes root, ``user`` who started it through this API, in Moonraker's words:
``_TRUSTED_USER_`` for a client of a trusted network (or loopback, no auth configured),
``_API_KEY_USER_`` for one of the config's keys, a granted application key's user by name;
"No User" for a print started otherwise (c5xd's own API, OctoPrint's door, the queue), as
Moonraker says it of a print Klipper started by itself.

- ``delete_job`` takes the entry out of this history only: the job (its file, its record in
  c5xd's own API) stays, as Moonraker's history delete leaves the file. The deleted entries
  are a list in the settings table (``all``: every entry up to now).
- ``totals`` add up the finished prints since the last ``reset_totals`` (a time kept in the
  settings table); deleted entries still count, as in Moonraker; a job removed from c5xd's
  store no longer does.
- ``notify_history_changed`` (``added`` when a print starts, ``finished`` when it ends) goes
  to every socket from the job store's events.
"""
from __future__ import annotations

import asyncio
import time
from typing import TYPE_CHECKING, Any

from c5xd.jobs.store import ACTIVE, FINAL
from .files import octo_files
from .rpc import RpcError, invalid_params, notification

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from .files import FileManager
    from .rpc import Registry
    from .websocket import Websockets

DELETED = "moonraker.history.deleted"          # {"ids": [...], "before": epoch s or None}
TOTALS_RESET = "moonraker.history.totals_reset"   # epoch s of the last reset_totals
USERS = "moonraker.history.users"      # {job id: who started it through this API}
NO_USER = "No User"
INTERRUPTED = "the daemon stopped while this job was"   # the job store's recovery reason
BASE_TOTALS = {"total_jobs": 0, "total_time": 0.0, "total_print_time": 0.0,
               "total_filament_used": 0.0, "longest_job": 0.0, "longest_print": 0.0}


def record_user(server: "Daemon", job_id: str, conn: Any = None, request: Any = None) -> None:
    """Who started the job through Moonraker's API (a websocket ``conn``, or the HTTP
    ``request``; neither: the HTTP twin's request), for its history entry."""
    from c5xd.http.auth import USER
    from .rpc import caller
    if conn is not None:
        user = conn.user
    else:
        request = request if request is not None else caller(None)
        user = request.get(USER) if request is not None else None
    name = ("_TRUSTED_USER_" if user is None else "_API_KEY_USER_" if user == "c5xd"
            else user)
    known = server.storage.get_setting(USERS, {}) or {}
    live = {j["id"] for j in server.storage.brief_jobs(limit=100000)}
    server.storage.set_setting(USERS, {**{k: v for k, v in known.items() if k in live},
                                       job_id: name})


def status_of(job: dict) -> str:
    state = job["state"]
    if state in ACTIVE:
        return "in_progress"
    if state == "done":
        return "completed"
    if state == "cancelled":
        return "cancelled"
    reason = job.get("reason") or ""
    if reason.startswith(INTERRUPTED):
        return "interrupted"
    if reason.startswith("emergency stop"):
        return "klippy_shutdown"        # Moonraker's word for a print a shutdown ended
    return "error"


def _number(params: dict, name: str, default: float, kind=float) -> float:
    value = params.get(name, default)
    try:
        out = kind(value)
    except (TypeError, ValueError):
        raise invalid_params(f"'{name}' must be a number (got {value!r})") from None
    if out != out or out in (float("inf"), float("-inf")):
        raise invalid_params(f"'{name}' must be a finite number")
    return out


class History:
    def __init__(self, server: "Daemon", rpc: "Registry", files: "FileManager",
                 websockets: "Websockets"):
        self.server = server
        self.files = files
        self.websockets = websockets
        self._tasks: set[asyncio.Task] = set()
        rpc.method("server.history.list", self.list_jobs, ("GET", "/server/history/list"),
                   summary="the jobs that printed, newest first (limit, start, before, since, "
                           "order)",
                   params={"limit": {"type": "integer", "minimum": 0, "default": 50},
                           "start": {"type": "integer", "minimum": 0, "default": 0},
                           "before": {"type": "number", "description": "ended before (epoch s)"},
                           "since": {"type": "number", "description": "started after (epoch s)"},
                           "order": {"type": "string", "enum": ["asc", "desc"]}})
        rpc.method("server.history.get_job", self.get_job, ("GET", "/server/history/job"),
                   summary="one history entry",
                   params={"uid": {"type": "string", "required": True, "minLength": 1,
                                   "description": "the job's id"}})
        rpc.method("server.history.delete_job", self.delete_job, ("DELETE", "/server/history/job"),
                   summary="take entries out of the history (the jobs themselves stay)",
                   params={"uid": {"type": "string", "minLength": 1, "description": "the job's id"},
                           "all": {"type": "boolean", "description": "true: every entry"}})
        rpc.method("server.history.totals", self.totals, ("GET", "/server/history/totals"),
                   summary="totals of the finished prints since the last reset")
        rpc.method("server.history.reset_totals", self.reset_totals,
                   ("POST", "/server/history/reset_totals"),
                   summary="start the totals again (not while a job prints)")
        server.bus.subscribe("job:state_changed", self._job_changed)

    async def stop(self) -> None:
        for task in list(self._tasks):
            task.cancel()

    # -- entries --------------------------------------------------------------------------
    def _printed(self) -> list[dict]:
        """Every job that printed (one on the printer now included), oldest first."""
        jobs = self.server.storage.list_jobs(states=[*ACTIVE, *FINAL], limit=1_000_000)
        return sorted((j for j in jobs if j.get("started")), key=lambda j: j["started"])

    def _deleted(self) -> dict:
        return self.server.storage.get_setting(DELETED) or {"ids": [], "before": None}

    def _visible(self, job: dict, deleted: dict) -> bool:
        before = deleted.get("before")
        return job["id"] not in deleted["ids"] and (before is None or job["started"] > before)

    def _durations(self, job: dict) -> tuple[float, float]:
        """(print_duration, total_duration) in seconds."""
        live = (self.server.printer.status().get("job") or {}) if job["state"] in ACTIVE else {}
        if live.get("id") == job["id"]:
            printing = float(live.get("elapsed") or 0.0)
            return printing, max(printing, time.time() - job["started"])
        total = (job.get("finished") or time.time()) - job["started"]
        printed = ((job.get("report") or {}).get("print") or {}).get("seconds")
        printing = float(printed) if printed is not None else total
        # the print's own clock stopped a moment before the job's end was written
        return printing, max(total, printing)

    def _filament(self, job: dict, metadata: dict) -> float:
        whole = float(metadata.get("filament_total") or 0.0)
        if job["state"] == "done":
            return whole
        line, total = job.get("last_line") or 0, job.get("total_lines") or 0
        live = self.server.printer.job_progress(job["id"])
        if live:
            line, total = live
        return round(whole * line / total, 2) if total else 0.0

    async def entry(self, job: dict, exists: set[str] | None = None) -> dict:
        files = octo_files(self.server)
        path = files.path_of(job) or job.get("name") or ""
        if exists is None:
            exists = set(files.index())
        metadata: dict[str, Any] = {}
        if files.gcode_path(job).exists():
            # the file as this job printed it (each job keeps its own G-code)
            metadata = await self.files.describe(path, [job])
            for key in ("print_start_time", "job_id", "filename"):
                metadata.pop(key, None)      # Moonraker keeps these out of a job's metadata
        printing, total = self._durations(job)
        user = (self.server.storage.get_setting(USERS, {}) or {}).get(job["id"], NO_USER)
        return {"job_id": job["id"], "user": user, "filename": path,
                "status": status_of(job), "start_time": job["started"],
                "end_time": job.get("finished") if job["state"] in FINAL else None,
                "print_duration": round(printing, 3), "total_duration": round(total, 3),
                "filament_used": self._filament(job, metadata), "metadata": metadata,
                "auxiliary_data": [], "exists": path in exists}

    # -- methods --------------------------------------------------------------------------
    async def list_jobs(self, params: dict, conn: Any) -> dict:
        limit = int(_number(params, "limit", 50, int))
        start = int(_number(params, "start", 0, int))
        before = _number(params, "before", -1)
        since = _number(params, "since", -1)
        order = str(params.get("order", "desc")).lower()
        if order not in ("asc", "desc"):
            raise RpcError(400, f"Invalid `order` value: {order.upper()}")   # Moonraker's
        if limit < 0 or start < 0:
            raise invalid_params("'limit' and 'start' must not be negative")
        deleted = self._deleted()
        jobs = [j for j in self._printed() if self._visible(j, deleted)
                and (before == -1 or (j.get("finished") is not None and j["finished"] < before))
                and (since == -1 or j["started"] > since)]
        if order == "desc":
            jobs.reverse()
        jobs = jobs[start:start + limit] if limit > 0 else jobs[start:]
        exists = set(octo_files(self.server).index())
        entries = [await self.entry(j, exists) for j in jobs]
        return {"count": len(entries), "jobs": entries}

    def _find(self, params: dict) -> dict:
        uid = params.get("uid")
        if not isinstance(uid, str) or not uid:
            raise invalid_params("'uid' must be a job's id")
        job = self.server.storage.get_job(uid)
        if job is None or not job.get("started") or job["state"] not in (*ACTIVE, *FINAL) \
                or not self._visible(job, self._deleted()):
            raise RpcError(404, f"Invalid job uid: {uid}")     # Moonraker's words
        return job

    async def get_job(self, params: dict, conn: Any) -> dict:
        return {"job": await self.entry(self._find(params))}

    async def delete_job(self, params: dict, conn: Any) -> dict:
        from c5xd.octoprint.common import is_true
        deleted = self._deleted()
        if "uid" in params and (not isinstance(params["uid"], str) or not params["uid"]):
            raise invalid_params("'uid' must be a job's id (or left out, with all=true)")
        if is_true(params.get("all", False)):
            gone = [j["id"] for j in self._printed() if self._visible(j, deleted)]
            self.server.storage.set_setting(DELETED, {"ids": [], "before": time.time()})
            return {"deleted_jobs": gone}
        job = self._find(params)
        living = {j["id"] for j in self._printed()}
        ids = [i for i in deleted["ids"] if i in living]   # the removed jobs' ids go
        self.server.storage.set_setting(DELETED, {"ids": [*ids, job["id"]],
                                                  "before": deleted.get("before")})
        return {"deleted_jobs": [job["id"]]}

    async def _totals(self) -> dict:
        since = self.server.storage.get_setting(TOTALS_RESET) or 0.0
        out = dict(BASE_TOTALS)
        for job in self._printed():
            if job["state"] not in FINAL or (job.get("finished") or 0) <= since:
                continue
            printing, total = self._durations(job)
            estimate = self.server.progress.known_estimate(job["id"]) or {}
            meta = {"filament_total": estimate.get("filament_mm")}
            out["total_jobs"] += 1
            out["total_time"] += total
            out["total_print_time"] += printing
            out["total_filament_used"] += self._filament(job, meta)
            out["longest_job"] = max(out["longest_job"], total)
            out["longest_print"] = max(out["longest_print"], printing)
        return {k: round(v, 3) if isinstance(v, float) else v for k, v in out.items()}

    async def totals(self, params: dict, conn: Any) -> dict:
        return {"job_totals": await self._totals(), "auxiliary_totals": []}

    async def reset_totals(self, params: dict, conn: Any) -> dict:
        if self.server.printer.run is not None:
            raise RpcError(400, "Job in progress, cannot reset totals")     # Moonraker's words
        last = await self._totals()
        self.server.storage.set_setting(TOTALS_RESET, time.time())
        return {"last_totals": last, "last_auxiliary_totals": []}

    # -- notify_history_changed -----------------------------------------------------------
    def _job_changed(self, id: str, old: str | None, new: str) -> None:
        if not self.websockets.open:
            return    # nobody to tell: no entry made (it reads the file) at a print's start
        if new == "printing" and old not in ACTIVE:
            action = "added"
        elif new in FINAL and old in ACTIVE:
            action = "finished"
        else:
            return
        task = asyncio.ensure_future(self._tell(id, action))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _tell(self, job_id: str, action: str) -> None:
        job = self.server.storage.get_job(job_id)
        if job is None or not job.get("started"):
            return
        entry = await self.entry(job)
        await self.websockets.broadcast(notification("notify_history_changed",
                                                     {"action": action, "job": entry}))
