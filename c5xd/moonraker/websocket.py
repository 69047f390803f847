"""Moonraker's ``/websocket``: JSON-RPC 2.0 requests in, answers and notifications out.

Each connection has its own subscription (``printer.objects.subscribe``) and what it was last
sent of it, so ``notify_status_update`` carries only fields that changed, at most every
``STATUS_PERIOD`` (Klipper's own rate). ``notify_proc_stat_update`` goes out every
``PROC_STAT_PERIOD`` whatever happens: Mainsail drops a socket silent for 10 s. Each message
is answered on its own task, as Moonraker does (``on_message`` schedules each): a
``printer.gcode.script`` waiting for a heater holds none of the requests sent after it; the
answers of one batch stay in one list, in its order.
The upgrade request passes the same Origin and Host checks as every other route. The key
check is the upgrade's too, but a browser cannot add a key to it: a socket whose upgrade did
not pass it is opened *unauthenticated*, as Moonraker opens it, and until
``server.connection.identify`` names a valid ``api_key`` (or ``access_token``: the same key,
as ``Authorization: Bearer`` takes it) every other method is refused (``Unauthorized``) and no
notification is sent to it.
"""
from __future__ import annotations

import asyncio
import itertools
import os
import time
from typing import TYPE_CHECKING

from aiohttp import web

from .objects import PrinterObjects, changed, eventtime
from .rpc import TAG, Registry, notification

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

STATUS_PERIOD = 0.25    # s between two status updates at most
PROC_STAT_PERIOD = 1.0  # s: Moonraker's proc_stats rate; the keepalive front ends count on
_ids = itertools.count(int(time.time() * 1000) % 1_000_000_000)


class Connection:
    def __init__(self, ws: web.WebSocketResponse, request: web.Request, authed: bool = True):
        self.ws = ws
        self.request = request     # the upgrade request: who connected, from where
        self.id = next(_ids)
        self.authed = authed      # the upgrade passed the key check, or identify named a key
        from c5xd.http.auth import USER
        self.user: str | None = request.get(USER)   # whom the key acts as (None: no key)
        self.identity: dict | None = None
        self.wanted: dict[str, list[str] | None] = {}
        self.sent: dict[str, dict] = {}
        self._lock = asyncio.Lock()

    def subscribe(self, wanted: dict, status: dict) -> None:
        self.wanted, self.sent = wanted, status

    async def send(self, text: str) -> None:
        async with self._lock:
            if not self.ws.closed:
                await self.ws.send_str(text)


class Websockets:
    def __init__(self, server: "Daemon", rpc: Registry, objects: PrinterObjects):
        self.server = server
        self.rpc = rpc
        self.objects = objects
        self.open: set[Connection] = set()
        self._proc = (time.monotonic(), time.process_time())
        server.register_endpoint("GET", "/websocket", self.handle, tag=TAG, status=101,
                                 response_type="websocket",
                                 summary="Moonraker's websocket: JSON-RPC 2.0 and notifications")

    def count(self) -> int:
        return len(self.open)

    async def broadcast(self, text: str) -> None:
        for conn in list(self.open):
            if not conn.authed:
                continue   # told nothing before it authenticates, as Moonraker does
            try:
                await conn.send(text)
            except ConnectionResetError:
                pass   # closing: its handler ends it

    async def handle(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(heartbeat=None, max_msg_size=4 * 1024 * 1024)
        await ws.prepare(request)
        conn = Connection(ws, request, authed=self.server.authorizer.decide(request) is None)
        self.open.add(conn)
        pusher = asyncio.ensure_future(self._push(conn))
        answering: set[asyncio.Task] = set()
        try:
            async for msg in ws:
                if msg.type == web.WSMsgType.TEXT:
                    task = asyncio.ensure_future(self._answer(conn, msg.data))
                    answering.add(task)
                    task.add_done_callback(answering.discard)
                elif msg.type in (web.WSMsgType.CLOSE, web.WSMsgType.ERROR):
                    break
        except (ConnectionResetError, asyncio.CancelledError):
            pass
        finally:
            pusher.cancel()
            for task in list(answering):
                task.cancel()
            self.open.discard(conn)
            await ws.close()
        return ws

    async def _answer(self, conn: Connection, data: str) -> None:
        try:
            answer = await self.rpc.dispatch(data, conn)
            if answer is not None:
                await conn.send(answer)
        except ConnectionResetError:
            pass   # the client left before its answer

    async def _push(self, conn: Connection) -> None:
        """Status changes (woken by the printer's and the jobs' events, or each period) and
        the proc stats keepalive."""
        sub = self.server.events.subscribe({"printer_status", "job_changed", "print_progress"})
        loop = asyncio.get_running_loop()
        next_stat = loop.time()
        try:
            while not conn.ws.closed:
                now = loop.time()
                if now >= next_stat:
                    if conn.authed:   # a socket not yet authenticated is told nothing
                        await conn.send(notification("notify_proc_stat_update",
                                                     self.proc_stats()))
                    next_stat = now + PROC_STAT_PERIOD
                if conn.wanted:
                    new = self.objects.snapshot(conn.wanted)
                    diff = changed(conn.sent, new)
                    if diff:
                        conn.sent = new
                        await conn.send(notification("notify_status_update", diff, eventtime()))
                try:
                    event = await asyncio.wait_for(sub.queue.get(), max(0.0, next_stat - loop.time()))
                    if event is None:
                        return   # the daemon stops
                except asyncio.TimeoutError:
                    pass
                await asyncio.sleep(STATUS_PERIOD)   # events come in bursts: one update for each
                while not sub.queue.empty():
                    if sub.queue.get_nowait() is None:
                        return
        except ConnectionResetError:
            pass
        finally:
            self.server.events.unsubscribe(sub)

    def proc_stats(self) -> dict:
        """notify_proc_stat_update's params: this process's CPU share since the last one."""
        wall, cpu = time.monotonic(), time.process_time()
        last_wall, last_cpu = self._proc
        self._proc = (wall, cpu)
        usage = round((cpu - last_cpu) / (wall - last_wall) * 100, 2) if wall > last_wall else 0.0
        return {"moonraker_stats": {"time": time.time(), "cpu_usage": usage,
                                    "memory": _rss_kb(), "mem_units": "kB"},
                "cpu_temp": None, "network": {}, "system_cpu_usage": {},
                "system_memory": {}, "websocket_connections": len(self.open)}


def _rss_kb() -> int | None:
    try:
        with open(f"/proc/{os.getpid()}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return None
