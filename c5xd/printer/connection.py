"""The connection part: the printer link on its own thread, the simulator, status polling, and
the printer's connection state (one place).

The link, its transport and the simulator live on a :class:`c5xd.link.thread.LinkThread`; this
part is their narrow, thread-safe face to the daemon's loop: every coroutine here runs the link
call over there and awaits it here, the link's events come back here (``on_event``, on the
daemon's loop), and its lines too, in batches (``on_console``): the daemon's loop takes them
every ``HANDOVER_S``, and before any call's answer or event that follows them, so the console
sees a command's lines before its answer. Handed over line by line, they woke the daemon's loop
for every line of a print, and whenever it runs the link thread's next read or write waits for
the GIL (measured, load 6: each ``os.write`` to the port 42 µs, each wake-up's own socket write
118 µs, in a cycle of 2.2 ms for four lines); the link thread now makes no system call for
them. The wire hook (``listen_wire``) is the exception: it is called on the link thread for
every line sent or received, so a print's timing statistics measure the link, not the daemon's
loop. The status
poll (M105 and M114 every 2 s) runs over there as well, so a busy HTTP loop never delays it.

This part owns the printer's state and is its only writer: the connection's state and error,
a halt (an emergency stop, until a reconnect) and the work under way outside a print (console
commands, a calibration routine), each changed by one method (``connect``, ``disconnect``, and
``halt``, ``console_session``, ``routine_session`` from c5xd/printer/sessions.py, which the
Moonraker connection shares); the rest of the daemon reads them.

Emits ``printer:ready`` (connected and answering, or free again after a console command or a
routine) and ``printer:lost`` on the bus.
"""
from __future__ import annotations

import asyncio
import logging
from collections import deque
from typing import TYPE_CHECKING, Any, Callable

from c5xd.link.thread import LinkThread, to_loop
from c5xd.printer.sessions import PrinterSessions

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

log = logging.getLogger("c5xd.printer.connection")

POLL_PERIOD = 2.0        # s between status polls (M105, M114)
CONSOLE_BACKLOG = 20000  # lines held for the daemon's loop while it is busy
HANDOVER_S = 0.02        # s: the link's lines reach the daemon's loop at most this late


