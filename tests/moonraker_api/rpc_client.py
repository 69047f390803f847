"""A JSON-RPC 2.0 websocket client as Mainsail's (aiohttp): requests by id, batches, and the
notifications kept by method, so a test can wait for one."""
from __future__ import annotations

import asyncio
import itertools
import json
import time

import aiohttp

# What Mainsail sends first (its socket store's identify)
MAINSAIL = {"client_name": "mainsail", "version": "2.14.0", "type": "web",
            "url": "https://github.com/mainsail-crew/mainsail"}


class RpcClient:
    def __init__(self, session: aiohttp.ClientSession, ws: aiohttp.ClientWebSocketResponse):
        self.session, self.ws = session, ws
        self.ids = itertools.count(1)
        self.pending: dict[int, asyncio.Future] = {}
        self.batches: list[asyncio.Future] = []
        self.notifications: list[tuple[float, str, list]] = []
        self.changed = asyncio.Event()
        self.reader = asyncio.ensure_future(self._read())

    @classmethod
    async def connect(cls, url: str) -> "RpcClient":
        session = aiohttp.ClientSession()
        ws = await session.ws_connect(url.replace("http", "ws", 1) + "/websocket")
        return cls(session, ws)

    async def close(self) -> None:
        self.reader.cancel()
        await self.ws.close()
        await self.session.close()

    async def _read(self) -> None:
        async for msg in self.ws:
            if msg.type != aiohttp.WSMsgType.TEXT:
                continue
            obj = json.loads(msg.data)
            if isinstance(obj, list):
                self.batches.pop(0).set_result(obj)
            elif "method" in obj:
                self.notifications.append((time.monotonic(), obj["method"], obj.get("params")))
                self.changed.set()
            elif obj.get("id") in self.pending:   # None: a parse error's answer (raw)
                self.pending.pop(obj.get("id")).set_result(obj)

    async def raw(self, text: str, timeout: float = 30) -> dict:
        """Send text as it is; the answer that has no request id (a parse error's)."""
        fut = self.pending.setdefault(None, asyncio.get_running_loop().create_future())
        await self.ws.send_str(text)
        try:
            return await asyncio.wait_for(fut, timeout)
        finally:
            self.pending.pop(None, None)

    async def request(self, method: str, params=None, timeout: float = 60) -> dict:
        """The whole answer: {"jsonrpc", "id", "result"} or {"jsonrpc", "id", "error"}."""
        req_id = next(self.ids)
        fut = asyncio.get_running_loop().create_future()
        self.pending[req_id] = fut
        body = {"jsonrpc": "2.0", "method": method, "id": req_id}
        if params is not None:
            body["params"] = params
        await self.ws.send_str(json.dumps(body))
        return await asyncio.wait_for(fut, timeout)

    async def call(self, method: str, params=None, timeout: float = 60):
        answer = await self.request(method, params, timeout)
        assert "error" not in answer, f"{method}: {answer['error']}"
        return answer["result"]

    async def call_until(self, method: str, params, until, what: str, timeout: float = 30,
                         interval: float = 0.1):
        """``call``'s result once ``until(result)`` holds (a server filling in after start)."""
        deadline = time.monotonic() + timeout
        while True:
            result = await self.call(method, params)
            if until(result):
                return result
            assert time.monotonic() < deadline, f"{what}: not in {timeout} s (last: {result!r})"
            await asyncio.sleep(interval)

    async def batch(self, calls: list[tuple[str, dict | None]], timeout: float = 30) -> list[dict]:
        body = []
        for method, params in calls:
            item = {"jsonrpc": "2.0", "method": method, "id": next(self.ids)}
            if params is not None:
                item["params"] = params
            body.append(item)
        fut = asyncio.get_running_loop().create_future()
        self.batches.append(fut)
        await self.ws.send_str(json.dumps(body))
        return await asyncio.wait_for(fut, timeout)

    async def wait_notification(self, method: str, test=lambda params: True,
                                timeout: float = 30, since: float = 0.0) -> list:
        """The params of the first ``method`` notification after ``since`` that passes
        ``test``."""
        deadline = time.monotonic() + timeout
        while True:
            for at, name, params in self.notifications:
                if at >= since and name == method and test(params):
                    return params
            left = deadline - time.monotonic()
            if left <= 0:
                seen = sorted({n for _, n, _ in self.notifications})
                raise AssertionError(f"no {method} passing the test in {timeout} s "
                                     f"(seen: {seen})")
            self.changed.clear()
            try:
                await asyncio.wait_for(self.changed.wait(), left)
            except asyncio.TimeoutError:
                pass
