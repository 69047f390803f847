"""A real websocket and HTTP relay between c5xd and Moonraker (aiohttp, on loopback, in a
thread of its own) that loses one answer on purpose: the first ``printer.print.start`` request
is forwarded to Moonraker (``deliver=True``) or dropped (``deliver=False``), and either way the
connection to c5xd is closed before any answer can reach it. After that it relays everything.

Websocket frames from a client are masked, so a byte-level TCP relay could not see which
request is which: this one relays messages."""
from __future__ import annotations

import asyncio
import json
import threading

import aiohttp
from aiohttp import web


class LosingProxy:
    def __init__(self, upstream: str, *, deliver: bool):
        self.upstream, self.deliver = upstream, deliver
        self.lost: dict | None = None      # the request whose answer was lost
        self.url = ""
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        self._ready.wait(10)

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        self._loop.run_until_complete(self._start())
        self._ready.set()
        self._loop.run_forever()

    async def _start(self) -> None:
        self.session = aiohttp.ClientSession()
        app = web.Application(client_max_size=1 << 30)
        app.router.add_get("/websocket", self._ws)
        app.router.add_route("*", "/{tail:.*}", self._http)
        self.runner = web.AppRunner(app)
        await self.runner.setup()
        site = web.TCPSite(self.runner, "127.0.0.1", 0)
        await site.start()
        self.url = f"http://127.0.0.1:{site._server.sockets[0].getsockname()[1]}"

    async def _ws(self, request: web.Request) -> web.WebSocketResponse:
        client = web.WebSocketResponse(max_msg_size=0)
        await client.prepare(request)
        async with self.session.ws_connect(self.upstream + "/websocket", max_msg_size=0) as up:
            async def down():
                async for msg in up:
                    if msg.type == aiohttp.WSMsgType.TEXT and not client.closed:
                        await client.send_str(msg.data)
            relay = asyncio.ensure_future(down())
            try:
                async for msg in client:
                    if msg.type != aiohttp.WSMsgType.TEXT:
                        continue
                    data = json.loads(msg.data)
                    if self.lost is None and data.get("method") == "printer.print.start":
                        self.lost = data
                        if self.deliver:
                            await up.send_str(msg.data)
                        await client.close()     # before Moonraker's answer can come back
                        break
                    await up.send_str(msg.data)
            finally:
                relay.cancel()
        return client

    async def _http(self, request: web.Request) -> web.Response:
        body = await request.read()
        headers = {k: v for k, v in request.headers.items()
                   if k.lower() not in ("host", "content-length", "transfer-encoding")}
        async with self.session.request(request.method, self.upstream + request.path_qs,
                                        data=body, headers=headers) as resp:
            return web.Response(status=resp.status, body=await resp.read(),
                                content_type=resp.content_type)

    def close(self) -> None:
        async def stop():
            await self.runner.cleanup()
            await self.session.close()
        asyncio.run_coroutine_threadsafe(stop(), self._loop).result(10)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(10)
