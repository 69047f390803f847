"""Heaters: set a configured heater's target, or turn it off, by its configured name.

``POST /api/printer/heaters/{name}`` with ``{"target": 210}`` (0 turns it off) sends the
machine's own command for that heater (``M104 T<n> S<t>`` for a tool, ``M140 S<t>`` for the bed)
through the console, so it is guarded as the console is: refused (409) while a job prints (a
changed temperature mid-print spoils the part; pause it first), refused while the printer is
not connected. The names are the machine config's (``c5xd/machine/model.py``); the active tool is the
last ``T<n>`` the link sent (``c5xd/printer/console.py``), shown by the printer's status as ``tool``.

The daemon keeps the last 10 minutes of every heater's temperature and target itself (a sample
every 2 s, the status poll's period, in a bounded ring): ``GET /api/printer/heaters/history``
gives them, so a dashboard opened or reloaded mid-print draws the whole 10 minutes at once.
"""
from __future__ import annotations

import asyncio
import time
from collections import deque
from typing import TYPE_CHECKING

from aiohttp import web

from c5xd.http.errors import bad_request, not_found

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

HISTORY_S = 600.0    # the graph's window
SAMPLE_S = 2.0       # the status poll's period (c5xd/printer/connection.py): faster samples repeat it


class HeaterHistory:
    """The last ``window`` seconds of every heater, a sample each ``period``: one ring of
    (time, {name: (actual, target)}), bounded by its length, so memory stays the same however
    long the daemon runs."""

    def __init__(self, window: float = HISTORY_S, period: float = SAMPLE_S):
        self.window, self.period = window, period
        self.samples: deque[tuple[float, dict]] = deque(maxlen=int(window / period) + 1)

    def add(self, now: float, heaters: dict) -> None:
        self.samples.append((now, {n: (h["actual"], h["target"]) for n, h in heaters.items()}))

    def describe(self, now: float | None = None) -> dict:
        """Columns, the times shared: {"time": [...], "heaters": {name: {"actual": [...],
        "target": [...]}}} (None where the heater was not reported: the printer was away)."""
        now = time.time() if now is None else now
        kept = [s for s in self.samples if s[0] >= now - self.window]
        names = list(kept[-1][1]) if kept else []
        return {"window_s": self.window, "period_s": self.period, "now": now,
                "time": [round(t, 2) for t, _ in kept],
                "heaters": {n: {"actual": [s.get(n, (None, None))[0] for _, s in kept],
                                "target": [s.get(n, (None, None))[1] for _, s in kept]}
                            for n in names}}


class Heaters:
    def __init__(self, server: "Daemon"):
        self.server = server
        self.history = HeaterHistory()
        self._task: asyncio.Task | None = None
        # the schema's bounds are the machine YAML's, as the handler checks them (the hottest
        # heater's limit for the one endpoint; each heater's own in the description)
        heaters = server.machine.heaters
        hottest = max((h.limit for h in heaters), default=0.0)
        limits = ", ".join(f"{h.name} {h.limit:g}" for h in heaters)
        server.register_endpoint(
            "GET", "/api/printer/heaters/history", self.handle_history, tag="printer",
            summary="Every heater's temperature and target over the last 10 minutes, sampled "
                    "by the daemon every 2 s (for a graph that is whole from the first look)")
        server.register_endpoint(
            # not "history" (its GET, above): that path answers only GET
            "POST", "/api/printer/heaters/{name:(?!history$)[^/]+}", self.handle_set, tag="printer",
            summary="Set a heater's target temperature by its configured name (0: off); "
                    "refused while a job prints",
            body={"application/json": {"schema": {
                "type": "object", "required": ["target"], "additionalProperties": False,
                "properties": {"target": {"type": "number", "minimum": 0, "maximum": hottest,
                                          "description": f"°C; 0 turns the heater off; at most "
                                                         f"the heater's limit ({limits})"}}}}})

    async def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._sample())

    async def stop(self) -> None:
        if self._task:
            self._task.cancel()

    async def _sample(self) -> None:
        while True:
            self.history.add(time.time(), self.server.printer.heaters())
            await asyncio.sleep(self.history.period)

    async def handle_history(self, request: web.Request) -> web.Response:
        return web.json_response(self.history.describe())

    def command(self, name: str, target: float) -> str:
        heaters = {h.name: h for h in self.server.machine.heaters}
        heater = heaters.get(name)
        if heater is None:
            raise not_found(f"no heater {name!r}; this machine's heaters: {', '.join(heaters)}")
        kind = "bed" if heater.tool is None else "tool"
        if isinstance(target, bool) or not isinstance(target, (int, float)) or not \
                0 <= target <= heater.limit:
            raise bad_request(f"'target' must be a number of °C from 0 to {heater.limit:g} "
                              f"for {kind} heater {name!r} (its limit in the machine config), "
                              f"got {target!r}")
        value = f"{float(target):g}"
        return f"M140 S{value}" if heater.tool is None else f"M104 T{heater.tool} S{value}"

    async def handle_set(self, request: web.Request) -> web.Response:
        from c5xd.http.bodies import json_body
        body = await json_body(request)
        if set(body) != {"target"}:
            raise bad_request("the body is {\"target\": °C} (0: off), nothing else")
        line = self.command(request.match_info["name"], body["target"])
        printer = self.server.printer
        await printer.console_ready()   # 409 while printing or not connected: pause it first
        response = await printer.console([line])
        return web.json_response({"command": line, "response": response,
                                  "status": printer.status()})
