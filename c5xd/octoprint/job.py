"""OctoPrint's ``/api/job``: the current job (the print, else the selected file), its progress
and estimates, and the start / pause / cancel commands.

Progress is c5xd's own model (c5xd/printer/progress.py): ``printTime`` is the time spent
printing (pauses excluded), ``printTimeLeft`` the planned time of the rest ("estimate": the
firmware's motion planner over the file, kinematics/motion.py), or, before that table is built,
the file's own estimate times the share left ("analysis"). ``estimatedPrintTime`` is the whole
job's planned time once the table is there, else the file's (c5xd's header carries the
planner's figure too).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from aiohttp import web

from c5xd.http.errors import bad_request, conflict
from . import state
from .common import TAG, command, no_content

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from .files import Files


class JobApi:
    def __init__(self, server: "Daemon", files: "Files"):
        self.server = server
        self.files = files
        reg = server.register_endpoint
        reg("GET", "/api/job", self.handle_get, tag=TAG,
            summary="OctoPrint current job: file, estimates, progress, state")
        reg("POST", "/api/job", self.handle_post, tag=TAG, status=204,
            summary="OctoPrint job command: start (the selected file), pause (action pause, "
                    "resume, toggle), cancel",
            body={"application/json": {"schema": {"type": "object", "required": ["command"],
                  "properties": {"command": {"type": "string",
                                             "enum": ["start", "restart", "pause", "cancel"]},
                                 "action": {"type": "string",
                                            "enum": ["pause", "resume", "toggle"]}}}}})

    def _file(self, job: dict | None) -> dict:
        if job is None:
            return {"name": None, "path": None, "display": None, "origin": None, "size": None,
                    "date": None}
        path = self.files.path_of(job)
        name = path.rsplit("/", 1)[-1] if path else job["name"]
        gcode = self.files.gcode_path(job)
        return {"name": name, "path": path, "display": name, "origin": "local",
                "size": gcode.stat().st_size if gcode.exists() else None,
                "date": int(job["created"])}

    def describe(self) -> dict:
        printer = self.server.printer
        run = printer.run
        job = run.job if run is not None else self.files.selected()
        found = self.files.analysis(job) if job is not None else {}
        estimate = found.get("estimatedPrintTime")
        filament = found.get("filament")
        progress = {"completion": None, "filepos": None, "printTime": None,
                    "printTimeLeft": None, "printTimeLeftOrigin": None}
        if run is not None:
            # the daemon's one progress model (c5xd/printer/progress.py): what its own clients show
            figures = self.server.progress.figures(run.job["id"], run.acked, run.total)
            fraction = figures["progress"]
            size = self._file(job)["size"] or 0
            left, origin = figures["time_left"], "estimate"
            if figures.get("planned_s") is not None:
                estimate = figures["planned_s"]
            if left is None and estimate is not None:
                left, origin = round(estimate * (1.0 - fraction)), "analysis"
            # filepos is a byte offset in OctoPrint (apps divide it by the size): the share of
            # commands acknowledged, applied to the file's size
            lines = run.acked / run.total if run.total else 0.0
            progress.update(completion=round(100.0 * fraction, 3), filepos=int(size * lines),
                            printTime=round(run.elapsed()), printTimeLeft=left,
                            printTimeLeftOrigin=origin if left is not None else None)
        last = None
        if job is not None and job.get("finished") and job.get("started"):
            last = round(job["finished"] - job["started"], 1)
        printer_state = state.printer_state(printer)
        out = {"job": {"file": self._file(job), "estimatedPrintTime": estimate,
                       "lastPrintTime": last, "filament": filament, "user": None},
               "progress": progress, "state": printer_state["text"]}
        if printer_state["error"]:
            out["error"] = printer_state["error"]
        return out

    async def handle_get(self, request: web.Request) -> web.Response:
        return web.json_response(self.describe())

    async def handle_post(self, request: web.Request) -> web.Response:
        printer = self.server.printer
        if not state.operational(printer):
            raise conflict("Printer is not operational", "not_operational")
        name, body = await command(request, {"start": [], "restart": [], "pause": [],
                                             "cancel": []})
        active = printer.run is not None
        if name == "start":
            if active:
                raise conflict("Printer already has an active print job, did you mean 'restart'?")
            job = self.files.selected()
            if job is None:
                raise conflict("No file is selected: select one first (POST "
                               "/api/files/local/<path> with {\"command\": \"select\"})",
                               "no_file_selected")
            await self.files.select_and_print(job, True)
        elif name == "restart":
            raise conflict("restart is not supported: cancel, then start the file again")
        elif name == "pause":
            if not active:
                raise conflict("Printer is neither printing nor paused, 'pause' command cannot "
                               "be performed")
            action = body.get("action", "toggle")
            if action not in ("pause", "resume", "toggle"):
                raise bad_request(f"Unknown action {action!r} (pause, resume, toggle)")
            paused = printer.run.paused_at is not None
            if action == "toggle":
                action = "resume" if paused else "pause"
            if action == "pause" and not paused:
                await printer.pause_job()
            elif action == "resume" and paused:
                await printer.resume_job()
        else:
            if not active:
                raise conflict("Printer is neither printing nor paused, 'cancel' command cannot "
                               "be performed")
            await printer.cancel_job()
        return no_content()
