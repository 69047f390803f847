"""The printer's state outside a print, as every connection kind keeps it (the serial
connection, c5xd/printer/connection.py, and Moonraker's, c5xd/printer/moonraker/connection.py):
the connection's state and error, a halt (an emergency stop, until a reconnect), and the work
under way outside a print (console commands, a calibration routine), each changed by one
method here; the rest of the daemon reads them."""
from __future__ import annotations

from contextlib import asynccontextmanager


class PrinterSessions:
    server: object      # the daemon (its bus tells the queue when the printer is free)

    def _init_sessions(self) -> None:
        self._state = "disconnected"    # connected, disconnected, error
        self._error: str | None = None
        self._halted: str | None = None  # set by an emergency stop until the link reconnects
        self._console = 0                # console commands under way: the poll waits for them
        self._routine: str | None = None  # a calibration routine under way
        # one more each time the machine may have lost its homing or been handled: a (re)opened
        # link, a reconnect after the port vanished, an emergency stop (what a part's
        # registration is valid for: c5xd/probing/registrations.py)
        self.generation = 0

    @property
    def state(self) -> str:
        return self._state

    @property
    def error(self) -> str | None:
        return self._error

    @property
    def halted(self) -> str | None:
        return self._halted

    @property
    def console_busy(self) -> bool:
        return self._console > 0

    @property
    def busy(self) -> str | None:
        """What holds the printer outside a print (None: nothing): no job starts into it."""
        if self._console:
            return "a console command is running"
        if self._routine is not None:
            return f"calibration {self._routine} is running"
        return None

    def halt(self, reason: str) -> None:
        """An emergency stop: nothing more goes to the firmware until a reconnect."""
        self._halted = reason
        self.generation += 1

    @asynccontextmanager
    async def console_session(self):
        """Around console commands: the status poll waits, no job starts, and the queue hears
        when the printer is free again."""
        self._console += 1
        try:
            yield
        finally:
            self._console -= 1
            if not self.busy:
                self.server.bus.emit("printer:ready")

    @asynccontextmanager
    async def routine_session(self, name: str):
        """Around a calibration routine: no job starts until it ends."""
        if self.busy:
            raise RuntimeError(f"the printer is busy: {self.busy}")
        self._routine = name
        try:
            yield
        finally:
            self._routine = None
            if not self.busy:
                self.server.bus.emit("printer:ready")
