"""OctoPrint's push socket (``/sockjs``): what OctoPrint apps watch a print with.

SockJS over a websocket (``/sockjs/<server>/<session>/websocket``: an ``o`` frame, then
``a[{...}]`` message frames and ``h`` heartbeats), and the raw websocket
(``/sockjs/websocket``: one JSON message per frame). The server says ``connected``; the client
authenticates with ``{"auth": "<name>:<session>"}``, the session from a passive
``/api/login``; then it gets ``history`` once and ``current`` (state, job, progress,
temperatures) whenever something changed, at most ``RATE`` times a second and at least every
``KEEPALIVE`` seconds, plus ``event`` messages for the print's life (PrintStarted, PrintPaused,
PrintResumed, PrintDone, PrintFailed, PrintCancelled). A client that the key check would let
through anyway (loopback without auth, a trusted network, a key on the handshake) needs no
``auth``.
"""
from __future__ import annotations

import asyncio
import json
import time
from typing import TYPE_CHECKING

from aiohttp import web

from c5xd import __version__
from . import state
from c5xd.http.finite import finite_dumps
from .common import SERVER_VERSION, TAG

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from .job import JobApi
    from .server_info import ServerInfo

RATE = 2.0          # "current" messages per second, at most
KEEPALIVE = 5.0     # s: a "current" at least this often (temperatures move)
HEARTBEAT = 25.0    # s: SockJS heartbeat frame
# c5xd job state -> OctoPrint event, on entering it
EVENTS = {"printing": "PrintStarted", "paused": "PrintPaused", "done": "PrintDone",
          "failed": "PrintFailed", "cancelled": "PrintCancelled"}


class Push:
    def __init__(self, server: "Daemon", server_info: "ServerInfo", job: "JobApi"):
        self.server = server
        self.server_info = server_info
        self.job = job
        reg = server.register_endpoint
        reg("GET", "/sockjs/{server_id}/{session_id}/websocket", self.handle_sockjs, tag=TAG,
            status=101, summary="OctoPrint push socket (SockJS over a websocket)")
        reg("GET", "/sockjs/websocket", self.handle_raw, tag=TAG, status=101,
            summary="OctoPrint push socket (raw websocket, one JSON message per frame)")

    async def handle_sockjs(self, request: web.Request) -> web.WebSocketResponse:
        return await self._serve(request, sockjs=True)

    async def handle_raw(self, request: web.Request) -> web.WebSocketResponse:
        return await self._serve(request, sockjs=False)

    # -- what is said -----------------------------------------------------------------------
    def connected(self) -> dict:
        return {"connected": {"version": SERVER_VERSION, "display_version": SERVER_VERSION,
                              "branch": None, "plugin_hash": __version__, "config_hash": "",
                              "debug": False, "safe_mode": None, "online": True,
                              "permissions": [], "apikey": None}}

    def current(self) -> dict:
        printer = self.server.printer
        job = self.job.describe()
        now = time.time()
        temps = {k: {"actual": v["actual"], "target": v["target"]}
                 for k, v in state.temperatures(printer).items()}
        z_letter = next((a.letter for a in self.server.machine.axes if a.role == "z"), "Z")
        z = (printer.status().get("position") or {}).get(z_letter)
        return {"state": state.printer_state(printer), "job": job["job"],
                "progress": job["progress"], "currentZ": z, "offsets": {},
                "resends": {"count": 0, "transmitted": 0, "ratio": 0},
                "temps": [{"time": int(now), **temps}], "logs": [], "messages": [],
                "busyFiles": [], "serverTime": now}

    # -- the connection ---------------------------------------------------------------------
    async def _serve(self, request: web.Request, sockjs: bool) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(heartbeat=None if sockjs else 20)
        await ws.prepare(request)
        lock = asyncio.Lock()

        async def send(message: dict) -> None:
            # as OctoPrint's sockjs-tornado frames them: the message object inside the array
            # (its own Python client reads them so, not as JSON strings)
            async with lock:
                await ws.send_str("a" + finite_dumps([message]) if sockjs else finite_dumps(message))

        if sockjs:
            await ws.send_str("o")
        authed = asyncio.Event()
        if self.server.authorizer.decide(request) is None:
            authed.set()  # the key check lets this client through: no auth message needed
        await send(self.connected())
        sub = self.server.events.subscribe({"job_changed", "printer_status", "print_progress"})
        tasks = [asyncio.ensure_future(self._read(ws, sockjs, authed)),
                 asyncio.ensure_future(self._talk(send, sub, authed))]
        if sockjs:
            tasks.append(asyncio.ensure_future(self._heartbeat(ws, lock)))
        try:
            await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for t in tasks:
                t.cancel()
            self.server.events.unsubscribe(sub)
            await ws.close()
        return ws

    async def _read(self, ws: web.WebSocketResponse, sockjs: bool, authed: asyncio.Event) -> None:
        """The client's messages: only ``auth`` (and ``throttle``, ignored) mean anything."""
        async for msg in ws:
            if msg.type != web.WSMsgType.TEXT:
                if msg.type in (web.WSMsgType.CLOSE, web.WSMsgType.ERROR):
                    return
                continue
            try:
                frames = json.loads(msg.data)
                messages = ([json.loads(f) if isinstance(f, str) else f for f in frames]
                            if sockjs and isinstance(frames, list) else [frames])
            except (ValueError, TypeError):
                continue  # not JSON: a SockJS client would not send it; ignore
            for message in messages:
                auth = message.get("auth") if isinstance(message, dict) else None
                if isinstance(auth, str) and ":" in auth:
                    name, _, session = auth.partition(":")
                    if self.server_info.sessions.get(session) == name:
                        authed.set()

    async def _talk(self, send, sub, authed: asyncio.Event) -> None:
        await authed.wait()
        await send({"history": self.current()})
        last, sent_at = None, time.monotonic()
        seen: dict[str, str] = {}  # job id -> its last state, to tell a resume from a start
        while True:
            try:
                event = await asyncio.wait_for(sub.queue.get(), KEEPALIVE)
            except asyncio.TimeoutError:
                event = "tick"
            if event is None:
                return  # the daemon stops
            if isinstance(event, dict) and event["event"] == "job_changed":
                job = event["data"]
                before, seen[job["id"]] = seen.get(job["id"]), job["state"]
                name = EVENTS.get(job["state"]) if before != job["state"] else None
                if name == "PrintStarted" and before == "paused":
                    name = "PrintResumed"
                if name:
                    await send({"event": {"type": name, "payload": self._payload(event["data"])}})
            wait = 1.0 / RATE - (time.monotonic() - sent_at)
            if wait > 0:
                await asyncio.sleep(wait)
            now = self.current()
            same = {k: v for k, v in now.items() if k not in ("temps", "serverTime")}
            if same != last or time.monotonic() - sent_at >= KEEPALIVE:
                await send({"current": now})
                last, sent_at = same, time.monotonic()

    def _payload(self, job: dict) -> dict:
        path = self.job.files.path_of(job)
        name = path.rsplit("/", 1)[-1] if path else job.get("name")
        out = {"name": name, "path": path, "origin": "local", "size": None, "owner": None,
               "user": None}
        if job.get("reason"):
            out["reason"] = job["reason"]
        if job.get("started") and job.get("finished"):
            out["time"] = round(job["finished"] - job["started"], 2)
        return out

    @staticmethod
    async def _heartbeat(ws: web.WebSocketResponse, lock: asyncio.Lock) -> None:
        while True:
            await asyncio.sleep(HEARTBEAT)
            async with lock:
                await ws.send_str("h")
