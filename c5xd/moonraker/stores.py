"""``server.temperature_store`` and ``server.gcode_store``, and the console feed
``notify_gcode_response``: what a front end draws its temperature graph and its console from
when it opens.

Temperatures come from the daemon's own heater history (c5xd/printer/heaters.py: 10 minutes, a
sample every 2 s; Moonraker keeps 20 minutes at 1 s), given one a second as Moonraker's store
has them (each sample held until the next), named as Klipper names the heaters; a sample where
the printer did not report a heater is 0. The G-code store is the console's
traffic typed at any door (c5xd/printer/console.py's ``user`` lines: the commands and the
firmware's answers), the last ``GCODE_STORE`` of them, not a job's lines.
"""
from __future__ import annotations

import asyncio
import time
from collections import deque
from typing import TYPE_CHECKING, Any

import numpy as np

from .objects import heater_object
from .rpc import invalid_params, notification

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from .rpc import Registry
    from .websocket import Websockets

GCODE_STORE = 1000    # Moonraker's default gcode_store_size


def _per_second(times: list[float], now: float) -> np.ndarray:
    """Indexes into the history's samples giving one a second, the newest last, as Moonraker's
    store has them: Fluidd and Mainsail draw the store on a 1 Hz timeline ending now (Fluidd's
    charts/thermal-history.ts), so a sample every 2 s drawn as is would be a history twice as
    fast. Each second takes the last sample at or before it (a heater's reading holds until
    the next); the seconds before the first sample are left out."""
    if not times:
        return np.zeros(0, dtype=np.int64)
    t = np.asarray(times, dtype=float)
    seconds = np.arange(np.floor(now - t[0]), -1, -1)
    at = np.searchsorted(t, now - seconds, side="right") - 1
    return at[at >= 0]


class Stores:
    def __init__(self, server: "Daemon", rpc: "Registry", websockets: "Websockets"):
        self.server = server
        self.websockets = websockets
        self.gcode: deque[dict] = deque(maxlen=GCODE_STORE)
        self._task: asyncio.Task | None = None
        rpc.method("server.temperature_store", self.temperature_store,
                   ("GET", "/server/temperature_store"),
                   summary="every heater's temperatures and targets, the last 10 minutes",
                   params={"include_monitors": "ignored: c5xd has no temperature monitors"})
        rpc.method("server.gcode_store", self.gcode_store, ("GET", "/server/gcode_store"),
                   summary="the console's last commands and answers",
                   params={"count": {"type": "integer", "minimum": 1,
                                     "description": "at most this many, the newest"}})

    async def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._follow_console())

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()

    async def temperature_store(self, params: dict, conn: Any) -> dict:
        from c5xd.printer.heaters import Heaters
        history = self.server.lookup(Heaters).history.describe()
        tools = {h.name: h.tool for h in self.server.machine.heaters}
        pick = _per_second(history["time"], history["now"])
        out = {}
        for name, series in history["heaters"].items():
            if name not in tools:
                continue
            actual = np.array([v or 0.0 for v in series["actual"]], dtype=float)[pick]
            target = np.array([v or 0.0 for v in series["target"]], dtype=float)[pick]
            out[heater_object(tools[name])] = {
                "temperatures": actual.tolist(), "targets": target.tolist(),
                "powers": [0.0] * len(pick)}
        return out

    async def gcode_store(self, params: dict, conn: Any) -> dict:
        count = params.get("count")
        lines = list(self.gcode)
        if count is not None:
            try:
                count = int(count)
            except (TypeError, ValueError):
                count = 0
            if count < 1:
                raise invalid_params(f"count must be a whole number from 1 (got {params['count']!r})")
            lines = lines[-count:]
        return {"gcode_store": lines}

    async def _follow_console(self) -> None:
        sub = self.server.events.subscribe({"console_lines"})
        try:
            while (event := await sub.queue.get()) is not None:
                for direction, source, line in event["data"]["lines"]:
                    if source != "user":
                        continue
                    kind = "command" if direction == "send" else "response"
                    self.gcode.append({"message": line, "time": time.time(), "type": kind})
                    if kind == "response":
                        await self.websockets.broadcast(
                            notification("notify_gcode_response", line))
        finally:
            self.server.events.unsubscribe(sub)
