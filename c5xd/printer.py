"""The printer component: one printer link, its status, and the print of the current job.

It owns the link (serial, ``socket://`` or the built-in simulator's pty), streams a job's G-code
through it, and records the last acknowledged line both in the database (every second) and in a
small file rewritten on every acknowledgement, so a daemon killed mid-print can say exactly
where the print stopped.
"""
from __future__ import annotations

import asyncio
import logging
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from aiohttp import web

from .errors import ApiError, bad_request, conflict

if TYPE_CHECKING:
    from .server import Server

log = logging.getLogger("c5xd.printer")

LINE_FILE = "printing.line"
_LINE_RECORD = 64  # fixed-size record: "job_id line total" padded, rewritten in place


def gcode_commands(text: str) -> tuple[list[str], list[int]]:
    """The commands to send (comments and blank lines dropped) and each one's file line number."""
    commands, numbers = [], []
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.split(";", 1)[0].strip()
        if line:
            commands.append(line)
            numbers.append(number)
    return commands, numbers


class LineRecorder:
    """The last acknowledged line of the current print, in a file that outlives the daemon."""

    def __init__(self, path: Path):
        self.path = path
        self.fd: int | None = None

    def open(self, job_id: str, total: int) -> None:
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        self.job_id, self.total = job_id, total
        self.write(0)

    def write(self, line: int) -> None:
        if self.fd is not None:
            record = f"{self.job_id} {line} {self.total}".ljust(_LINE_RECORD - 1) + "\n"
            os.pwrite(self.fd, record.encode(), 0)

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None

    def read(self, job_id: str) -> int | None:
        try:
            words = self.path.read_text().split()
        except OSError:
            return None
        if len(words) >= 2 and words[0] == job_id:
            return int(words[1])
        return None


class PrintRun:
    def __init__(self, job: dict, commands: list[str], numbers: list[int]):
        self.job = job
        self.commands = commands
        self.numbers = numbers
        self.acked = 0
        self.started = time.time()
        self.paused_at: float | None = None
        self.paused_total = 0.0
        self.cancel_requested = False
        self.estop = False
        self.task: asyncio.Task | None = None

    @property
    def total(self) -> int:
        return len(self.commands)

    def elapsed(self) -> float:
        paused = self.paused_total + ((time.time() - self.paused_at) if self.paused_at else 0)
        return time.time() - self.started - paused

    def time_left(self) -> float | None:
        if self.acked < 10:
            return None
        return round(self.elapsed() / self.acked * (self.total - self.acked), 1)


