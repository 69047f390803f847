"""Live notifications: named events published by components, streamed to clients.

Clients subscribe with server-sent events (``GET /api/events``) or a websocket
(``GET /api/websocket``). Each subscriber has a bounded queue; one that cannot keep up loses the
oldest events rather than slowing the daemon (it gets a ``dropped`` count instead).
"""
from __future__ import annotations

import asyncio
import time
from typing import Any

from aiohttp import web

from c5xd.http.finite import finite_dumps
from c5xd.http.openapi import comma_list

EVENT_NAMES = ("job_changed", "job_removed", "queue_changed", "printer_status",
               "slicing_progress", "print_progress", "console", "console_lines",
               "calibration_changed", "calibration_progress", "registration_progress",
               "appkeys_changed", "print_action")


class Subscriber:
    def __init__(self, names: set[str] | None, size: int = 500):
        self.names = names
        self.queue: asyncio.Queue = asyncio.Queue(maxsize=size)
        self.dropped = 0

    def offer(self, event: dict) -> None:
        if self.names and event["event"] not in self.names:
            return
        if self.queue.full():
            self.queue.get_nowait()
            self.dropped += 1
        self.queue.put_nowait(event)


class EventBus:
    def __init__(self):
        self.subscribers: set[Subscriber] = set()
        self.seq = 0
        self._wanted: set[str] = set()
        self._all = False

    def wants(self, name: str) -> bool:
        """Whether any subscriber takes this event (a publisher of thousands a second asks
        before it builds one)."""
        return self._all or name in self._wanted

    def _recount(self) -> None:
        self._all = any(sub.names is None for sub in self.subscribers)
        self._wanted = set().union(*(sub.names for sub in self.subscribers if sub.names))

    def publish(self, name: str, data: Any) -> None:
        self.seq += 1
        if not self.subscribers:
            return
        event = {"event": name, "seq": self.seq, "time": time.time(), "data": data}
        for sub in list(self.subscribers):
            sub.offer(event)

    def subscribe(self, names: set[str] | None = None) -> Subscriber:
        sub = Subscriber(names)
        self.subscribers.add(sub)
        self._recount()
        return sub

    def unsubscribe(self, sub: Subscriber) -> None:
        self.subscribers.discard(sub)
        self._recount()

    def close(self) -> None:
        """End every stream (the daemon is stopping); None is the end-of-stream marker."""
        for sub in list(self.subscribers):
            if sub.queue.full():
                sub.queue.get_nowait()
            sub.queue.put_nowait(None)

    def register(self, server) -> None:
        server.register_endpoint(
            "GET", "/api/events", self.handle_sse, tag="events",
            summary="Live events as server-sent events",
            description="One `event:` per notification; `?events=a,b` filters by name. "
                        f"Names: {', '.join(EVENT_NAMES)}.",
            params={"events": comma_list(EVENT_NAMES, "event names to receive (default all)")},
            response_type="text/event-stream", response_schema={
                "type": "object", "required": ["data"], "properties": {
                    "event": {"type": "string", "enum": list(EVENT_NAMES)},
                    "data": {"type": "string", "contentMediaType": "application/json",
                             "description": "the JSON object {event, seq, time, data}"},
                    "id": {"type": "string"}}})
        server.register_endpoint(
            "GET", "/api/websocket", self.handle_ws, tag="events",
            summary="Live events over a websocket",
            description="Each message is a JSON object {event, seq, time, data}; `?events=a,b` "
                        "filters by name.",
            params={"events": comma_list(EVENT_NAMES, "event names to receive (default all)")},
            response_type="websocket")

    def _names(self, request: web.Request) -> set[str] | None:
        raw = request.query.get("events")
        if not raw:
            return None
        names = {n.strip() for n in raw.split(",") if n.strip()}
        unknown = names - set(EVENT_NAMES)
        if unknown:
            from c5xd.http.errors import bad_request
            raise bad_request(f"unknown event name(s) {', '.join(sorted(unknown))}; "
                              f"known: {', '.join(EVENT_NAMES)}")
        return names

    async def handle_sse(self, request: web.Request) -> web.StreamResponse:
        names = self._names(request)
        resp = web.StreamResponse(headers={"Content-Type": "text/event-stream",
                                           "Cache-Control": "no-cache"})
        await resp.prepare(request)
        sub = self.subscribe(names)
        try:
            await resp.write(b": connected\n\n")
            while True:
                try:
                    event = await asyncio.wait_for(sub.queue.get(), timeout=5)
                except asyncio.TimeoutError:
                    await resp.write(b": keep-alive\n\n")  # also notices a client gone
                    continue
                # Whatever else is waiting goes out in the same write: a console stream at
                # print speed is thousands of lines a second.
                batch = [event]
                while batch[-1] is not None and not sub.queue.empty() and len(batch) < 500:
                    batch.append(sub.queue.get_nowait())
                chunk = "".join(f"event: {e['event']}\nid: {e['seq']}\n"
                                f"data: {finite_dumps({**e, 'dropped': sub.dropped})}\n\n"
                                for e in batch if e is not None)
                if chunk:
                    await resp.write(chunk.encode())
                if batch[-1] is None:
                    break
        except (ConnectionResetError, asyncio.CancelledError):
            pass
        finally:
            self.unsubscribe(sub)
        return resp

    async def handle_ws(self, request: web.Request) -> web.WebSocketResponse:
        names = self._names(request)
        ws = web.WebSocketResponse(heartbeat=20)
        await ws.prepare(request)
        sub = self.subscribe(names)
        reader = asyncio.ensure_future(ws.receive())  # notices the client closing
        try:
            while not ws.closed:
                getter = asyncio.ensure_future(sub.queue.get())
                done, _ = await asyncio.wait({getter, reader}, return_when=asyncio.FIRST_COMPLETED)
                if reader in done:
                    getter.cancel()
                    msg = reader.result()
                    if msg.type in (web.WSMsgType.CLOSE, web.WSMsgType.CLOSING,
                                    web.WSMsgType.CLOSED, web.WSMsgType.ERROR):
                        break
                    reader = asyncio.ensure_future(ws.receive())
                    continue
                if getter.result() is None:
                    break
                await ws.send_str(finite_dumps({**getter.result(), "dropped": sub.dropped}))
        except (ConnectionResetError, asyncio.CancelledError):
            pass
        finally:
            reader.cancel()
            self.unsubscribe(sub)
            await ws.close()
        return ws
