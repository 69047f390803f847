"""The printer component: what the HTTP side sees of the printer, over two parts.

* the connection part (:mod:`c5xd.printer.connection`): the link on its own thread, the simulator,
  status polling, the connection state;
* the print-run part (:mod:`c5xd.printer.print_run`): one print, its line recorder, pause, resume,
  cancel, emergency stop and its outcome.

This module holds the printer's endpoints, its status (one dict from both parts and the machine
component), the console and the rule for when a job may start (``can_start``); the rest of the
daemon (queue, jobs, OctoPrint's API) uses this interface and never the link itself.
"""
from __future__ import annotations

import asyncio
import logging
import time
from typing import TYPE_CHECKING, Any

from aiohttp import web

from c5xd.printer.connection import Connection
from c5xd.http.errors import ApiError, bad_request, conflict
from c5xd.printer.gcode import commands as gcode_commands
from c5xd.printer import kinds
from c5xd.printer.print_run import LineRecorder, PrintRun

if TYPE_CHECKING:
    from c5xd.machine.model import Machine
    from c5xd.daemon import Daemon

log = logging.getLogger("c5xd.printer")

# how long a console command waits for a pause on its way: the planned motion ahead (2 s by
# default) and the lift, with room for a slow firmware; after it, the usual 409
PAUSE_SETTLE_S = 30.0


def console_lines(text: str, what: str) -> list[str]:
    """The commands a console request sends, one line each; a line the firmware would read as
    two (a lone carriage return) or not as text is a 400 naming it."""
    try:
        return gcode_commands(text)[0]
    except ValueError as exc:
        raise bad_request(f"{what}: {exc}; send each line as a line of its own",
                          "invalid_gcode") from None


