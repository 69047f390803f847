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
from typing import TYPE_CHECKING, Any, Sequence

from aiohttp import web

from .errors import ApiError, bad_request, conflict
from .gcode import commands as gcode_commands
from .gcode_file import GcodeFile

if TYPE_CHECKING:
    from .machine import Machine
    from .server import Server

log = logging.getLogger("c5xd.printer")

LINE_FILE = "printing.line"
_LINE_RECORD = 64  # fixed-size record: "job_id line total" padded, rewritten in place


class LineRecorder:
    """The last acknowledged line of the current print, in a file that outlives the daemon.

    One fixed-size record, "job_id acked total file_line", rewritten in place on every
    acknowledgement (a pwrite, no fsync: it has to survive the daemon, not the machine).
    """

    def __init__(self, path: Path):
        self.path = path
        self.fd: int | None = None

    def open(self, job_id: str, total: int) -> None:
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        self.job_id, self.total = job_id, total
        self.write(0, 0)

    def write(self, acked: int, file_line: int) -> None:
        if self.fd is not None:
            record = f"{self.job_id} {acked} {self.total} {file_line}".ljust(_LINE_RECORD - 1)
            os.pwrite(self.fd, (record + "\n").encode(), 0)

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None

    def read(self, job_id: str) -> tuple[int, int] | None:
        """(acknowledged commands, their last one's line number in the G-code file)."""
        try:
            words = self.path.read_text().split()
        except OSError:
            return None
        if len(words) >= 4 and words[0] == job_id:
            return int(words[1]), int(words[3])
        return None


