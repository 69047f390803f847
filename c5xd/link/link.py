"""``PrinterLink``: one printer, its connection, its job, pause/resume/cancel, and its status.

Job policy sits here; byte I/O is in :mod:`transport`, numbering and acknowledgement in
:mod:`streamer`, the lines a pause sends in :mod:`pause`. The link reconnects by itself: when the
port vanishes the running job ends ``failed`` with the last acknowledged line recorded, and the
link keeps trying to open the port again, every ``reconnect_interval`` seconds, until it is back
(``on_event("reconnected", ...)``) or :meth:`close` is called.
"""
from __future__ import annotations

import asyncio
import time
from typing import Callable, Iterable

from c5xd.printer.gcode import ModalState
from c5xd.link.motion import MotionClock
from c5xd.link.pause import PauseGeometry, pause_moves, resume_moves
from c5xd.link.protocol import clean_line, command_word, parse_position, targets_set_by
from c5xd.link.results import LinkError, StreamResult
from c5xd.link.streamer import Streamer
from c5xd.link.transport import open_transport

HANDSHAKE_TRIES = 5


class PrinterLink:
    def __init__(self, port: str, baud: int = 250000, *, in_flight: int = 4, timeout: float = 10.0,
                 on_line: Callable[[str, str], None] | None = None,
                 on_event: Callable[[str, dict], None] | None = None,
                 pause_geometry: PauseGeometry | None = None, long_timeout: float = 900.0,
                 history: int = 512, reconnect_interval: float = 0.5, reconnect: bool = True,
                 axes: str = "XYZAB", stall_timeout: float = 120.0):
        if in_flight < 1:
            raise ValueError(f"in_flight must be at least 1, got {in_flight}")
        if not timeout > 0:
            raise ValueError(f"timeout must be positive, got {timeout}")
        self.port, self.baud = port, baud
        self.in_flight, self.timeout, self.long_timeout = in_flight, timeout, long_timeout
        self.stall_timeout = stall_timeout   # no line accepted this long: busy/wait or not, fail
        self.history = history
        self.on_line = on_line
        self.on_event = on_event or (lambda name, data: None)
        self.pause_geometry = pause_geometry or PauseGeometry()
        self.reconnect_interval = reconnect_interval
        self.reconnect = reconnect
        self.axes = axes.upper()      # the machine's axis letters, linear then rotary (no E)
        self._streamer: Streamer | None = None
        self._supervisor: asyncio.Task | None = None
        self._closing = False
        self._state = "disconnected"
        self._temperatures: dict = {}
        self._position: dict = {}
        self._saved: ModalState | None = None
        self._action_task: asyncio.Task | None = None
        self._job_lines = 0
        self._progress = (None, 0)
        self.last_result: StreamResult | None = None
        self.disconnect_reason: str | None = None

    # ---- connection ------------------------------------------------------------------------
    async def connect(self) -> None:
        """Open the port and agree on line numbers; raises LinkError when the printer is not there."""
        self._closing = False
        await self._open()
        if self._supervisor is None or self._supervisor.done():
            self._supervisor = asyncio.create_task(self._supervise(), name="c5xd-link-supervisor")

    async def _open(self) -> None:
        try:
            source, writer = await open_transport(self.port, self.baud)
        except OSError as exc:
            raise LinkError(str(exc)) from None
        streamer = Streamer(source, writer, window=self.in_flight, timeout=self.timeout,
                            long_timeout=self.long_timeout, history=self.history,
                            on_response=self._on_response, on_line=self.on_line,
                            on_pause_request=self._on_pause_request, axes=self.axes,
                            stall_timeout=self.stall_timeout, on_health=self._on_health)
        streamer.start()
        for attempt in range(HANDSHAKE_TRIES):      # boot banners may come first: try again
            try:
                await asyncio.wait_for(streamer.command("M110 N0", numbered=False),
                                       timeout=min(2.0, self.timeout))
                break
            except (asyncio.TimeoutError, LinkError):
                if not streamer.alive or attempt == HANDSHAKE_TRIES - 1:
                    await streamer.close()
                    raise LinkError(f"no answer from a printer on {self.port}") from None
        self._streamer = streamer
        self._state = "idle"
        self.disconnect_reason = None
        self.on_event("connected", {"port": self.port})

    async def _supervise(self) -> None:
        while not self._closing:
            streamer = self._streamer
            if streamer is not None:
                reason = await asyncio.shield(streamer.closed)
                if self._closing:
                    return
                await streamer.close(reason)
                self._streamer = None
                self._state = "disconnected"
                self.disconnect_reason = reason
                self.on_event("disconnected", {"reason": reason})
            if not self.reconnect:
                return
            await asyncio.sleep(self.reconnect_interval)
            try:
                await self._open()
                self.on_event("reconnected", {"port": self.port})
            except LinkError:
                continue

    async def close(self) -> None:
        self._closing = True
        if self._supervisor is not None:
            self._supervisor.cancel()
            try:
                await self._supervisor
            except (asyncio.CancelledError, Exception):
                pass
            self._supervisor = None
        if self._streamer is not None:
            await self._streamer.close()
            self._streamer = None
        self._state = "disconnected"

    async def wait_connected(self, timeout: float) -> None:
        end = time.monotonic() + timeout
        while self._streamer is None or self._state == "disconnected":
            if time.monotonic() > end:
                raise LinkError(f"printer on {self.port} did not come back within {timeout} s")
            await asyncio.sleep(0.05)

    def _live(self) -> Streamer:
        if self._streamer is None or not self._streamer.alive:
            raise LinkError(f"printer not connected on {self.port}"
                            + (f" ({self.disconnect_reason})" if self.disconnect_reason else ""))
        return self._streamer

    # ---- commands and jobs -----------------------------------------------------------------
    async def command(self, command: str) -> list[str]:
        """Send one console command; its response lines (the ``ok`` line last)."""
        line = clean_line(command)
        if not line:
            raise LinkError(f"nothing to send in {command!r}")
        if command_word(line) == "M112":
            await self.emergency_stop()
            return []
        return await self._command(self._live(), line)

    async def _command(self, streamer: Streamer, line: str) -> list[str]:
        """One command outside the job, the heater targets it set noted once it is acknowledged
        (heaters the firmware's reports have named only: "M104 T2" on a board without a T2
        is answered with an error, not a heater)."""
        out = await streamer.command(line)
        for name, target in targets_set_by(line, self._temperatures).items():
            if name in self._temperatures:
                self._temperatures[name] = (self._temperatures[name][0], target)
        return out

    async def stream(self, lines: Iterable[str], *, on_progress=None,
                     clock: MotionClock | None = None) -> StreamResult:
        """Stream a job to the end (done, cancelled or failed); one job at a time.

        ``clock`` (c5xd/link/motion.py) keeps the planned motion sent ahead of the machine
        under its ``ahead`` seconds, so a pause or a cancel waits that long at most (plus the
        move under way)."""
        streamer = self._live()
        if streamer.job_active:
            raise LinkError("a job is already streaming")
        if getattr(lines, "cleaned", False):   # (index, command) pairs read from disk as needed
            commands = lines
        else:
            commands = []
            for i, raw in enumerate(lines):
                c = clean_line(raw)
                if c:
                    commands.append((i, c))
                if i % 20000 == 19999:       # a big file: let the loop breathe while we read it
                    await asyncio.sleep(0)
        self._job_lines = len(commands)

        def progress(index, total):
            self._progress = (index, total)
            if on_progress is not None:
                on_progress(index, total)

        self._state = "printing"
        self._saved = None
        self.on_event("job_started", {"lines": len(commands)})
        try:
            result = await streamer.run_job(commands, progress, clock=clock)
        finally:
            if self._state in ("printing", "paused", "pausing", "cancelling"):
                self._state = "idle" if streamer.alive else "disconnected"
        self.last_result = result
        self.on_event("job_finished", result.as_dict())
        return result

    async def pause(self) -> None:
        """Stop at a line boundary, save the state, retract, lift clear (and park)."""
        streamer = self._live()
        if self._state == "paused":
            return
        if not streamer.job_active or self._state != "printing":
            raise LinkError(f"nothing to pause (printer is {self._state})")
        self._state = "pausing"
        streamer.hold(True)
        try:
            await streamer.settle()
            if not streamer.job_active:      # the job ended while we waited: nothing to pause
                self._state = "idle"
                return
            await streamer.command("M400")
            report = await streamer.command("M114")
            saved = streamer.state.copy()
            saved.fill_unknown(_position_in(report))
            missing = [a for a, v in saved.position.items() if v is None]
            if missing:
                raise LinkError(f"the position of {' '.join(missing)} is not known "
                                "(not in the firmware's M114 report)")
            for line in pause_moves(saved, self.pause_geometry):
                await self._command(streamer, line)
            await streamer.settle()
        except LinkError:
            # a pause that cannot be done leaves the print running, never held
            self._state = "printing" if streamer.alive else "disconnected"
            if streamer.alive and streamer.job_active:
                streamer.hold(False)
            raise
        self._saved = saved
        self._state = "paused"
        self.on_event("paused", {"position": dict(saved.position)})

    async def resume(self) -> None:
        """Return to the saved state in a safe order and carry on streaming."""
        streamer = self._live()
        if self._state != "paused" or self._saved is None:
            raise LinkError(f"nothing to resume (printer is {self._state})")
        self._state = "resuming"
        current = streamer.state.copy()
        targets = {k: v[1] for k, v in self._temperatures.items() if v[1] is not None}
        for line in resume_moves(self._saved, self.pause_geometry, current=current,
                                 heater_targets=targets or None):
            await self._command(streamer, line)
        await streamer.settle()
        self._saved = None
        self._state = "printing"
        streamer.hold(False)
        self.on_event("resumed", {})

    async def cancel(self, end_script_lines=None, *, before: Iterable[str] = ()) -> None:
        """Stop the job (its unsent lines are dropped) and run the machine's stop lines.

        ``before`` goes out at once (heaters off); ``end_script_lines`` is a list of lines, or a
        callable given the machine's position once the moves already accepted have run (after
        ``M400``/``M114``), so the lift can be computed from where the nozzle really is.
        """
        streamer = self._live()
        if not streamer.job_active:
            raise LinkError(f"nothing to cancel (printer is {self._state})")
        self._state = "cancelling"
        streamer.hold(True)
        streamer.end_job("cancelled", "cancelled by request")
        try:
            for line in _cleaned(before):
                await self._command(streamer, line)
            if callable(end_script_lines):
                await streamer.command("M400")
                position = _position_in(await streamer.command("M114"))
                end_script_lines = end_script_lines(position)
            for line in _cleaned(end_script_lines or ()):
                await self._command(streamer, line)
        finally:
            self._saved = None
            self._state = "idle" if streamer.alive else "disconnected"

    async def emergency_stop(self) -> None:
        """M112, out of band: not numbered, not queued behind anything."""
        self.emergency_stop_now()

    def emergency_stop_now(self) -> None:
        """:meth:`emergency_stop` as a plain call (from a callback: no task to wait for)."""
        streamer = self._live()
        streamer.send_now("M112")
        streamer.end_job("cancelled", "emergency stop (M112)")
        self._state = "halted"
        self.on_event("emergency_stop", {})

    # ---- status ------------------------------------------------------------------------------
    @property
    def responsive(self) -> bool:
        """The firmware answers (False since a line went unanswered past a timeout)."""
        s = self._streamer
        return s is not None and s.alive and s.responsive

    def _on_health(self, responsive: bool, reason: str | None) -> None:
        self.on_event("responsive" if responsive else "unresponsive", {"reason": reason})

    @property
    def temperatures(self) -> dict:
        """{firmware name: (actual, target)}: the heaters alone, without the rest of status."""
        return dict(self._temperatures)   # one C-level copy: read from other threads too

    @property
    def status(self) -> dict:
        s = self._streamer
        temperatures = dict(self._temperatures)   # one C-level copy: read from other threads too
        return {
            "connected": s is not None and s.alive,
            "responsive": s is not None and s.alive and s.responsive,
            "unresponsive_reason": s.unresponsive_reason if s is not None else None,
            "port": self.port,
            "state": self._state,
            "temperatures": {k: {"actual": v[0], "target": v[1]} for k, v in temperatures.items()},
            "position": dict(self._position),
            "lines": {"sent": (s.next_number - 1) if s else 0, "acked": s.frontier if s else 0,
                      "resends": s.resends if s else 0},
            "job": {"lines": self._job_lines, "last_acked_line": self._progress[0]},
            # where a pause left the job (the state resume returns to), while paused
            "saved_position": dict(self._saved.position) if self._saved is not None else None,
            "disconnect_reason": self.disconnect_reason,
        }

    def _on_response(self, r) -> None:
        if r.temperatures:
            self._temperatures.update(r.temperatures)
        if r.position:
            self._position = {k: v for k, v in r.position.items() if len(k) == 1}
        if r.kind == "error" and not r.recoverable and "halt" in r.text.lower():
            self._state = "halted"
        if r.kind == "action":
            self._on_action(r.action or "")
        if r.kind == "start":
            self.on_event("printer_reset", {"text": r.text})

    def _on_action(self, action: str) -> None:
        name = action.split(None, 1)[0].lower() if action else ""
        self.on_event("action", {"action": action})
        handlers = {"pause": self.pause, "paused": self.pause, "resume": self.resume,
                    "resumed": self.resume, "cancel": self.cancel}
        if name in handlers:
            self._background(handlers[name]())

    def _on_pause_request(self, why: str) -> None:
        self.on_event("pause_requested", {"why": why})
        self._background(self.pause())

    def _background(self, coro) -> None:
        """Run a pause/resume/cancel the firmware or the file asked for; report its failure."""
        task = asyncio.get_running_loop().create_task(coro)

        def done(t: asyncio.Task) -> None:
            if not t.cancelled() and t.exception() is not None:
                self.on_event("action_failed", {"error": str(t.exception())})

        task.add_done_callback(done)
        self._action_task = task


def _cleaned(lines: Iterable[str]) -> list[str]:
    return [c for c in (clean_line(raw) for raw in lines) if c]


def _position_in(lines: list[str]) -> dict:
    for line in lines:
        pos = parse_position(line)
        if pos:
            return pos
    return {}