class Connection(PrinterSessions):
    # The simulated machine is built "as built": its axes sit a little off the machine config's
    # nominal geometry, so probing finds something to correct, as on a real machine.
    SIM_AS_BUILT = {"c_A": (0.25, 0.35, -0.2), "c_B": (0.3, -0.25, 0.15),
                    "tool_z_error": {1: 0.12}}   # tool 1's tip 0.12 mm higher than configured

    def __init__(self, server: "Daemon", *, on_event: Callable[[str, dict], None],
                 on_console: Callable[[str, str], None]):
        self.server = server
        self.config = server.config
        self.thread = LinkThread()
        self.link = None
        self.sim = None
        # the printer's state: read anywhere, written here only (c5xd/printer/sessions.py)
        self._init_sessions()
        self._on_wire: Callable[[str, str], None] | None = None   # on the link thread
        self._on_event = on_event
        self._on_console = on_console
        self._lines: deque[tuple[str, str]] = deque(maxlen=CONSOLE_BACKLOG)
        self._main: asyncio.AbstractEventLoop | None = None
        self._hand_over: asyncio.Task | None = None    # on the daemon's loop
        self._poll_task = None          # on the link loop
        self._polled = None

    @property
    def machine(self):
        return self.server.machine

    def listen_wire(self, hook: Callable[[str, str], None] | None) -> None:
        """``hook(direction, text)`` for every line sent or received, on the link thread."""
        self._on_wire = hook

    # -- lifecycle (daemon's loop) --------------------------------------------------------
    async def start(self) -> None:
        self._main = asyncio.get_running_loop()
        self._hand_over = self._main.create_task(self._take_lines())
        self.thread.start()
        await self.thread.call(self._start_poll)

    async def close(self) -> None:
        if self.thread.running:
            try:
                await self._there(self._close_there)
            except Exception:
                log.exception("closing the printer link")
        self.thread.stop()
        if self._hand_over is not None:
            self._hand_over.cancel()
        self._flush_lines()

    async def connect(self) -> None:
        """(Re)open the link (starting the simulator first when it is the printer); the state
        says how it went (``connected``, or ``error`` with the reason)."""
        from c5xd.link import LinkError
        port = self.config.printer.port
        try:
            truth = await asyncio.to_thread(self.machine.truth, self.SIM_AS_BUILT) \
                if self.config.simulate and self.sim is None else None
            port = await self._there(self._connect_there, truth)
        except (LinkError, OSError) as exc:
            log.warning("cannot connect to the printer at %s: %s", port, exc)
            self._set("error", f"cannot connect to {port}: {exc}")
            return
        except Exception as exc:    # never end the connect task silently: status says why
            log.exception("connecting to the printer at %s", port)
            self._set("error", f"cannot connect to {port}: {type(exc).__name__}: {exc}")
            return
        self._halted = None
        self.generation += 1
        self._set("connected", None)
        self.server.bus.emit("printer:ready")

    async def disconnect(self, reason: str) -> None:
        await self._there(self._close_link)
        self._set("disconnected", reason)

    def _set(self, state: str, error: str | None) -> None:
        self._state, self._error = state, error
        self._on_event("connection", {"state": state, "error": error})

    # -- the link's calls (daemon's loop -> link thread) ------------------------------------
    async def _there(self, fn, *args, **kwargs) -> Any:
        """``await fn(...)`` on the link thread; the lines it sent and received are given to the
        console before its answer is seen here (a console command's echo and replies are
        tagged while its window is open)."""
        try:
            return await self.thread.call(fn, *args, **kwargs)
        finally:
            self._flush_lines()

    def _live(self):
        from c5xd.link import LinkError
        if self.link is None:
            raise LinkError("the printer is not connected")
        return self.link

    async def command(self, line: str) -> list[str]:
        return await self._there(self._live().command, line)

    async def stream(self, commands, *, on_progress, on_start=None, clock=None) -> Any:
        """The job streamed to its end; ``on_progress`` is called on the link thread, and so is
        ``on_start``, just before the job's first line can go out. ``clock``: the motion time
        sent ahead (``PrinterLink.stream``)."""
        link = self._live()

        async def there():
            if on_start is not None:
                on_start()
            return await link.stream(commands, on_progress=on_progress, clock=clock)
        return await self._there(there)

    async def pause(self) -> None:
        await self._there(self._live().pause)

    async def resume(self) -> None:
        await self._there(self._live().resume)

    async def cancel(self, end_script_lines=None, *, before=()) -> None:
        """As ``PrinterLink.cancel``; a callable ``end_script_lines`` runs on the link thread."""
        await self._there(self._live().cancel, end_script_lines, before=before)

    async def emergency_stop(self) -> None:
        """M112 at the link loop's next turn, ahead of every line it has yet to send."""
        import concurrent.futures
        link = self._live()
        done: concurrent.futures.Future = concurrent.futures.Future()

        def stop_now() -> None:
            try:
                link.emergency_stop_now()
                done.set_result(None)
            except Exception as exc:
                done.set_exception(exc)
        self.thread.post(stop_now)
        await asyncio.wrap_future(done)

    async def run_on_link(self, routine, **params) -> Any:
        """``await routine(link, **params)`` on the link thread (a calibration's probing: its
        hundreds of commands never cross threads one by one)."""
        return await self._there(routine, self._live(), **params)

    async def place_sim_part(self, vertices, faces) -> bool:
        """The simulated printer only: the part really on its platter (platter frame), which its
        probe touches from now on. False (nothing done) when the printer is a real one."""
        if self.sim is None:
            return False
        from c5xd.sim.geometry import PartMesh
        part = await asyncio.to_thread(PartMesh, vertices, faces)

        async def there():
            self.sim.firmware.truth.part_mesh = part
        await self._there(there)
        return True

    def status(self) -> dict:
        """The link's status (read from this thread: it copies what it reads)."""
        link = self.link
        return dict(link.status) if link is not None else {}

    def temperatures(self) -> dict:
        """The link's heaters alone, {firmware name: (actual, target)} (the history sampler's
        read every 2 s: the whole status is ten times the work for four numbers)."""
        link = self.link
        return link.temperatures if link is not None else {}

    def set_pause_geometry(self, geometry) -> None:
        link = self.link
        if link is not None and geometry is not None:
            link.pause_geometry = geometry     # one attribute: read by the link's next pause

    # -- on the link thread -----------------------------------------------------------------
    async def _connect_there(self, truth) -> str:
        from c5xd.link import PrinterLink
        pc = self.config.printer
        port = pc.port
        if self.config.simulate:
            if self.sim is not None and self.halted:
                self.sim.reset()  # the simulated board reboots, as a real one is reset
            if self.sim is None:
                from c5xd.sim import start_simulator
                machine = self.machine
                self.sim = await start_simulator(
                    dialect=self.config.simulator.dialect, sim_speed=self.config.simulator.speed,
                    truth=truth, axes=machine.letters, machine=machine.sim_limits(),
                    tools=[h.tool for h in machine.heaters if h.tool is not None])
            port = self.sim.port
        await self._close_link()
        self.link = PrinterLink(port, pc.baud, in_flight=pc.in_flight, timeout=pc.timeout,
                                stall_timeout=pc.stall_timeout, on_line=self._line_there,
                                on_event=self._event_there,
                                pause_geometry=self.machine.pause_geometry(),
                                axes=self.machine.letters)
        await self.link.connect()
        return port

    async def _close_link(self) -> None:
        if self.link is not None:
            try:
                await self.link.close()
            except Exception:
                log.exception("closing the link")
            self.link = None

    async def _close_there(self) -> None:
        if self._poll_task is not None:
            self._poll_task.cancel()
        await self._close_link()
        if self.sim is not None:
            await self.sim.close()
            self.sim = None

    async def _start_poll(self) -> None:
        self._poll_task = asyncio.get_running_loop().create_task(self._poll())

    async def _poll(self) -> None:
        """Temperatures and position every POLL_PERIOD (a fresh link at once, so status shows a
        position from the start); not while a console command is under way."""
        from c5xd.link import LinkError
        tick = 0
        while True:
            await asyncio.sleep(0.5)
            tick += 1
            link = self.link
            due = tick % round(POLL_PERIOD / 0.5) == 0 or self._polled is not link
            if link is None or self._state != "connected" or self._halted or self._console \
                    or not due:
                continue
            try:
                await asyncio.wait_for(link.command("M105"), 5)
                await asyncio.wait_for(link.command("M114"), 5)
                self._polled = link
            except (LinkError, asyncio.TimeoutError):
                pass

    def _line_there(self, direction: str, text: str) -> None:
        hook = self._on_wire
        if hook is not None:
            hook(direction, text)
        self._lines.append((direction, text))     # taken by the daemon's loop (HANDOVER_S)

    def _event_there(self, name: str, data: dict) -> None:
        # after the lines that came before it, so the console and the state agree
        to_loop(self._main, self._flush_lines)
        to_loop(self._main, self._event, name, data)

    # -- back on the daemon's loop ------------------------------------------------------------
    async def _take_lines(self) -> None:
        while True:
            await asyncio.sleep(HANDOVER_S)
            if self._lines:
                try:
                    self._flush_lines()
                except Exception:      # the console's problem: the next batch still goes
                    log.exception("handing the link's lines to the console")

    def _flush_lines(self) -> None:
        lines = self._lines
        for _ in range(len(lines)):    # those there now: a stream adds more meanwhile
            direction, text = lines.popleft()
            self._on_console(direction, text)

    def _event(self, name: str, data: dict) -> None:
        if name in ("disconnected", "reconnected", "emergency_stop"):
            self.generation += 1
        if name == "disconnected":
            reason = (data or {}).get("reason") or "port closed"
            self._state, self._error = "disconnected", reason
            self.server.bus.emit("printer:lost", reason=reason)
        elif name in ("connected", "reconnected"):
            self._state, self._error = "connected", None
            self.server.bus.emit("printer:ready")
        elif name == "emergency_stop":
            self._halted = self._halted or "emergency stop"
        elif name == "responsive":
            self.server.bus.emit("printer:ready")      # it answers again: the queue may go on
        self._on_event(name, data)
