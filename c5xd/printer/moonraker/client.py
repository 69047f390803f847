"""Moonraker's websocket (JSON-RPC 2.0) and its file upload, over aiohttp.

The socket reconnects by itself (``run``); what a call's caller must know is whether its
request can have reached Moonraker: :class:`NotSent` (the socket was down, nothing went out:
safe to try again) and :class:`AnswerLost` (it went out and its answer never came: it may have
run) are different exceptions, because a print start whose answer is lost must not be sent
again (c5xd/printer/moonraker/prints.py).
"""
from __future__ import annotations

import asyncio
import hashlib
import itertools
import json
import logging
from pathlib import Path
from typing import Any, Awaitable, Callable

import aiohttp

log = logging.getLogger("c5xd.printer.moonraker")

# between reconnects: quick at first, then every 2 s (one TCP connect to a host that is up,
# Moonraker restarting on it: from its stop to c5xd resubscribed 8.8-9.0 s with a 5 s step
# here, 6.8 s with this; tests/moonraker, one run each)
RETRY_S = (0.25, 0.5, 1.0, 2.0)
CALL_TIMEOUT = 30.0


class MoonrakerError(Exception):
    """Moonraker (or Klipper behind it) answered with an error; ``code`` is JSON-RPC's."""

    def __init__(self, message: str, code: int | None = None):
        super().__init__(message)
        self.code = code


class NotSent(MoonrakerError):
    """The request did not go out: Moonraker is not connected."""


class AnswerLost(MoonrakerError):
    """The request went out and no answer came (the socket closed, or the time ran out)."""