class Printer:
    SIM_AS_BUILT = Connection.SIM_AS_BUILT

    def __init__(self, server: "Daemon"):
        self.server = server
        self.config = server.config
        self.storage = server.storage
        # a serial port or Klipper behind Moonraker: the same two faces (c5xd/printer/kinds.py)
        self.conn, self.prints = kinds.make(server, on_event=self._on_event,
                                            on_console=self._on_console,
                                            publish_status=self.publish_status)
        self._status_task: asyncio.Task | None = None
        self._connect_task: asyncio.Task | None = None
        self._console_lock = asyncio.Lock()
        # when the connection last changed state, by the daemon's clock: a page's "lost since"
        self._conn_seen: tuple[str, float] = (self.conn.state, time.time())
        from c5xd.printer.console import ConsoleFeed
        self.feed = ConsoleFeed(server.events, printing=lambda: self.run is not None,
                                linear=lambda: self.machine.linear,
                                fraction_fans=lambda: self.machine.flavour.name == "rrf")
        # the link's generation the feed's ``commanded`` belongs to: a new one (reconnected,
        # halted) is a firmware that starts afresh
        self._generation = getattr(self.conn, "generation", 0)
        server.bus.subscribe("machine:changed", self._machine_changed)

        reg = server.register_endpoint
        reg("GET", "/api/c5xd/printer", self.handle_status, tag="printer",
            summary="Printer status: connection, state, temperatures, X Y Z A B, current job, "
                    "line, progress, time left",
            description="c5xd's own, richer status. `GET /api/printer` answers in OctoPrint's "
                        "shape for OctoPrint clients.")
        reg("POST", "/api/printer/pause", self.handle_pause, tag="printer", status=202,
            summary="Pause the current print: answered at once, state pausing",
            description="The lines in flight and the planned motion sent ahead "
                        "(printer.motion_ahead seconds, plus the move under way) run first, "
                        "then the nozzle lifts; the printer_status and print_action events "
                        "say when it is paused.")
        reg("POST", "/api/printer/resume", self.handle_resume, tag="printer",
            summary="Resume the paused print")
        reg("POST", "/api/printer/cancel", self.handle_cancel, tag="printer", status=202,
            summary="Cancel the current print: answered at once, state cancelling")
        reg("POST", "/api/printer/emergency_stop", self.handle_estop, tag="printer",
            summary="Emergency stop: halt the firmware at once (M112); the print fails")
        reg("POST", "/api/printer/connect", self.handle_connect, tag="printer",
            summary="(Re)connect to the printer, e.g. after an emergency stop")
        reg("POST", "/api/printer/gcode", self.handle_gcode, tag="printer",
            summary="Send raw G-code (console); answers the firmware's reply lines",
            body={"application/json": {"schema": {"type": "object", "required": ["command"],
                  "properties": {"command": {"type": "string", "pattern": "^\\s*[A-Za-z]",
                                             "description": "one or more lines of G-code"}}}}})


    # -- the parts' state, as the rest of the daemon reads it ----------------------------
    @property
    def machine(self) -> "Machine":
        return self.server.machine

    @property
    def link(self):
        """The link object itself: it lives on the link thread; use ``conn`` to reach it."""
        return self.conn.link

    @property
    def sim(self):
        return self.conn.sim

    @property
    def connection(self) -> str:
        return self.conn.state

    @property
    def connection_error(self) -> str | None:
        return self.conn.error

    @property
    def halted(self) -> str | None:
        return self.conn.halted

    @property
    def run(self) -> PrintRun | None:
        return self.prints.run

    @property
    def recorder(self) -> LineRecorder:
        return self.prints.recorder

    @property
    def current_job_id(self) -> str | None:
        return self.prints.current_job_id

    def job_progress(self, job_id: str) -> tuple[int, int] | None:
        return self.prints.job_progress(job_id)

    def recovered_line(self, job_id: str, default: int) -> tuple[int, int | None]:
        return self.prints.recovered_line(job_id, default)

    def reclaim(self, job: dict) -> bool:
        """A job a stopped daemon left printing: True if its print goes on and is followed
        again (Klipper's, behind Moonraker), False if it ended with the daemon (a serial one)."""
        return self.prints.reclaim(job)

    def start_job(self, job: dict) -> None:
        self.prints.start_job(job)

    async def pause_job(self) -> str:
        """Start a pause: "pausing" at once, ``print_action`` once paused (c5xd/printer/print_run.py)."""
        return await self.prints.pause_job()

    async def resume_job(self) -> None:
        await self.prints.resume_job()

    async def cancel_job(self, job_id: str | None = None) -> str:
        """Start a cancel: "cancelling" at once, ``print_action`` once the stop lines ran."""
        return await self.prints.cancel_job(job_id)

    # -- lifecycle ------------------------------------------------------------------------
    async def start(self) -> None:
        await self.conn.start()
        self._connect_task = asyncio.get_running_loop().create_task(self.connect())
        self._status_task = asyncio.get_running_loop().create_task(self._publish_changes())

    async def stop(self) -> None:
        for task in (self._status_task, self._connect_task):
            if task:
                task.cancel()
        await self.prints.stop()
        await self.conn.close()

    async def connect(self) -> None:
        await self.conn.connect()

    async def disconnect(self, reason: str = "disconnected by request") -> None:
        """Close the link (and keep it closed until a connect), never under a running job."""
        if self.run:
            raise conflict("a job is printing: cancel it before disconnecting")
        await self.conn.disconnect(reason)

    def _machine_changed(self) -> None:
        """Calibration moved the axes: pauses from now on clear the part as it really sits."""
        self.conn.set_pause_geometry(self.machine.pause_geometry())

    # -- events from the connection part (on the daemon's loop) -----------------------------
    def _on_console(self, direction: str, text: str) -> None:
        # Every line sent or received; the console shows them live. While a job streams that
        # is thousands a second, so only subscribers asking for "console" pay for them.
        self.feed.line(direction, text)

    def _on_event(self, name: str, data: dict) -> None:
        self._connection_since()   # every change of the connection's state comes this way
        generation = getattr(self.conn, "generation", 0)
        if generation != self._generation or self.connection != "connected":
            self._generation = generation
            self.feed.forget()
        if name in ("paused", "resumed"):
            self.prints.mirror_pause(name == "paused")
        self.publish_status()

    def publish_status(self) -> None:
        self.server.events.publish("printer_status", self.status())

    async def _publish_changes(self) -> None:
        """Tell clients what changed, twice a second (the poll itself runs on the link thread)."""
        last = None
        while True:
            await asyncio.sleep(0.5)
            status = self.status()
            snapshot = {k: v for k, v in status.items() if k not in ("time", "link")}
            if snapshot != last:
                last = snapshot
                self.server.events.publish("printer_status", status)

    # -- status ---------------------------------------------------------------------------
    def can_start(self) -> bool:
        """Connected, idle and answering, and nothing else under way on the link (a console
        command, a calibration routine): a job started into those would mix its lines with
        theirs; a hung firmware is not ready, nothing starts into it. Nor does a job start
        while a cancel's stop lines (heaters off, the lift, the end script) still go out: the
        cancelled job has ended by then, but its next would home and heat between them (the
        end script's M84 landed in the middle of the next job's start)."""
        if self.link is None or self.connection != "connected" or self.run is not None \
                or self.prints.cancelling is not None \
                or self.halted is not None or self.conn.busy is not None:
            return False
        link = self._link_status()
        return link.get("state") == "idle" and bool(link.get("responsive"))

    def _link_status(self) -> dict:
        return self.conn.status()

    def _connection_since(self) -> float:
        if self._conn_seen[0] != self.connection:
            self._conn_seen = (self.connection, time.time())
        return self._conn_seen[1]

    def heaters(self) -> dict:
        """Every configured heater's {"actual", "target", "tool"}, as status() gives them, read
        without the rest of the status (the heater history's sample)."""
        return self.machine.heater_status(self.conn.temperatures())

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
            run = self.run or self.prints.cancelling
            # asked for, and answered: the link thread gets to it next (a paused print too
            # can be cancelled)
            if run is not None and run.stopping and (
                    state in ("printing", "idle") or run.stopping == "cancelling"):
                state = run.stopping
        position = link.get("position") or {}
        temperatures = link.get("temperatures") or {}
        machine = self.machine
        unresponsive = (f"the firmware does not answer ({link.get('unresponsive_reason')}); "
                        "nothing starts until it does, or reconnect (POST /api/printer/connect)"
                        if state == "unresponsive" else None)
        out: dict[str, Any] = {
            "connection": self.connection,
            "connection_since": round(self._connection_since(), 3),   # epoch s, daemon's clock
            "error": self.halted or self.connection_error or unresponsive,
            "state": state, "simulated": self.config.simulate,
            # as the firmware names them (T0, T1, B) ...
            "temperatures": temperatures,
            # ... and as the machine config does: every heater, reported or not
            "heaters": machine.heater_status({k: (v["actual"], v["target"])
                                              for k, v in temperatures.items()}),
            "position": machine.position(position),   # keyed by the configured letters
            "rotary": machine.rotary_status(position),
            "tool": self.feed.tool,   # the tool in use: the last T<n> sent (c5xd/printer/console.py)
            # what the lines sent have set and no report tells: homed axes, fans, babysteps,
            # the display message, modes, factors (c5xd/printer/console.py)
            "commanded": self.feed.commanded.describe(machine.linear),
            "axes": [a.describe() for a in machine.axes],
            "job": None, "time": time.time(),
            "link": {k: link.get(k) for k in ("port", "lines", "disconnect_reason")},
            # what the connection kind adds: Klipper's own state behind Moonraker (None: serial)
            "firmware": link.get("firmware")}
        if self.run:
            r = self.run
            line = r.file_line(r.acked - 1) if r.acked else 0
            out["job"] = {"id": r.job["id"], "name": r.job["name"], "line": r.acked,
                          "file_line": line, "total_lines": r.total,
                          # progress, time_left, finish_at: the one model (c5xd/printer/progress.py)
                          **self.server.progress.figures(r.job["id"], r.acked, r.total),
                          "elapsed": round(r.elapsed(), 1),
                          "max_line_gap_ms": round(r.max_gap * 1000, 2),
                          "max_send_delay_ms": round(r.max_delay * 1000, 2),
                          # how the last pause or cancel asked for ended (they answer at once)
                          "action": r.last_action,
                          # paused: where the job stopped, by the machine's letters (and E)
                          "paused_at": ({**machine.position(link["saved_position"]),
                                         "E": link["saved_position"].get("E")}
                                        if link.get("saved_position") else None)}
        return out

    # -- handlers -------------------------------------------------------------------------
    async def handle_status(self, request: web.Request) -> web.Response:
        return web.json_response(self.status())

    async def handle_pause(self, request: web.Request) -> web.Response:
        await self.pause_job()
        return web.json_response(self.status(), status=202)

    async def handle_resume(self, request: web.Request) -> web.Response:
        await self.resume_job()
        return web.json_response(self.status())

    async def handle_cancel(self, request: web.Request) -> web.Response:
        await self.cancel_job()
        return web.json_response(self.status(), status=202)

    async def handle_estop(self, request: web.Request) -> web.Response:
        if self.link is None:
            raise conflict("the printer is not connected")
        await self.prints.emergency_stop()
        return web.json_response(self.status())

    async def handle_connect(self, request: web.Request) -> web.Response:
        if self.run:
            raise conflict("a job is printing: cancel it before reconnecting")
        await self.connect()
        if self.connection != "connected":
            raise ApiError(502, "printer_unreachable", self.connection_error or "cannot connect")
        return web.json_response(self.status())

    async def handle_gcode(self, request: web.Request) -> web.Response:
        from c5xd.http.bodies import json_body
        body = await json_body(request)
        command = body.get("command")
        if not isinstance(command, str) or not command.strip():
            raise bad_request("'command' must be a non-empty string of G-code")
        lines = console_lines(command, "'command'")
        if not lines:
            raise bad_request("'command' holds only comments")
        await self.console_ready()
        return web.json_response({"command": lines, "response": await self.console(lines)})

    async def console_ready(self) -> None:
        """check_console, once a pause on its way has landed: OctoPrint's clients show a
        printer "paused" from the pausing flag on (Cura does), so a command typed then waits
        for the moves already planned (printer.motion_ahead) and the lift, not a 409."""
        run = self.run
        if run is not None and run.stopping == "pausing" and run.actions:
            await asyncio.wait(set(run.actions), timeout=PAUSE_SETTLE_S)
        self.check_console()

    def check_console(self) -> None:
        """Console commands go to an idle or paused printer only: mid-print they would land
        between the job's own moves."""
        if self.link is None or self.connection != "connected":
            raise conflict(f"the printer is not connected ({self.connection_error or self.connection})")
        if self.run and not self.run.paused_at:
            raise conflict("a job is printing: pause it before sending console commands")

    async def console(self, lines: list[str]) -> list[str]:
        """Send console lines one by one; the firmware's replies. A line setting a heater above
        the machine's limit is a 400 before any line is sent (every door comes here)."""
        from c5xd.link import LinkError
        for line in lines:
            if (why := self.machine.over_limit(line, self.feed.tool)) is not None:
                raise bad_request(why, "over_limit")
        await self.console_ready()
        replies: list[str] = []
        async with self._console_lock, self.feed.user():
            self.check_console()    # again: a job may have started while this waited its turn
            async with self.conn.console_session():   # the poll waits, no job starts
                for line in lines:
                    self.feed.typed(line)
                    try:
                        replies += [str(r) for r in
                                    await asyncio.wait_for(self.conn.command(line), 60)]
                    except asyncio.TimeoutError:
                        raise ApiError(504, "printer_timeout",
                                       f"no answer to {line!r} in 60 s") from None
                    except LinkError as exc:
                        raise conflict(f"{line!r}: {exc}", "printer_error") from None
        return replies
