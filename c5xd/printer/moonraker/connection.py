"""The connection part for a Klipper printer behind Moonraker: the websocket (kept open by
:mod:`.client`), Klipper's readiness, the subscription to its printer objects (:mod:`.objects`)
and the console.

The printer's state has the serial connection's meaning (c5xd/printer/sessions.py):
``connected`` while Moonraker's websocket is open, ``disconnected`` or ``error`` (with the
reason, and that c5xd reconnects by itself) while it is not. Klipper behind it may not be ready
(starting, a config error, shut down, klippy gone): the status then says ``unresponsive`` (or
``halted`` for a shutdown) with Klipper's own message, and nothing starts until Klipper is
``ready``; ``POST /api/printer/connect`` on a shut-down Klipper is ``FIRMWARE_RESTART``.

Console commands are ``printer.gcode.script``; Klipper's replies come as
``notify_gcode_response`` before the call's answer, and are the command's reply lines. Every
line goes to the console feed as a serial link's would (``send``, the replies, ``ok``), so the
console tags them the same way.

Emits ``printer:ready`` (Klipper ready, free again after a console command or a routine, or a
print ended, another client's too: it held the printer) and
``printer:lost`` (Moonraker's websocket closed, or Klipper no longer ready) on the bus.
"""
from __future__ import annotations

import asyncio
import logging
from typing import TYPE_CHECKING, Any, Callable

from c5xd.printer.moonraker.client import AnswerLost, MoonrakerClient, MoonrakerError
from c5xd.printer.moonraker.objects import ACTIVE, KlipperState
from c5xd.printer.sessions import PrinterSessions

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

log = logging.getLogger("c5xd.printer.moonraker")

READY_WAIT_S = 90.0     # a FIRMWARE_RESTART's wait for Klipper to be ready again
CONNECT_WAIT_S = 10.0   # a (re)connect's wait for Moonraker's first answers


