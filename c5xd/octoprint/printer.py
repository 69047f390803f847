"""OctoPrint's ``/api/printer`` family: state and heaters, and the commands apps send (heater
targets, jog, home, raw G-code).

Commands become G-code on c5xd's console, so the same rule holds as for c5xd's own console: a
printer that is printing (not paused) takes none (409), since they would land between the
job's moves. OctoPrint answers 204 once a command is queued; here it is sent, and a reply
slower than ``SEND_WAIT`` (an M109 heating up) goes on after the 204.
"""
from __future__ import annotations

import asyncio
import logging
import re
from typing import TYPE_CHECKING

from aiohttp import web

from c5xd.http.errors import bad_request, conflict, not_found
from . import state
from .common import TAG, command, is_true, no_content

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from .profiles import PrinterProfile

log = logging.getLogger("c5xd.octoprint")
SEND_WAIT = 2.0
_TOOL = re.compile(r"^tool(\d+)$")
_NOT_OPERATIONAL = "Printer is not operational"


class PrinterApi:
    def __init__(self, server: "Daemon", profile: "PrinterProfile"):
        self.server = server
        self.profile = profile
        self._sending: set[asyncio.Task] = set()
        reg = server.register_endpoint
        reg("GET", "/api/printer", self.handle_state, tag=TAG,
            params={"exclude": "comma-separated: temperature, sd, state"},
            summary="OctoPrint printer state: state text and flags, temperature per tool and "
                    "bed (409 while not operational)")
        reg("GET", "/api/printer/tool", self.handle_tool_state, tag=TAG,
            summary="OctoPrint tool temperatures")
        reg("POST", "/api/printer/tool", self.handle_tool, tag=TAG, status=204,
            summary="OctoPrint tool command: select, target, extrude, flowrate")
        reg("GET", "/api/printer/bed", self.handle_bed_state, tag=TAG,
            summary="OctoPrint bed temperature")
        reg("POST", "/api/printer/bed", self.handle_bed, tag=TAG, status=204,
            summary="OctoPrint bed command: target")
        reg("POST", "/api/printer/printhead", self.handle_printhead, tag=TAG, status=204,
            summary="OctoPrint print head command: jog, home, feedrate")
        reg("POST", "/api/printer/command", self.handle_command, tag=TAG, status=204,
            summary="OctoPrint: send G-code (command or commands) to the printer")
        reg("GET", "/api/printer/command/custom", self.handle_custom, tag=TAG,
            summary="OctoPrint custom controls (none)")
        reg("GET", "/api/printer/error", self.handle_error, tag=TAG,
            summary="OctoPrint: the last printer error")

    @property
    def printer(self):
        return self.server.printer

    def _require_operational(self) -> None:
        if not state.operational(self.printer):
            raise conflict(_NOT_OPERATIONAL, "not_operational")

    async def stop(self) -> None:
        for task in list(self._sending):
            task.cancel()

    async def send(self, lines: list[str]) -> None:
        """Send G-code on the console; errors within ``SEND_WAIT`` are the caller's answer."""
        await self.printer.console_ready()
        task = asyncio.get_running_loop().create_task(self.printer.console(lines))
        self._sending.add(task)
        task.add_done_callback(self._sent)
        try:
            await asyncio.wait_for(asyncio.shield(task), SEND_WAIT)
        except asyncio.TimeoutError:
            task.late = True  # still going (heating, a long move): OctoPrint queues it too

    def _sent(self, task: asyncio.Task) -> None:
        self._sending.discard(task)
        failed = not task.cancelled() and task.exception() is not None
        if failed and getattr(task, "late", False):  # the client got its 204 already
            log.warning("OctoPrint command failed after its answer: %s", task.exception())

    # -- state ----------------------------------------------------------------------------
    async def handle_state(self, request: web.Request) -> web.Response:
        self._require_operational()
        exclude = {x.strip() for x in request.query.get("exclude", "").split(",")}
        out = {}
        if "temperature" not in exclude:
            temps = state.temperatures(self.printer)
            if not self.profile.heated_bed:
                temps.pop("bed", None)
            out["temperature"] = temps
        if "state" not in exclude:
            out["state"] = state.printer_state(self.printer)
        return web.json_response(out)

    async def handle_tool_state(self, request: web.Request) -> web.Response:
        self._require_operational()
        return web.json_response({k: v for k, v in state.temperatures(self.printer).items()
                                  if k.startswith("tool")})

    async def handle_bed_state(self, request: web.Request) -> web.Response:
        self._require_operational()
        bed = state.temperatures(self.printer).get("bed")
        if not self.profile.heated_bed or bed is None:
            raise conflict("Printer does not have a heated bed", "no_heated_bed")
        return web.json_response({"bed": bed})

    async def handle_error(self, request: web.Request) -> web.Response:
        error = state.printer_state(self.printer)["error"]
        return web.json_response({"error": error or "", "reason": "halted" if error else ""})

    async def handle_custom(self, request: web.Request) -> web.Response:
        return web.json_response({"controls": []})

    # -- commands -------------------------------------------------------------------------
    async def handle_tool(self, request: web.Request) -> web.Response:
        self._require_operational()
        name, body = await command(request, {"select": ["tool"], "target": ["targets"],
                                             "offset": ["offsets"], "extrude": ["amount"],
                                             "flowrate": ["factor"]})
        if name == "select":
            number = _tool_number(body["tool"], "tool")
            lines = [f"T{number}"]
        elif name == "target":
            targets = body["targets"]
            if not isinstance(targets, dict) or not targets:
                raise bad_request("targets must be an object like {\"tool0\": 210}")
            lines = [f"M104 T{_tool_number(tool, 'targets')} S{_number(v, 'targets', 0, 500):g}"
                     for tool, v in targets.items()]
        elif name == "offset":
            raise bad_request("temperature offsets are not supported by c5xd: set the target")
        elif name == "extrude":
            if self.printer.run is not None:
                raise conflict("Printer is currently printing")
            amount = _number(body["amount"], "amount", -1000, 1000)
            speed = body.get("speed") or 300
            lines = ["M83", f"G1 E{amount:g} F{_number(speed, 'speed', 1, 10000):g}", "M82"]
        else:
            lines = [f"M221 S{_number(body['factor'], 'factor', 75, 125):g}"]
        await self.send(lines)
        return no_content()

    async def handle_bed(self, request: web.Request) -> web.Response:
        self._require_operational()
        if not self.profile.heated_bed:
            raise conflict("Printer does not have a heated bed", "no_heated_bed")
        name, body = await command(request, {"target": ["target"], "offset": ["offset"]})
        if name == "offset":
            raise bad_request("temperature offsets are not supported by c5xd: set the target")
        await self.send([f"M140 S{_number(body['target'], 'target', 0, 200):g}"])
        return no_content()

    async def handle_printhead(self, request: web.Request) -> web.Response:
        name, body = await command(request, {"jog": [], "home": ["axes"], "feedrate": ["factor"]})
        if not state.operational(self.printer) or (self.printer.run is not None and name != "feedrate"):
            raise conflict("Printer is not operational or currently printing", "not_operational")
        if name == "jog":
            moves = {a: _number(body[a], a, -1000, 1000) for a in "xyz" if a in body}
            if not moves:
                raise bad_request("jog needs at least one of x, y, z")
            absolute = is_true(body.get("absolute", False))
            speed = body.get("speed")
            feed = f" F{_number(speed, 'speed', 1, 100000):g}" if speed else ""
            words = " ".join(f"{self.profile.letter(a)}{v:g}" for a, v in moves.items())
            lines = [f"G1 {words}{feed}"] if absolute else ["G91", f"G1 {words}{feed}", "G90"]
        elif name == "home":
            axes = body["axes"]
            if not isinstance(axes, list) or not axes or any(a not in ("x", "y", "z") for a in axes):
                raise bad_request("axes must be a list of x, y, z")
            lines = ["G28 " + " ".join(self.profile.letter(a) for a in axes)]
        else:
            lines = [f"M220 S{_number(body['factor'], 'factor', 50, 200):g}"]
        await self.send(lines)
        return no_content()

    async def handle_command(self, request: web.Request) -> web.Response:
        from c5xd.http.bodies import json_body
        from c5xd.printer.printer import console_lines
        self._require_operational()
        body = await json_body(request)
        if "script" in body:
            raise not_found(f"Unknown script {body['script']!r}: c5xd runs no OctoPrint scripts")
        if ("command" in body) == ("commands" in body):
            raise bad_request("Need exactly one of 'command' or 'commands'")
        given = [body["command"]] if "command" in body else body["commands"]
        if not isinstance(given, list) or not all(isinstance(c, str) for c in given):
            raise bad_request("commands must be a list of G-code strings")
        lines = console_lines("\n".join(given), "the commands")
        if not lines:
            raise bad_request("no G-code to send (only comments or blank lines)")
        await self.send(lines)
        return no_content()


def _tool_number(value, what: str) -> int:
    m = _TOOL.match(value) if isinstance(value, str) else None
    if not m:
        raise bad_request(f"{what}: {value!r} is not a tool (tool0, tool1, ...)")
    return int(m.group(1))


def _number(value, what: str, low: float, high: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
        raise bad_request(f"{what} must be a number from {low:g} to {high:g} (got {value!r})")
    return float(value)