class MoonrakerClient:
    def __init__(self, url: str, api_key: str | None, *,
                 on_notify: Callable[[str, list], None],
                 on_open: Callable[[], Awaitable[None]],
                 on_close: Callable[[str], None]):
        self.url = url
        self.headers = {"X-Api-Key": api_key} if api_key else {}
        self.api_key = api_key
        self._on_notify, self._on_open, self._on_close = on_notify, on_open, on_close
        self._session: aiohttp.ClientSession | None = None
        self._ws: aiohttp.ClientWebSocketResponse | None = None
        self._pending: dict[int, asyncio.Future] = {}
        self._ids = itertools.count(1)
        self.connected = False
        self.last_error: str | None = None
        self._logged: str | None = None

    @property
    def session(self) -> aiohttp.ClientSession:
        if self._session is None:
            self._session = aiohttp.ClientSession(headers=self.headers)
        return self._session

    async def close(self) -> None:
        if self._ws is not None:
            await self._ws.close()
        if self._session is not None:
            await self._session.close()
            self._session = None

    async def run(self) -> None:
        """Connect, read until the socket closes, and again, until cancelled."""
        failures = 0
        while True:
            try:
                async with self.session.ws_connect(self.url + "/websocket", heartbeat=10,
                                                   max_msg_size=0) as ws:
                    self._ws, self.last_error, self.connected = ws, None, True
                    reader = asyncio.ensure_future(self._read(ws))
                    try:
                        await self._on_open()     # identify and subscribe, the reader answering
                        failures = 0
                        await reader
                    finally:
                        reader.cancel()
                    reason = f"Moonraker closed the connection (code {ws.close_code})"
            except MoonrakerError as exc:
                reason = f"Moonraker at {self.url} refused c5xd: {exc}" + (
                    f" (error {exc.code}): is printer.moonraker.api_key Moonraker's key?"
                    # Moonraker's JSON-RPC says 401 as -32602 "Unauthorized"
                    if exc.code in (401, 403) or "unauthorized" in str(exc).lower() else "")
            except (aiohttp.ClientError, OSError, asyncio.TimeoutError) as exc:
                reason = f"cannot reach Moonraker at {self.url}: {type(exc).__name__}: {exc}"
            self._lost(reason)
            await asyncio.sleep(RETRY_S[min(failures, len(RETRY_S) - 1)])
            failures += 1

    def _lost(self, reason: str) -> None:
        was, self.connected, self._ws = self.connected, False, None
        self.last_error = reason
        self._fail_pending(reason)
        if was and reason != self._logged:    # once, not at every retry
            log.warning("%s", reason)
            self._logged = reason
        self._on_close(reason)

    async def _read(self, ws: aiohttp.ClientWebSocketResponse) -> None:
        try:
            await self._read_messages(ws)
        finally:    # a call awaiting its answer hears at once that none will come
            self._fail_pending(f"Moonraker's connection closed (code {ws.close_code})")

    def _fail_pending(self, reason: str) -> None:
        pending, self._pending = self._pending, {}
        for fut in pending.values():
            if not fut.done():
                fut.set_exception(AnswerLost(f"no answer: {reason}"))

    async def _read_messages(self, ws: aiohttp.ClientWebSocketResponse) -> None:
        async for msg in ws:
            if msg.type != aiohttp.WSMsgType.TEXT:
                if msg.type == aiohttp.WSMsgType.ERROR:
                    break
                continue
            try:
                data = json.loads(msg.data)
            except ValueError:
                log.warning("Moonraker sent a message that is not JSON: %.200s", msg.data)
                continue
            if "id" in data and data["id"] in self._pending:
                fut = self._pending.pop(data["id"])
                if fut.done():
                    continue
                if "error" in data:
                    err = data["error"] or {}
                    fut.set_exception(MoonrakerError(str(err.get("message", err)), err.get("code")))
                else:
                    fut.set_result(data.get("result"))
            elif "method" in data:
                try:
                    self._on_notify(data["method"], data.get("params") or [])
                except Exception:       # one bad handler must not close the socket
                    log.exception("handling Moonraker's %s", data["method"])

    async def call(self, method: str, params: dict | None = None,
                   timeout: float = CALL_TIMEOUT) -> Any:
        ws = self._ws
        if ws is None or ws.closed:
            raise NotSent(f"Moonraker is not connected ({self.last_error or 'connecting'})")
        rid = next(self._ids)
        fut = asyncio.get_running_loop().create_future()
        self._pending[rid] = fut
        message = {"jsonrpc": "2.0", "method": method, "id": rid}
        if params is not None:
            message["params"] = params
        try:
            await ws.send_str(json.dumps(message))
        except (ConnectionError, RuntimeError, aiohttp.ClientError) as exc:
            self._pending.pop(rid, None)
            raise NotSent(f"Moonraker is not connected ({exc})") from None
        try:
            return await asyncio.wait_for(fut, timeout)
        except asyncio.TimeoutError:
            raise AnswerLost(f"no answer to {method} in {timeout:g} s") from None
        finally:
            self._pending.pop(rid, None)

    async def upload(self, path: Path, folder: str, name: str) -> dict:
        """``path`` into Moonraker's gcodes root as ``folder/name``, its SHA-256 checked there;
        Moonraker's answer (``item.path`` is the name to print it by)."""
        digest = await asyncio.to_thread(_sha256, path)
        form = aiohttp.FormData()
        form.add_field("root", "gcodes")
        form.add_field("path", folder)
        form.add_field("checksum", digest)
        with open(path, "rb") as fh:
            form.add_field("file", fh, filename=name, content_type="application/octet-stream")
            try:
                async with self.session.post(self.url + "/server/files/upload", data=form,
                                             timeout=aiohttp.ClientTimeout(total=None,
                                                                           sock_read=120)) as resp:
                    text = await resp.text()
                    if resp.status >= 300:
                        raise MoonrakerError(f"upload of {name} refused ({resp.status}): "
                                             f"{_message(text)}", resp.status)
            except (aiohttp.ClientError, OSError, asyncio.TimeoutError) as exc:
                raise MoonrakerError(f"upload of {name} failed: {type(exc).__name__}: {exc}") from None
        body = json.loads(text)
        return body.get("result", body)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _message(text: str) -> str:
    try:
        err = json.loads(text).get("error", {})
        return str(err.get("message", err))
    except (ValueError, AttributeError):
        return text[:300]
