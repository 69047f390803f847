"""Application keys, as OctoPrint's appkeys plugin hands them out: an app asks, a person
allows or denies in the dashboard, the app polls for the decision and gets its own key.

The app's side is OctoPrint's (``/plugin/appkeys/probe``, ``request``, ``request/<token>``:
202 while waiting, 200 with ``api_key`` once allowed, 404 when denied or expired); it needs no
key. The person's side is c5xd's own (``/api/c5xd/appkeys``), behind the usual key, and the
dashboard follows it live (``appkeys_changed`` events). A request nobody polls for 10 s, or
older than 10 minutes, lapses, as in OctoPrint. Granted keys are kept hashed (SHA-256) in the
database: the key itself is shown once, to the app, and can be revoked.
"""
from __future__ import annotations

import asyncio
import hashlib
import hmac
import secrets
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from aiohttp import web

from c5xd.http.errors import ApiError, bad_request, not_found
from .common import TAG, base_url, no_content

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

KEYS_SETTING = "appkeys.keys"
POLL_TIMEOUT = 10.0       # s without a poll before a request lapses
CUTOFF = 600.0            # s a request may wait at most
MAX_PENDING = 100         # requests waiting at once (anyone may ask: keep it bounded)
PER_CLIENT = 5            # of them from one address: one noisy client cannot shut the others out


@dataclass
class Pending:
    app: str
    user: str | None
    remote: str
    app_token: str = field(default_factory=lambda: secrets.token_urlsafe(24))
    id: str = field(default_factory=lambda: secrets.token_hex(8))   # the person's handle
    created: float = field(default_factory=time.monotonic)
    polled: float = field(default_factory=time.monotonic)

    def public(self) -> dict:
        return {"id": self.id, "app": self.app, "user": self.user, "remote": self.remote,
                "waiting_s": round(time.monotonic() - self.created, 1)}