class PrintRun:
    def __init__(self, job: dict):
        self.job = job
        self.commands: Sequence[tuple[int, str]] = ()   # a GcodeFile once the print starts
        self.acked = 0
        self.started = time.time()
        self.paused_at: float | None = None
        self.paused_total = 0.0
        self.cancel_requested = False
        self.estop = False
        self.task: asyncio.Task | None = None
        # The longest wait between two lines sent while printing: a stalled event loop shows
        # here first (what the firmware sees as a stutter).
        self.streaming = asyncio.Event()  # set once the link has the job (pause/cancel wait)
        self.last_send: float | None = None
        self.last_ok: float | None = None
        self.max_gap = 0.0    # between two lines sent (includes the firmware's own waits)
        self.max_delay = 0.0  # from an "ok" to the next line sent: the host's own reaction
        self.max_gap_at: tuple[int, float] | None = None  # (acked lines, wall time) at the gap

    def note_send(self) -> None:
        now = time.monotonic()
        if self.last_send is not None and not self.paused_at and now - self.last_send > self.max_gap:
            self.max_gap = now - self.last_send
            self.max_gap_at = (self.acked, time.time())
        if self.last_ok is not None and not self.paused_at:
            self.max_delay = max(self.max_delay, now - self.last_ok)
        self.last_send = now
        self.last_ok = None

    def note_ok(self) -> None:
        if self.last_ok is None:
            self.last_ok = time.monotonic()

    def stats(self) -> dict:
        return {"lines": self.total, "acked": self.acked, "seconds": round(self.elapsed(), 2),
                "max_line_gap_ms": round(self.max_gap * 1000, 2),
                "max_line_gap_at": self.max_gap_at,
                "max_send_delay_ms": round(self.max_delay * 1000, 2)}

    @property
    def total(self) -> int:
        return len(self.commands)

    def file_line(self, index: int) -> int:
        return self.commands.file_line(index) if hasattr(self.commands, "file_line") else index + 1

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
        from .console import ConsoleFeed   # every line once, tagged user / job / poll / ...
        self.feed = ConsoleFeed(server.events, printing=lambda: self.run is not None)
        server.bus.subscribe("machine:changed", self._machine_changed)
        reg = server.register_endpoint
        reg("GET", "/api/c5xd/printer", self.handle_status, tag="printer",
            summary="Printer status: connection, state, temperatures, X Y Z A B, current job, "
                    "line, progress, time left",
            description="c5xd's own, richer status. `GET /api/printer` answers in OctoPrint's "
                        "shape for OctoPrint clients.")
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
                  "properties": {"command": {"type": "string", "pattern": "^\\s*[A-Za-z]",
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
            await self.sim.close()
            self.sim = None

    async def _close_link(self) -> None:
        if self.link is not None:
            try:
                await self.link.close()
            except Exception:
                log.exception("closing the link")
            self.link = None

    async def connect(self) -> None:
        try:
            from .link import LinkError, PrinterLink
        except ImportError as exc:
            self._set_connection("error", f"the printer link is not available ({exc})")
            return
        pc = self.config.printer
        port = pc.port
        try:
            if self.config.simulate:
                if self.sim is not None and self.halted:
                    self.sim.reset()  # the simulated board reboots, as a real one is reset
                if self.sim is None:
                    from .sim import start_simulator
                    truth = await asyncio.to_thread(self._sim_truth)
                    self.sim = await start_simulator(dialect=self.config.simulator.dialect,
                                                     sim_speed=self.config.simulator.speed,
                                                     truth=truth, axes=self.machine.letters,
                                                     machine=self.machine.sim_limits(),
                                                     tools=self._sim_tools())
                port = self.sim.port
            await self._close_link()
            self.link = PrinterLink(port, pc.baud, in_flight=pc.in_flight, timeout=pc.timeout,
                                    stall_timeout=pc.stall_timeout,
                                    on_line=self._on_line, on_event=self._on_event,
                                    pause_geometry=self._pause_geometry(),
                                    axes=self.machine.letters)
            await self.link.connect()
        except (LinkError, OSError) as exc:
            log.warning("cannot connect to the printer at %s: %s", port, exc)
            self._set_connection("error", f"cannot connect to {port}: {exc}")
            return
        except Exception as exc:    # never end the connect task silently: status says why
            log.exception("connecting to the printer at %s", port)
            self._set_connection("error", f"cannot connect to {port}: {type(exc).__name__}: {exc}")
            return
        self.halted = None
        self._set_connection("connected", None)
        self.server.bus.emit("printer:ready")

    async def disconnect(self, reason: str = "disconnected by request") -> None:
        """Close the link (and keep it closed until a connect), never under a running job."""
        if self.run:
            raise conflict("a job is printing: cancel it before disconnecting")
        await self._close_link()
        self._set_connection("disconnected", reason)

    # The simulated machine is built "as built": its axes sit a little off the machine config's
    # nominal geometry, so probing finds something to correct, as on a real machine.
    SIM_AS_BUILT = {"c_A": (0.25, 0.35, -0.2), "c_B": (0.3, -0.25, 0.15),
                    "tool_z_error": {1: 0.12}}   # tool 1's tip 0.12 mm higher than configured

    @property
    def machine(self) -> "Machine":
        return self.server.machine

    def _pause_geometry(self):
        return self.machine.pause_geometry()

    def _machine_changed(self) -> None:
        """Calibration moved the axes: pauses from now on clear the part as it really sits."""
        machine = self.machine
        if self.link is not None:
            self.link.pause_geometry = machine.pause_geometry() or self.link.pause_geometry

    def _sim_truth(self):
        return self.machine.truth(self.SIM_AS_BUILT)

    def _sim_tools(self) -> list[int]:
        return [h.tool for h in self.machine.heaters if h.tool is not None]

    def _set_connection(self, state: str, error: str | None) -> None:
        self.connection, self.connection_error = state, error
        self.server.events.publish("printer_status", self.status())

    def _on_line(self, direction: str, text: str) -> None:
        # Every line sent or received; the console shows them live. While a job streams that
        # is thousands a second, so only subscribers asking for "console" pay for them.
        if self.run is not None:
            if direction == "send":
                self.run.note_send()
            elif text.startswith("ok"):
                self.run.note_ok()
        self.feed.line(direction, text)

    def _on_event(self, name: str, data: dict) -> None:
        if name == "disconnected":
            reason = (data or {}).get("reason") or "port closed"
            self._set_connection("disconnected", reason)
            self.server.bus.emit("printer:lost", reason=reason)
        elif name in ("connected", "reconnected"):
            self._set_connection("connected", None)
            self.server.bus.emit("printer:ready")
        elif name == "emergency_stop":
            self.halted = self.halted or "emergency stop"
        elif name == "responsive" and self.run is None:
            self.server.bus.emit("printer:ready")      # it answers again: the queue may go on
        if name in ("paused", "resumed") and self.run:
            self._mirror_pause(name == "paused")
        self.server.events.publish("printer_status", self.status())

    def _mirror_pause(self, paused: bool) -> None:
        """The firmware can pause a job itself (filament runout, an action command)."""
        run = self.run
        if paused and not run.paused_at:
            run.paused_at = time.time()
            self.server.jobs.set_state(run.job["id"], "paused", last_line=run.acked)
        elif not paused and run.paused_at:
            run.paused_total += time.time() - run.paused_at
            run.paused_at = None
            self.server.jobs.set_state(run.job["id"], "printing", last_line=run.acked)

    async def _publish_status(self) -> None:
        """Poll temperatures and position now and then, and tell clients what changed."""
        from .link import LinkError
        last, tick, polled = None, 0, None
        while True:
            await asyncio.sleep(0.5)
            tick += 1
            connected = self.link is not None and self.connection == "connected"
            # a fresh connection is asked at once, so status shows a position from the start
            due = tick % 4 == 0 or polled is not self.link
            if connected and due and not self.halted and not self._console_lock.locked():
                try:
                    await asyncio.wait_for(self.link.command("M105"), 5)
                    await asyncio.wait_for(self.link.command("M114"), 5)
                    polled = self.link
                except (LinkError, asyncio.TimeoutError):
                    pass
            status = self.status()
            snapshot = {k: v for k, v in status.items() if k not in ("time", "link")}
            if snapshot != last:
                last = snapshot
                self.server.events.publish("printer_status", status)

    # -- status ---------------------------------------------------------------------------
    @property
    def current_job_id(self) -> str | None:
        return self.run.job["id"] if self.run else None

    def can_start(self) -> bool:
        """Connected, idle and answering: a hung firmware is not ready, nothing starts into it."""
        if self.link is None or self.connection != "connected" or self.run is not None \
                or self.halted is not None:
            return False
        link = self._link_status()
        return link.get("state") == "idle" and bool(link.get("responsive"))

    def job_progress(self, job_id: str) -> tuple[int, int] | None:
        if self.run and self.run.job["id"] == job_id:
            return self.run.acked, self.run.total
        return None

    def _link_status(self) -> dict:
        return dict(self.link.status) if self.link is not None else {}

    def status(self) -> dict:
        link = self._link_status()
        if self.halted:
            state = "halted"
        elif self.connection != "connected":
            state = "offline"
        elif not link.get("responsive", True):
            state = "unresponsive"
        else:
            state = link.get("state") or "idle"
        position = link.get("position") or {}
        temperatures = link.get("temperatures") or {}
        machine = self.machine
        unresponsive = (f"the firmware does not answer ({link.get('unresponsive_reason')}); "
                        "nothing starts until it does, or reconnect (POST /api/printer/connect)"
                        if state == "unresponsive" else None)
        out: dict[str, Any] = {
            "connection": self.connection,
            "error": self.halted or self.connection_error or unresponsive,
            "state": state, "simulated": self.config.simulate,
            # as the firmware names them (T0, T1, B) ...
            "temperatures": temperatures,
            # ... and as the machine config does: every heater, reported or not
            "heaters": machine.heater_status({k: (v["actual"], v["target"])
                                              for k, v in temperatures.items()}),
            "position": machine.position(position),   # keyed by the configured letters
            "rotary": machine.rotary_status(position),
            "axes": [a.describe() for a in machine.axes],
            "job": None, "time": time.time(),
            "link": {k: link.get(k) for k in ("port", "lines", "disconnect_reason")}}
        if self.run:
            r = self.run
            line = r.file_line(r.acked - 1) if r.acked else 0
            out["job"] = {"id": r.job["id"], "name": r.job["name"], "line": r.acked,
                          "file_line": line, "total_lines": r.total,
                          "progress": round(r.acked / r.total, 4) if r.total else 0.0,
                          "elapsed": round(r.elapsed(), 1), "time_left": r.time_left(),
                          "max_line_gap_ms": round(r.max_gap * 1000, 2),
                          "max_send_delay_ms": round(r.max_delay * 1000, 2),
                          # paused: where the job stopped, by the machine's letters (and E)
                          "paused_at": ({**machine.position(link["saved_position"]),
                                         "E": link["saved_position"].get("E")}
                                        if link.get("saved_position") else None)}
        return out

    def recovered_line(self, job_id: str, default: int) -> tuple[int, int | None]:
        """After a crash: the job's last acknowledged command and its G-code file line."""
        found = self.recorder.read(job_id)
        if found is None or found[0] < default:
            return default, None
        return found

    # -- printing -------------------------------------------------------------------------
    def start_job(self, job: dict) -> None:
        jobs = self.server.jobs
        jobs.set_state(job["id"], "printing", started=time.time(), reason=None, last_line=0)
        self.run = PrintRun(job)
        self.run.task = asyncio.get_running_loop().create_task(self._print(self.run))
        self.server.events.publish("queue_changed", self.server.queue.describe())

    async def _print(self, run: PrintRun) -> None:
        job_id = run.job["id"]
        jobs = self.server.jobs
        final, reason = "failed", None
        saver = result = None
        try:
            from .jobs import FILES
            path = self.storage.job_dir(job_id) / FILES["gcode"]
            # read from disk as it streams (c5xd/gcode_file.py), never held whole in memory
            run.commands = await asyncio.to_thread(GcodeFile.scan, path)
            self.storage.update_job(job_id, total_lines=run.total)
            self.recorder.open(job_id, run.total)
            saver = asyncio.get_running_loop().create_task(self._save_progress(run))
            if run.estop:  # stopped while the file was being read
                final, reason = "failed", "emergency stop before the print started"
                return
            if run.cancel_requested:
                final, reason = "cancelled", "cancelled by request before it started"
                return
            stream = self.link.stream(run.commands, on_progress=self._progress_cb(run))
            # link.stream takes the job before its first await, so waiters see it printing
            run.streaming.set()
            result = await stream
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
            if isinstance(run.commands, GcodeFile):
                run.commands.close()
            self.run = None
            job = self.storage.get_job(job_id)
            if job:
                if result is not None:
                    stats = {**run.stats(), "resends": result.resends, "link_seconds": result.seconds}
                else:
                    stats = run.stats()
                jobs.set_state(job_id, final, reason=reason, last_line=run.acked,
                               total_lines=run.total, report={**(job["report"] or {}), "print": stats})
            self.server.events.publish("printer_status", self.status())
            self.server.bus.emit("print:finished", id=job_id, state=final)

    def _outcome(self, run: PrintRun, result) -> tuple[str, str | None]:
        """The job's final state from the link's StreamResult."""
        if result.last_acked_line is not None:
            run.acked = result.last_acked_line + 1
        where = f"line {run.acked} of {run.total}"
        if run.estop:
            return "failed", f"emergency stop at {where}"
        if result.state == "done":
            run.acked = run.total
            return "done", None
        if result.state == "cancelled" or run.cancel_requested:
            return "cancelled", f"cancelled by request at {where}"
        return "failed", f"printing failed at {where}: {result.reason}"

    def _progress_cb(self, run: PrintRun):
        def on_progress(index: int, total: int) -> None:
            run.acked = index + 1  # the link reports the 0-based index of the last ack
            self.recorder.write(run.acked, run.file_line(index))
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

    async def _require_run(self, job_id: str | None = None) -> PrintRun:
        run = self.run
        if run is None:
            raise conflict("nothing is printing")
        if job_id is not None and run.job["id"] != job_id:
            raise conflict(f"job {job_id} is not the one printing")
        if not run.streaming.is_set() and not run.cancel_requested:
            try:  # the job was just started: its G-code is still being read
                await asyncio.wait_for(run.streaming.wait(), 30)
            except asyncio.TimeoutError:
                raise conflict("the print is still starting; try again") from None
        return run

    async def _link_call(self, what: str, coro) -> None:
        from .link import LinkError
        try:
            await coro
        except LinkError as exc:
            raise conflict(f"cannot {what}: {exc}", "printer_error") from None

    async def pause_job(self) -> None:
        run = await self._require_run()
        if run.paused_at:
            raise conflict(f"job {run.job['id']} is already paused")
        await self._link_call("pause", self.link.pause())
        self._mirror_pause(True)

    async def resume_job(self) -> None:
        run = await self._require_run()
        if not run.paused_at:
            raise conflict(f"job {run.job['id']} is not paused")
        await self._link_call("resume", self.link.resume())
        self._mirror_pause(False)

    async def cancel_job(self, job_id: str | None = None) -> None:
        run = self.run
        if run is not None and not run.streaming.is_set():
            run.cancel_requested = True  # _print sees it before streaming
        run = await self._require_run(job_id)
        run.cancel_requested = True
        if run.streaming.is_set():
            machine = self.machine
            z = machine.linear[2:3] or "Z"
            # heaters off at once, then lift from where the nozzle really is, then the end script
            await self._link_call("cancel", self.link.cancel(
                lambda position: machine.lift_and_end(position.get(z), run.job["name"]),
                before=machine.heaters_off()))
        if run.task:
            await asyncio.gather(run.task, return_exceptions=True)
        self.server.bus.emit("printer:ready")    # the next job waited for the stop lines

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
        run = self.run  # the print may end (and self.run go None) while we wait below
        if run:
            run.estop = True
        self.halted = "emergency stop: reconnect (POST /api/printer/connect) once it is safe"
        await self._link_call("stop", self.link.emergency_stop())
        if run and run.task:
            try:
                await asyncio.wait_for(asyncio.gather(run.task, return_exceptions=True), 5)
            except asyncio.TimeoutError:
                run.task.cancel()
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
        lines, _ = gcode_commands(command)
        if not lines:
            raise bad_request("'command' holds only comments")
        self.check_console()
        return web.json_response({"command": lines, "response": await self.console(lines)})

    def check_console(self) -> None:
        """Console commands go to an idle or paused printer only: mid-print they would land
        between the job's own moves."""
        if self.link is None or self.connection != "connected":
            raise conflict(f"the printer is not connected ({self.connection_error or self.connection})")
        if self.run and not self.run.paused_at:
            raise conflict("a job is printing: pause it before sending console commands")

    async def console(self, lines: list[str]) -> list[str]:
        """Send console lines one by one; the firmware's replies."""
        from .link import LinkError
        self.check_console()
        replies: list[str] = []
        async with self._console_lock, self.feed.user():
            for line in lines:
                self.feed.typed(line)
                try:
                    replies += [str(r) for r in await asyncio.wait_for(self.link.command(line), 60)]
                except asyncio.TimeoutError:
                    raise ApiError(504, "printer_timeout", f"no answer to {line!r} in 60 s") from None
                except LinkError as exc:
                    raise conflict(f"{line!r}: {exc}", "printer_error") from None
        return replies
