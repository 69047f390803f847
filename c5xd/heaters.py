"""Heaters: set a configured heater's target, or turn it off, by its configured name.

``POST /api/printer/heaters/{name}`` with ``{"target": 210}`` (0 turns it off) sends the
machine's own command for that heater (``M104 T<n> S<t>`` for a tool, ``M140 S<t>`` for the bed)
through the console, so it is guarded as the console is: refused (409) while a job prints (a
changed temperature mid-print spoils the part; pause it first), refused while the printer is
not connected. The names are the machine config's (``c5xd/machine.py``); the active tool is the
last ``T<n>`` the link sent (``c5xd/console.py``), shown by the printer's status as ``tool``.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from aiohttp import web

from .errors import bad_request, not_found

if TYPE_CHECKING:
    from .server import Server

MAX_TARGET = {"tool": 350.0, "bed": 150.0}   # °C: beyond what any heater here may be asked


class Heaters:
    def __init__(self, server: "Server"):
        self.server = server
        server.register_endpoint(
            "POST", "/api/printer/heaters/{name}", self.handle_set, tag="printer",
            summary="Set a heater's target temperature by its configured name (0: off); "
                    "refused while a job prints",
            body={"application/json": {"schema": {
                "type": "object", "required": ["target"], "additionalProperties": False,
                "properties": {"target": {"type": "number", "minimum": 0, "maximum": 350,
                                          "description": "°C; 0 turns the heater off"}}}}})

    def command(self, name: str, target: float) -> str:
        heaters = {h.name: h for h in self.server.machine.heaters}
        heater = heaters.get(name)
        if heater is None:
            raise not_found(f"no heater {name!r}; this machine's heaters: {', '.join(heaters)}")
        kind = "bed" if heater.tool is None else "tool"
        if isinstance(target, bool) or not isinstance(target, (int, float)) or not \
                0 <= target <= MAX_TARGET[kind]:
            raise bad_request(f"'target' must be a number of °C from 0 to {MAX_TARGET[kind]:g} "
                              f"for {kind} heater {name!r}, got {target!r}")
        value = f"{float(target):g}"
        return f"M140 S{value}" if heater.tool is None else f"M104 T{heater.tool} S{value}"

    async def handle_set(self, request: web.Request) -> web.Response:
        from .jobs import json_body
        body = await json_body(request)
        if set(body) != {"target"}:
            raise bad_request("the body is {\"target\": °C} (0: off), nothing else")
        line = self.command(request.match_info["name"], body["target"])
        printer = self.server.printer
        printer.check_console()   # 409 while printing or not connected: pause it first
        response = await printer.console([line])
        return web.json_response({"command": line, "response": response,
                                  "status": printer.status()})