def _hash(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


class AppKeys:
    def __init__(self, server: "Daemon"):
        self.server = server
        self.pending: dict[str, Pending] = {}     # by app_token
        self.allowed: dict[str, str] = {}         # app_token -> key, until the app fetches it
        self._sweeper: asyncio.Task | None = None
        server.authorizer.key_checks.append(self.user_for)
        reg = server.register_endpoint
        reg("GET", "/plugin/appkeys/probe", self.handle_probe, tag=TAG, status=204,
            summary="OctoPrint appkeys: is the workflow available (204)")
        reg("POST", "/plugin/appkeys/request", self.handle_request, tag=TAG, status=201,
            summary="OctoPrint appkeys: an app asks for a key; poll the Location for the answer",
            body={"application/json": {"schema": {"type": "object", "required": ["app"],
                  "properties": {"app": {"type": "string"}, "user": {"type": "string"}}}}})
        reg("GET", "/plugin/appkeys/request/{app_token}", self.handle_poll, tag=TAG,
            summary="OctoPrint appkeys: the decision (202 waiting, 200 api_key, 404 denied)")
        reg("GET", "/api/c5xd/appkeys", self.handle_list, tag="appkeys",
            summary="Apps asking for access, and the apps holding keys")
        reg("POST", "/api/c5xd/appkeys/requests/{id}", self.handle_decide, tag="appkeys",
            summary="Allow or deny an app's request",
            body={"application/json": {"schema": {"type": "object", "required": ["decision"],
                  "properties": {"decision": {"type": "boolean"}}}}})
        reg("DELETE", "/api/c5xd/appkeys/keys/{id}", self.handle_revoke, tag="appkeys",
            summary="Revoke an app's key")

    async def start(self) -> None:
        self._sweeper = asyncio.get_running_loop().create_task(self._sweep_now_and_then())

    async def stop(self) -> None:
        if self._sweeper is not None:
            self._sweeper.cancel()

    async def _sweep_now_and_then(self) -> None:
        """Lapsed requests leave the dashboard even when nobody asks the daemon anything."""
        while True:
            await asyncio.sleep(2.0)
            self._sweep()

    # -- keys -----------------------------------------------------------------------------
    def _keys(self) -> list[dict]:
        return self.server.storage.get_setting(KEYS_SETTING, []) or []

    def user_for(self, key: str) -> str | None:
        """The user a granted key acts as, or None for an unknown key."""
        digest = _hash(key)
        for k in self._keys():
            if hmac.compare_digest(digest, k["hash"]):
                return k.get("user") or k["app"]
        return None

    def _grant(self, p: Pending) -> str:
        key = secrets.token_urlsafe(32)
        keys = self._keys() + [{"id": secrets.token_hex(6), "app": p.app, "user": p.user,
                                "hash": _hash(key), "created": time.time()}]
        self.server.storage.set_setting(KEYS_SETTING, keys)
        return key

    # -- requests -------------------------------------------------------------------------
    def _sweep(self) -> None:
        now = time.monotonic()
        lapsed = [t for t, p in self.pending.items()
                  if now - p.polled > POLL_TIMEOUT or now - p.created > CUTOFF]
        for token in lapsed:
            del self.pending[token]
        if lapsed:
            self._publish()

    def describe(self) -> dict:
        self._sweep()
        return self._state()

    def _state(self) -> dict:
        return {"requests": [p.public() for p in self.pending.values()],
                "keys": [{k: v for k, v in key.items() if k != "hash"} for key in self._keys()]}

    def _publish(self) -> None:
        self.server.events.publish("appkeys_changed", self._state())

    async def handle_probe(self, request: web.Request) -> web.Response:
        return no_content()

    async def handle_request(self, request: web.Request) -> web.Response:
        from c5xd.http.bodies import json_body
        body = await json_body(request)
        app, user = body.get("app"), body.get("user") or None
        if not isinstance(app, str) or not app.strip():
            raise bad_request("No app name provided")
        if len(app) > 100 or any(ord(c) < 32 for c in app):
            raise bad_request("app must be a name of at most 100 printable characters")
        if user is not None and (not isinstance(user, str) or len(user) > 100):
            raise bad_request("user must be a name of at most 100 characters")
        self._sweep()
        remote = request.remote or "?"
        if sum(p.remote == remote for p in self.pending.values()) >= PER_CLIENT:
            raise ApiError(429, "too_many_requests",
                           f"{PER_CLIENT} apps at {remote} are already waiting for a decision; "
                           f"try later")
        if len(self.pending) >= MAX_PENDING:
            raise ApiError(429, "too_many_requests",
                           f"{MAX_PENDING} apps are already waiting for a decision; try later")
        p = Pending(app.strip(), user, remote)
        self.pending[p.app_token] = p
        self._publish()
        base = base_url(request)
        return web.json_response(
            {"app_token": p.app_token, "auth_dialog": f"{base}/dashboard/#appkeys"}, status=201,
            headers={"Location": f"{base}/plugin/appkeys/request/{p.app_token}"})

    async def handle_poll(self, request: web.Request) -> web.Response:
        token = request.match_info["app_token"]
        self._sweep()
        if token in self.pending:
            self.pending[token].polled = time.monotonic()
            return web.json_response({"message": "Awaiting decision"}, status=202)
        if token in self.allowed:
            return web.json_response({"api_key": self.allowed.pop(token)})
        raise not_found("no such request: it was denied, it lapsed, or its key was fetched")

    # -- the person's side ----------------------------------------------------------------
    async def handle_list(self, request: web.Request) -> web.Response:
        return web.json_response(self.describe())

    async def handle_decide(self, request: web.Request) -> web.Response:
        from c5xd.http.bodies import json_body
        body = await json_body(request)
        if not isinstance(body.get("decision"), bool):
            raise bad_request("decision must be true (allow) or false (deny)")
        self._sweep()
        found = [p for p in self.pending.values() if p.id == request.match_info["id"]]
        if not found:
            raise not_found(f"no app is waiting as request {request.match_info['id']!r} "
                            f"(it lapsed, or was decided)")
        p = found[0]
        del self.pending[p.app_token]
        if body["decision"]:
            self.allowed[p.app_token] = self._grant(p)
        self._publish()
        return web.json_response({"app": p.app, "allowed": body["decision"],
                                  **self.describe()})

    async def handle_revoke(self, request: web.Request) -> web.Response:
        keys = self._keys()
        kept = [k for k in keys if k["id"] != request.match_info["id"]]
        if len(kept) == len(keys):
            raise not_found(f"no app key {request.match_info['id']!r}")
        self.server.storage.set_setting(KEYS_SETTING, kept)
        self._publish()
        return web.json_response(self.describe())