class MoonrakerConnection(PrinterSessions):
    sim = None     # no simulator behind Moonraker
    # what a routine touching sideways is refused with (c5xd/printer/moonraker/probing.py)
    no_sideways_touch = ("Klipper has no touch probing along X or Y (its probe, [probe] and "
                         "PROBE, only comes down along Z), so this routine cannot run on a "
                         "Klipper printer")

    def __init__(self, server: "Daemon", *, on_event: Callable[[str, dict], None],
                 on_console: Callable[[str, str], None]):
        self.server = server
        self.config = server.config
        mc = server.config.printer.moonraker
        self.url = mc.url
        self._init_sessions()
        self._on_event, self._on_console = on_event, on_console
        self.klipper = KlipperState([h.firmware for h in server.machine.heaters])
        self.client = MoonrakerClient(mc.url, mc.api_key, on_notify=self._notify,
                                      on_open=self._opened, on_close=self._closed)
        self._task: asyncio.Task | None = None
        self._watchers: list[Callable[[], None]] = []
        self._replies: list[str] | None = None   # a console command's replies, as they come
        self._command_lock = asyncio.Lock()
        self._ready = asyncio.Event()
        self._subscribed = False
        self.klippy_disconnects = 0    # klippy gone and back: a print of ours cannot survive that
        self.shutdown_asked = False    # Klipper shut down, its message not here yet

    @property
    def machine(self):
        return self.server.machine

    @property
    def link(self):
        """What there is to send to: the client while Moonraker is connected."""
        return self.client if self.client.connected else None

    @property
    def halted(self) -> str | None:
        if self._halted:
            return self._halted
        if self.client.connected and self.klipper.klippy == "shutdown":
            return (f"Klipper shut down: {self.klipper.klippy_message or 'no reason given'}; "
                    "restart it (POST /api/printer/connect: FIRMWARE_RESTART) once it is safe")
        return None

    @property
    def ready(self) -> bool:
        return self.client.connected and self._subscribed and self.klipper.klippy == "ready"

    def watch(self, fn: Callable[[], None]) -> None:
        """``fn()`` after every change of Klipper's objects or of the connection (the print
        control follows its print this way)."""
        self._watchers.append(fn)

    def listen_wire(self, hook) -> None:
        """No line stream to time: Klipper reads the file from its own disk."""

    # -- lifecycle ----------------------------------------------------------------------------
    async def start(self) -> None:
        self._set("error", f"connecting to Moonraker at {self.url}")

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
            self._task = None
        await self.client.close()

    async def connect(self) -> None:
        """Keep Moonraker's websocket open (again, after a disconnect); with Klipper shut down
        (or after an emergency stop), restart it (FIRMWARE_RESTART) and wait until it is
        ready. The state says how it went."""
        if self._task is None or self._task.done():
            self._task = asyncio.get_running_loop().create_task(self.client.run())
            # a moment for the first answer, so a reconnect request can say how it went
            deadline = asyncio.get_running_loop().time() + CONNECT_WAIT_S
            while not self.ready and self._task is not None and not self._task.done() and \
                    asyncio.get_running_loop().time() < deadline:
                await asyncio.sleep(0.05)
            return
        if self.client.connected and (self._halted or self.klipper.klippy in ("shutdown", "error")):
            self._halted = None
            self._ready.clear()
            try:
                await self.client.call("printer.firmware_restart", timeout=30)
            except MoonrakerError as exc:
                log.info("FIRMWARE_RESTART: %s", exc)    # klippy restarts and drops the call
            try:
                await asyncio.wait_for(self._ready.wait(), READY_WAIT_S)
            except asyncio.TimeoutError:
                self._changed()

    async def disconnect(self, reason: str) -> None:
        await self.close()
        self._subscribed = False
        self._set("disconnected", reason)

    # -- the websocket's events (daemon's loop) ---------------------------------------------
    async def _opened(self) -> None:
        from c5xd import __version__
        await self.client.call("server.connection.identify", {
            "client_name": "c5xd", "version": str(__version__), "type": "other",
            "url": "https://github.com/c5xd/c5xd",
            **({"api_key": self.client.api_key} if self.client.api_key else {})})
        # Moonraker was away: what happened to the machine meanwhile is not known here
        self.generation += 1
        self._set("connected", None)
        info = await self.client.call("server.info")
        state = info.get("klippy_state", "disconnected")
        self.klipper.reset({"webhooks": {"state": state, "state_message": ""}})
        if state == "ready":
            await self._subscribe()
        else:
            self._changed()
        log.info("connected to Moonraker at %s (Klipper %s)", self.url, state)

    async def _subscribe(self) -> None:
        result = await self.client.call("printer.objects.subscribe",
                                        {"objects": self.klipper.subscription()})
        self.klipper.reset(result.get("status") or {})
        self._subscribed = True
        if self.klipper.klippy == "ready":
            self._ready.set()
            if not self.busy:
                self.server.bus.emit("printer:ready")
        self._changed()

    def _closed(self, reason: str) -> None:
        was = self._subscribed or self._state == "connected"
        self._subscribed = False
        self._ready.clear()
        self._set("disconnected" if was else "error", f"{reason}; c5xd reconnects by itself")
        if was:
            self.server.bus.emit("printer:lost", reason=reason)
        self._changed()

    def _notify(self, method: str, params: list) -> None:
        if method == "notify_status_update" and params:
            was = self.klipper.print_state in ACTIVE
            self.klipper.update(params[0])
            self._changed()
            if was and self.klipper.print_state not in ACTIVE and self.ready and not self.busy:
                # a print ended (another client's too, which held the printer): the queue
                # may go on
                self.server.bus.emit("printer:ready")
        elif method == "notify_gcode_response" and params:
            for line in str(params[0]).splitlines():
                if self._replies is not None:
                    self._replies.append(line)
                self._on_console("recv", line)
        elif method == "notify_klippy_ready":
            self.generation += 1      # a restarted Klipper has lost its homing
            asyncio.get_running_loop().create_task(self._resubscribe())
        elif method in ("notify_klippy_shutdown", "notify_klippy_disconnected"):
            self.generation += 1
            if method == "notify_klippy_disconnected":
                self.klippy_disconnects += 1
                self._subscribed = False
                self.klipper.update({"webhooks": {"state": "disconnected",
                                                  "state_message": "klippy is not connected"}})
            else:
                self.klipper.update({"webhooks": {"state": "shutdown"}})
            self._ready.clear()
            self.server.bus.emit("printer:lost", reason=f"Klipper: {method[13:]}")
            if method == "notify_klippy_shutdown":
                # its message is asked for, not pushed: the print's outcome waits for it
                self.shutdown_asked = True
                asyncio.get_running_loop().create_task(self._refresh("webhooks", "print_stats"))
            self._changed()

    async def _resubscribe(self) -> None:
        try:
            await self._subscribe()
        except MoonrakerError as exc:
            log.warning("subscribing to Klipper's objects: %s", exc)

    async def _refresh(self, *objects: str) -> None:
        try:
            result = await self.client.call("printer.objects.query",
                                            {"objects": {o: None for o in objects}})
            self.klipper.update(result.get("status") or {})
            self._changed()
        except MoonrakerError as exc:
            log.info("asking Klipper for %s: %s", ", ".join(objects), exc)
        finally:
            if self.shutdown_asked:
                self.shutdown_asked = False
                self._changed()

    def _set(self, state: str, error: str | None) -> None:
        self._state, self._error = state, error
        self._on_event("connection", {"state": state, "error": error})

    def _changed(self) -> None:
        for fn in list(self._watchers):
            try:
                fn()
            except Exception:
                log.exception("following Klipper's state")
        self._on_event("klipper", {})

    # -- calls -------------------------------------------------------------------------------
    async def call(self, method: str, params: dict | None = None, timeout: float = 30.0) -> Any:
        return await self.client.call(method, params, timeout)

    async def command(self, line: str) -> list[str]:
        """One console line through ``printer.gcode.script``: Klipper's reply lines (an error
        as Klipper's pty says it, ``!! <message>``). LinkError when it cannot be sent or its
        answer is lost."""
        from c5xd.link import LinkError
        async with self._command_lock:
            self._replies = replies = []
            self._on_console("send", line)
            try:
                await self.client.call("printer.gcode.script", {"script": line}, timeout=3600)
            except AnswerLost as exc:
                raise LinkError(f"{exc} (it may have run)") from None
            except MoonrakerError as exc:
                if exc.code is None or exc.code < 400 or "not connected" in str(exc):
                    raise LinkError(str(exc)) from None
                replies.append(f"!! {exc}")
                self._on_console("recv", f"!! {exc}")
            finally:
                self._replies = None
            self._on_console("recv", "ok")
            return replies

    async def script(self, lines: list[str]) -> list[str]:
        """Lines run as one script (a cancel's heaters off, lift and end script)."""
        return await self.command("\n".join(lines))

    async def run_on_link(self, routine, **params) -> Any:
        """A calibration routine, its probing as Klipper probes (:mod:`.probing`)."""
        from c5xd.printer.moonraker.probing import run_routine
        return await run_routine(self, routine, **params)

    async def upload(self, path, folder: str, name: str) -> dict:
        return await self.client.upload(path, folder, name)

    # -- status --------------------------------------------------------------------------------
    def status(self) -> dict:
        k = self.klipper
        responsive = self.ready
        reason = None
        if self.client.connected and not responsive:
            reason = (f"Klipper is {k.klippy}" + (f": {k.klippy_message}" if k.klippy_message else "")
                      + "; c5xd waits until it is ready")
        return {"state": k.machine_state() if responsive else "idle",
                "responsive": responsive or not self.client.connected,
                "unresponsive_reason": reason, "position": k.position(),
                "temperatures": {n: {"actual": a, "target": t}
                                 for n, (a, t) in k.temperatures().items()},
                "saved_position": None, "port": self.url, "lines": None,
                "disconnect_reason": self._error if self._state != "connected" else None,
                "firmware": {"kind": "klipper", "moonraker": self.url,
                             "moonraker_connected": self.client.connected, **k.describe()}}

    def temperatures(self) -> dict:
        return self.klipper.temperatures()

    def set_pause_geometry(self, geometry) -> None:
        """Klipper pauses with its own PAUSE (and the user's macros): nothing to hand over."""