class Printer:
    def __init__(self, server: "Server"):
        self.server = server
        self.config = server.config
        self.storage = server.storage
        self.link = None
        self.sim = None
        self.connection = "disconnected"
        self.connection_error: str | None = None
        self.run: PrintRun | None = None
        self.halted: str | None = None  # set by an emergency stop until the link reconnects
        self.recorder = LineRecorder(self.storage.root / LINE_FILE)
        self._status_task: asyncio.Task | None = None
        self._connect_task: asyncio.Task | None = None
        self._console_lock = asyncio.Lock()
        reg = server.register_endpoint
        reg("GET", "/api/printer", self.handle_status, tag="printer",
            summary="Printer status: connection, state, temperatures, X Y Z A B, current job, "
                    "line, progress, time left")
        reg("POST", "/api/printer/pause", self.handle_pause, tag="printer",
            summary="Pause the current print")
        reg("POST", "/api/printer/resume", self.handle_resume, tag="printer",
            summary="Resume the paused print")
        reg("POST", "/api/printer/cancel", self.handle_cancel, tag="printer",
            summary="Cancel the current print")
        reg("POST", "/api/printer/emergency_stop", self.handle_estop, tag="printer",
            summary="Emergency stop: halt the firmware at once (M112); the print fails")
        reg("POST", "/api/printer/connect", self.handle_connect, tag="printer",
            summary="(Re)connect to the printer, e.g. after an emergency stop")
        reg("POST", "/api/printer/gcode", self.handle_gcode, tag="printer",
            summary="Send raw G-code (console); answers the firmware's reply lines",
            body={"application/json": {"schema": {"type": "object", "required": ["command"],
                  "properties": {"command": {"type": "string",
                                             "description": "one or more lines of G-code"}}}}})

    # -- lifecycle ------------------------------------------------------------------------
    async def start(self) -> None:
        self._connect_task = asyncio.get_running_loop().create_task(self.connect())
        self._status_task = asyncio.get_running_loop().create_task(self._publish_status())

    async def stop(self) -> None:
        for task in (self._status_task, self._connect_task):
            if task:
                task.cancel()
        if self.run and self.run.task:
            # A graceful stop mid-print: the job is failed honestly, as after a crash.
            self.run.task.cancel()
            await asyncio.gather(self.run.task, return_exceptions=True)
        await self._close_link()
        if self.sim is not None:
            close = getattr(self.sim, "stop", None) or getattr(self.sim, "close", None)
            if close:
                res = close()
                if asyncio.iscoroutine(res):
                    await res
            self.sim = None

    async def _close_link(self) -> None:
        if self.link is not None:
            close = getattr(self.link, "close", None) or getattr(self.link, "disconnect", None)
            if close:
                try:
                    res = close()
                    if asyncio.iscoroutine(res):
                        await res
                except Exception:
                    log.exception("closing the link")
            self.link = None

    async def connect(self) -> None:
        try:
            from .link import PrinterLink
        except ImportError as exc:
            self._set_connection("error", f"the printer link is not available ({exc})")
            return
        pc = self.config.printer
        port = pc.port
        try:
            if self.config.simulate:
                if self.sim is None:
                    from .sim import start_simulator
                    self.sim = await start_simulator(dialect=self.config.simulator.dialect,
                                                     sim_speed=self.config.simulator.speed)
                port = self.sim.port
            await self._close_link()
            self.link = PrinterLink(port, pc.baud, in_flight=pc.in_flight,
                                    on_line=self._on_line, on_event=self._on_event)
            await self.link.connect()
        except Exception as exc:
            log.warning("cannot connect to the printer at %s: %s", port, exc)
            self._set_connection("error", f"cannot connect to {port}: {exc}")
            return
        self.halted = None
        self._set_connection("connected", None)
        self.server.queue.kick()

    def _set_connection(self, state: str, error: str | None) -> None:
        self.connection, self.connection_error = state, error
        self.server.events.publish("printer_status", self.status())

    def _on_line(self, *args) -> None:
        # The link reports each line sent or received; the console shows them live.
        if len(args) == 1:
            direction, text = "recv", args[0]
        else:
            direction, text = str(args[0]), args[1]
        self.server.events.publish("console", {"direction": direction, "line": str(text)})

    def _on_event(self, *args) -> None:
        if len(args) == 1 and isinstance(args[0], dict):
            name, data = args[0].get("event", "link"), args[0]
        else:
            name, data = (str(args[0]) if args else "link"), (args[1] if len(args) > 1 else None)
        if name in ("disconnected", "closed", "error", "halted", "lost"):
            self.connection = "error" if name != "disconnected" else "disconnected"
            self.connection_error = str(data) if data else name
        self.server.events.publish("printer_status", self.status())

    async def _publish_status(self) -> None:
        last = None
        while True:
            await asyncio.sleep(0.5)
            status = self.status()
            snapshot = {k: v for k, v in status.items() if k != "time"}
            if snapshot != last:
                last = snapshot
                self.server.events.publish("printer_status", status)

    # -- status ---------------------------------------------------------------------------
    @property
    def current_job_id(self) -> str | None:
        return self.run.job["id"] if self.run else None

    def can_start(self) -> bool:
        return self.link is not None and self.connection == "connected" and self.run is None \
            and self.halted is None

    def job_progress(self, job_id: str) -> tuple[int, int] | None:
        if self.run and self.run.job["id"] == job_id:
            return self.run.acked, self.run.total
        return None

    def _link_status(self) -> dict:
        try:
            raw = self.link.status if self.link is not None else {}
            return dict(raw() if callable(raw) else raw or {})
        except Exception:
            return {}

    def status(self) -> dict:
        link = self._link_status()
        if self.halted:
            state = "halted"
        elif self.run:
            state = "paused" if self.run.paused_at else "printing"
        elif self.connection == "connected":
            state = "idle"
        else:
            state = "offline"
        position = link.get("position") or {k: link.get(k) for k in "XYZAB" if k in link}
        out: dict[str, Any] = {
            "connection": self.connection, "error": self.connection_error or self.halted,
            "state": state, "simulated": self.config.simulate,
            "temperatures": link.get("temperatures") or link.get("temps") or {},
            "position": position, "job": None, "time": time.time(), "link": link}
        if self.run:
            r = self.run
            line = r.numbers[r.acked - 1] if r.acked else 0
            out["job"] = {"id": r.job["id"], "name": r.job["name"], "line": r.acked,
                          "file_line": line, "total_lines": r.total,
                          "progress": round(r.acked / r.total, 4) if r.total else 0.0,
                          "elapsed": round(r.elapsed(), 1), "time_left": r.time_left()}
        return out

    def recovered_line(self, job_id: str, default: int) -> int:
        line = self.recorder.read(job_id)
        return max(line, default) if line is not None else default

    # -- printing -------------------------------------------------------------------------
    def start_job(self, job: dict) -> None:
        jobs = self.server.jobs
        jobs.set_state(job["id"], "printing", started=time.time(), reason=None, last_line=0)
        self.run = PrintRun(job, [], [])
        self.run.task = asyncio.get_running_loop().create_task(self._print(self.run))
        self.server.events.publish("queue_changed", self.server.queue.describe())

    async def _print(self, run: PrintRun) -> None:
        job_id = run.job["id"]
        jobs = self.server.jobs
        final, reason = "failed", None
        saver = None
        try:
            from .jobs import FILES
            path = self.storage.job_dir(job_id) / FILES["gcode"]
            text = await asyncio.to_thread(path.read_text, errors="replace")
            run.commands, run.numbers = await asyncio.to_thread(gcode_commands, text)
            self.storage.update_job(job_id, total_lines=run.total)
            self.recorder.open(job_id, run.total)
            saver = asyncio.get_running_loop().create_task(self._save_progress(run))
            result = await self.link.stream(run.commands, on_progress=self._progress_cb(run))
            final, reason = self._outcome(run, result)
        except asyncio.CancelledError:
            reason = (f"the daemon stopped while printing; last acknowledged line {run.acked} of "
                      f"{run.total}; not restarted")
            raise
        except Exception as exc:
            if run.cancel_requested:
                final, reason = "cancelled", "cancelled by request"
            elif run.estop:
                final, reason = "failed", "emergency stop"
            else:
                log.exception("printing %s", job_id)
                reason = f"printing failed at line {run.acked} of {run.total}: {exc}"
        finally:
            if saver:
                saver.cancel()
            self.recorder.close()
            self.run = None
            if self.storage.get_job(job_id):
                jobs.set_state(job_id, final, reason=reason, last_line=run.acked,
                               total_lines=run.total)
            self.server.events.publish("printer_status", self.status())
            self.server.queue.print_finished(job_id, final)

    def _outcome(self, run: PrintRun, result: Any) -> tuple[str, str | None]:
        acked = _get(result, "acked", "lines_acked", "lines", default=None)
        if isinstance(acked, int):
            run.acked = max(run.acked, min(acked, run.total))
        if run.estop:
            return "failed", f"emergency stop at line {run.acked} of {run.total}"
        if run.cancel_requested or _get(result, "cancelled", default=False):
            return "cancelled", f"cancelled by request at line {run.acked} of {run.total}"
        error = _get(result, "error", default=None)
        if error:
            return "failed", f"printing failed at line {run.acked} of {run.total}: {error}"
        if _get(result, "ok", "completed", default=True) is False:
            return "failed", f"the print stopped at line {run.acked} of {run.total}"
        run.acked = run.total
        return "done", None

    def _progress_cb(self, run: PrintRun):
        def on_progress(acked, *rest):
            if isinstance(acked, dict):
                acked = _get(acked, "acked", "lines_acked", "line", default=run.acked)
            run.acked = int(acked)
            self.recorder.write(run.acked)
        return on_progress

    async def _save_progress(self, run: PrintRun) -> None:
        last = -1
        while True:
            await asyncio.sleep(1.0)
            if run.acked != last:
                last = run.acked
                self.storage.update_job(run.job["id"], last_line=run.acked)
                self.server.events.publish("print_progress", {
                    "id": run.job["id"], "line": run.acked, "total_lines": run.total,
                    "progress": round(run.acked / run.total, 4) if run.total else 0.0,
                    "time_left": run.time_left()})

    def _require_run(self, job_id: str | None = None) -> PrintRun:
        if self.run is None:
            raise conflict("nothing is printing")
        if job_id is not None and self.run.job["id"] != job_id:
            raise conflict(f"job {job_id} is not the one printing")
        return self.run

    async def pause_job(self) -> None:
        run = self._require_run()
        if run.paused_at:
            raise conflict(f"job {run.job['id']} is already paused")
        await self.link.pause()
        run.paused_at = time.time()
        self.server.jobs.set_state(run.job["id"], "paused", last_line=run.acked)

    async def resume_job(self) -> None:
        run = self._require_run()
        if not run.paused_at:
            raise conflict(f"job {run.job['id']} is not paused")
        await self.link.resume()
        run.paused_total += time.time() - run.paused_at
        run.paused_at = None
        self.server.jobs.set_state(run.job["id"], "printing", last_line=run.acked)

    async def cancel_job(self, job_id: str | None = None) -> None:
        run = self._require_run(job_id)
        run.cancel_requested = True
        await self.link.cancel()
        if run.task:
            await asyncio.gather(run.task, return_exceptions=True)

    # -- handlers -------------------------------------------------------------------------
    async def handle_status(self, request: web.Request) -> web.Response:
        return web.json_response(self.status())

    async def handle_pause(self, request: web.Request) -> web.Response:
        await self.pause_job()
        return web.json_response(self.status())

    async def handle_resume(self, request: web.Request) -> web.Response:
        await self.resume_job()
        return web.json_response(self.status())

    async def handle_cancel(self, request: web.Request) -> web.Response:
        await self.cancel_job()
        return web.json_response(self.status())

    async def handle_estop(self, request: web.Request) -> web.Response:
        if self.link is None:
            raise conflict("the printer is not connected")
        if self.run:
            self.run.estop = True
        self.halted = "emergency stop: reconnect (POST /api/printer/connect) once it is safe"
        await self.link.emergency_stop()
        if self.run and self.run.task:
            try:
                await asyncio.wait_for(asyncio.gather(self.run.task, return_exceptions=True), 5)
            except asyncio.TimeoutError:
                self.run.task.cancel()
        self.server.queue.hold("emergency stop")
        return web.json_response(self.status())

    async def handle_connect(self, request: web.Request) -> web.Response:
        if self.run:
            raise conflict("a job is printing: cancel it before reconnecting")
        await self.connect()
        if self.connection != "connected":
            raise ApiError(502, "printer_unreachable", self.connection_error or "cannot connect")
        return web.json_response(self.status())

    async def handle_gcode(self, request: web.Request) -> web.Response:
        from .jobs import json_body
        body = await json_body(request)
        command = body.get("command")
        if not isinstance(command, str) or not command.strip():
            raise bad_request("'command' must be a non-empty string of G-code")
        if self.link is None or self.connection != "connected":
            raise conflict(f"the printer is not connected ({self.connection_error or self.connection})")
        if self.run and not self.run.paused_at:
            raise conflict("a job is printing: pause it before sending console commands")
        lines, _ = gcode_commands(command)
        if not lines:
            raise bad_request("'command' holds only comments")
        replies: list[str] = []
        async with self._console_lock:
            for line in lines:
                self.server.events.publish("console", {"direction": "send", "line": line})
                try:
                    replies += [str(r) for r in await asyncio.wait_for(self.link.command(line), 60)]
                except asyncio.TimeoutError:
                    raise ApiError(504, "printer_timeout", f"no answer to {line!r} in 60 s") from None
        return web.json_response({"command": lines, "response": replies})


def _get(obj: Any, *names: str, default: Any = None) -> Any:
    for name in names:
        if isinstance(obj, dict) and name in obj:
            return obj[name]
        if hasattr(obj, name):
            return getattr(obj, name)
    return default
