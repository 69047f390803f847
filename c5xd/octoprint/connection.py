"""OctoPrint's ``/api/connection``: the one port c5xd drives, and connect / disconnect.

c5xd's printer port is its config (``printer.port`` or the simulator's pty), so the options
list that one port and baud rate; a connect naming another is refused, as OctoPrint refuses a
port it does not list.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from aiohttp import web

from c5xd.http.errors import ApiError, bad_request
from . import state
from .common import TAG, command, no_content
from .profiles import PROFILE_ID

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from .profiles import PrinterProfile


class ConnectionApi:
    def __init__(self, server: "Daemon", profile: "PrinterProfile"):
        self.server = server
        self.profile = profile
        reg = server.register_endpoint
        reg("GET", "/api/connection", self.handle_get, tag=TAG,
            summary="OctoPrint connection state and options")
        reg("POST", "/api/connection", self.handle_post, tag=TAG, status=204,
            summary="OctoPrint connection command: connect, disconnect")

    def _port(self) -> str:
        printer = self.server.printer
        if self.server.config.simulate:
            return "VIRTUAL" if printer.sim is None else printer.sim.port
        if self.server.config.moonraker is not None:   # Klipper behind Moonraker: its address
            return self.server.config.moonraker.url
        return self.server.config.printer.port

    async def handle_get(self, request: web.Request) -> web.Response:
        printer = self.server.printer
        text = state.printer_state(printer)["text"]
        connected = printer.connection == "connected"
        port, baud = self._port(), self.server.config.printer.baud
        name = self.profile.describe(request)["name"]
        return web.json_response({
            "current": {"state": text if connected or printer.halted else "Closed",
                        "port": port if connected else None,
                        "baudrate": baud if connected else None, "printerProfile": PROFILE_ID},
            "options": {"ports": [port], "baudrates": [baud],
                        "printerProfiles": [{"id": PROFILE_ID, "name": name}],
                        "portPreference": port, "baudratePreference": baud,
                        "printerProfilePreference": PROFILE_ID, "autoconnect": True}})

    async def handle_post(self, request: web.Request) -> web.Response:
        name, body = await command(request, {"connect": [], "disconnect": [], "fake_ack": []})
        printer = self.server.printer
        if name == "disconnect":
            await printer.disconnect()
            return no_content()
        if name == "fake_ack":
            raise bad_request("fake_ack is not supported: c5xd's link recovers lost "
                              "acknowledgements itself (resend window, timeouts)")
        port, baud = body.get("port"), body.get("baudrate")
        if port not in (None, "AUTO", self._port()):
            raise bad_request(f"port is invalid: {port!r} (c5xd drives {self._port()!r}, "
                              f"set by printer.port in its config)")
        if baud not in (None, 0, self.server.config.printer.baud):
            raise bad_request(f"baudrate is invalid: {baud!r} (printer.baud is "
                              f"{self.server.config.printer.baud})")
        if body.get("printerProfile") not in (None, PROFILE_ID):
            raise bad_request(f"printerProfile is invalid: {body['printerProfile']!r}")
        if printer.run:
            raise ApiError(409, "printing", "a job is printing: cancel it before reconnecting")
        await printer.connect()
        if printer.connection != "connected":
            raise ApiError(502, "printer_unreachable", printer.connection_error or "cannot connect")
        return no_content()
