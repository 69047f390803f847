"""``printer.gcode.script`` and the print controls (pause, resume, cancel, emergency stop).

A script goes through the printer's console (c5xd/printer/printer.py ``console``), the path
every other door's G-code takes: the same line reader, the same refusal mid-print, the same
heater limits. Klipper's own commands (``SET_HEATER_TEMPERATURE``, ``PAUSE`` ...) are
translated for the machine's firmware or taken as c5xd's own actions (commands.py); what is
refused is said on the console as ``!! why``, as Klipper says its errors, and is the request's
error too.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

from c5xd.http.errors import ApiError, conflict
from c5xd.printer.printer import console_lines
from .commands import Commands, Refused, help_texts
from .rpc import RpcError, invalid_params

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from .objects import PrinterObjects
    from .rpc import Registry


class GcodeApi:
    def __init__(self, server: "Daemon", rpc: "Registry", objects: "PrinterObjects"):
        self.server = server
        self.commands = Commands(server, objects)
        rpc.method("printer.gcode.script", self.script, ("POST", "/printer/gcode/script"),
                   summary="run G-code on the console (lines separated by newlines); 'ok'",
                   params={"script": {"type": "string", "pattern": "^\\s*[A-Za-z]",
                                      "description": "G-code, one command a line (also in a "
                                                     "JSON body: {\"script\": ...})"}})
        rpc.method("printer.gcode.help", self.help, ("GET", "/printer/gcode/help"),
                   summary="the commands a script may hold, with their help")
        rpc.method("printer.firmware_restart", self.restart,
                   ("POST", "/printer/firmware_restart"),
                   summary="reconnect to the printer (after an emergency stop)")
        rpc.method("printer.restart", self.restart, ("POST", "/printer/restart"),
                   summary="reconnect to the printer (after an emergency stop)")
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
        try:
            await self.commands.run(lines)
        except Refused as exc:
            self.server.printer.feed.said(f"!! {exc}")
            raise RpcError(400, str(exc)) from None
        except ApiError as exc:   # the console's checks: said on the console as well
            self.server.printer.feed.said(f"!! {exc.message}")
            raise
        return "ok"

    async def help(self, params: dict, conn: Any) -> dict:
        return help_texts(self.server)

    async def restart(self, params: dict, conn: Any) -> str:
        try:
            await self.commands._firmware_restart()
        except Refused as exc:
            raise RpcError(409, str(exc)) from None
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
        from .history import record_user
        printed, _ = await files.select_and_print(job, True)
        record_user(self.server, printed["id"], conn)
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
