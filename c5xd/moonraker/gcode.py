"""``printer.gcode.script`` and the print controls (pause, resume, cancel, emergency stop).

A script goes through the printer's console (c5xd/printer/printer.py ``console``), the path
every other door's G-code takes: the same line reader, the same refusal mid-print, the same
heater limits. Klipper's own commands (``SET_HEATER_TEMPERATURE`` ...) are not translated yet:
the firmware gets them as typed and says what it makes of them.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

from c5xd.http.errors import conflict
from c5xd.printer.printer import console_lines
from .rpc import RpcError, invalid_params

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from .rpc import Registry


class GcodeApi:
    def __init__(self, server: "Daemon", rpc: "Registry"):
        self.server = server
        rpc.method("printer.gcode.script", self.script, ("POST", "/printer/gcode/script"),
                   summary="run G-code on the console (lines separated by newlines); 'ok'",
                   params={"script": {"type": "string", "pattern": "^\\s*[A-Za-z]",
                                      "description": "G-code, one command a line (also in a "
                                                     "JSON body: {\"script\": ...})"}})
        rpc.method("printer.print.start", self.start, ("POST", "/printer/print/start"),
                   summary="print a file of the gcodes root (its job, or a fresh copy of a "
                           "finished one)",
                   params={"filename": {"type": "string", "pattern": "[^/]", "required": True,
                                        "description": "the file's path in the gcodes root"}})
        rpc.method("printer.print.pause", self.pause, ("POST", "/printer/print/pause"),
                   summary="pause the print")
        rpc.method("printer.print.resume", self.resume, ("POST", "/printer/print/resume"),
                   summary="resume the paused print")
        rpc.method("printer.print.cancel", self.cancel, ("POST", "/printer/print/cancel"),
                   summary="cancel the print")
        rpc.method("printer.emergency_stop", self.estop, ("POST", "/printer/emergency_stop"),
                   summary="halt the firmware at once (M112)")

    async def script(self, params: dict, conn: Any) -> str:
        text = params.get("script")
        if not isinstance(text, str) or not text.strip():
            raise invalid_params("'script' must be a non-empty string of G-code")
        lines = console_lines(text, "'script'")
        if not lines:
            raise invalid_params("'script' holds only comments")
        await self.server.printer.console(lines)
        return "ok"

    async def start(self, params: dict, conn: Any) -> str:
        from .files import octo_files
        path = params.get("filename")
        if not isinstance(path, str) or not path.strip("/"):
            raise invalid_params("'filename' must be a file's path in the gcodes root")
        path = path.strip("/").removeprefix("gcodes/")
        files = octo_files(self.server)
        job = files.current(path)
        if job is None:
            raise RpcError(400, f"File does not exist: gcodes/{path}")   # as Moonraker says it
        printer = self.server.printer
        if printer.run is not None or not printer.can_start():
            raise RpcError(400, "Printer is busy or not ready: a print can start only when it "
                                "is connected and idle")
        await files.select_and_print(job, True)
        return "ok"

    async def pause(self, params: dict, conn: Any) -> str:
        await self.server.printer.pause_job()
        return "ok"

    async def resume(self, params: dict, conn: Any) -> str:
        await self.server.printer.resume_job()
        return "ok"

    async def cancel(self, params: dict, conn: Any) -> str:
        await self.server.printer.cancel_job()
        return "ok"

    async def estop(self, params: dict, conn: Any) -> str:
        printer = self.server.printer
        if printer.link is None:
            raise conflict("the printer is not connected")
        await printer.prints.emergency_stop()
        return "ok"
