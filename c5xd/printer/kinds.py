"""The two kinds of printer connection and what the printer part needs of each.

A printer is a serial port (a line stream with numbered, checksummed lines: the connection in
c5xd/printer/connection.py, prints in c5xd/printer/print_run.py) or a Klipper printer behind
Moonraker (a file uploaded and printed by Klipper from its own disk: c5xd/printer/moonraker/).
The printer part (c5xd/printer/printer.py) and through it the rest of the daemon (queue, jobs,
OctoPrint's API, the dashboard, calibration) see either through these two protocols only; which
one runs is the config's choice (``printer.moonraker``), made once, in ``make``.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, AsyncContextManager, Callable, Protocol

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from c5xd.printer.print_run import LineRecorder, PrintRun


class PrinterConnection(Protocol):
    """The printer outside a print: reaching it, its state, its console, probing on it."""
    link: Any               # None while there is nothing to send to
    sim: Any                # the simulator (serial only; None otherwise)
    state: str              # connected, disconnected, error
    error: str | None
    halted: str | None      # an emergency stop (or Klipper's shutdown) until a reconnect
    busy: str | None        # a console command or a calibration routine under way

    async def start(self) -> None: ...
    async def close(self) -> None: ...
    async def connect(self) -> None: ...
    async def disconnect(self, reason: str) -> None: ...
    def halt(self, reason: str) -> None: ...
    def console_session(self) -> AsyncContextManager: ...
    def routine_session(self, name: str) -> AsyncContextManager: ...
    async def command(self, line: str) -> list[str]: ...
    async def run_on_link(self, routine, **params) -> Any: ...
    def listen_wire(self, hook: Callable[[str, str], None] | None) -> None: ...

    def status(self) -> dict:
        """state (idle, printing, paused), responsive, unresponsive_reason, position and
        saved_position by firmware letters, temperatures by firmware heater names, port,
        lines, disconnect_reason, and ``firmware`` (what the kind adds: Klipper's state)."""

    def temperatures(self) -> dict: ...
    def set_pause_geometry(self, geometry) -> None: ...


class PrintControl(Protocol):
    """One print at a time: start, pause, resume, cancel, emergency stop and its outcome."""
    run: "PrintRun | None"
    cancelling: "PrintRun | None"      # a cancel's stop lines under way (the job has ended)
    recorder: "LineRecorder"
    current_job_id: str | None

    def job_progress(self, job_id: str) -> tuple[int, int] | None: ...
    def recovered_line(self, job_id: str, default: int) -> tuple[int, int | None]: ...
    def reclaim(self, job: dict) -> bool: ...
    def start_job(self, job: dict) -> None: ...
    def mirror_pause(self, paused: bool) -> None: ...
    async def pause_job(self) -> None: ...
    async def resume_job(self) -> None: ...
    async def cancel_job(self, job_id: str | None = None) -> None: ...
    async def emergency_stop(self) -> None: ...
    async def stop(self) -> None: ...


def make(server: "Daemon", *, on_event, on_console,
         publish_status) -> tuple[PrinterConnection, PrintControl]:
    """The configured kind's connection and print control."""
    if server.config.printer.moonraker is not None:
        from c5xd.printer.moonraker.connection import MoonrakerConnection
        from c5xd.printer.moonraker.prints import MoonrakerPrints
        conn = MoonrakerConnection(server, on_event=on_event, on_console=on_console)
        return conn, MoonrakerPrints(server, conn, publish_status=publish_status)
    from c5xd.printer.connection import Connection
    from c5xd.printer.print_run import PrintRunner
    conn = Connection(server, on_event=on_event, on_console=on_console)
    return conn, PrintRunner(server, conn, publish_status=publish_status)
