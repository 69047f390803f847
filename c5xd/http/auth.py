"""Who may talk to the daemon: API keys, trusted networks, and loopback when neither is set.

A key is accepted from ``X-Api-Key`` (what OctoPrint clients and slicers send), from
``Authorization: Bearer KEY``, or from an ``api_key`` query parameter (for browsers' EventSource,
which cannot set headers). ``/healthz`` is always open so supervisors can probe it, and so are
the dashboard's static files (``/``, ``/dashboard/…``): they hold no data. So is asking for a key
(OctoPrint's application-keys workflow, ``/plugin/appkeys/…``): a person grants it, or not.

OctoPrint's endpoints refuse a missing or wrong key with 403, as OctoPrint does (Home Assistant
starts its re-authentication on that status); c5xd's own say 401.
"""
from __future__ import annotations

import hmac
import ipaddress
from typing import Callable

from aiohttp import web

from c5xd.config import AuthConfig
from c5xd.http.errors import error_style, render_error

OPEN_PATHS = frozenset({"/healthz", "/"})
# asking for a key, and OctoPrint's push socket (its clients authenticate inside it)
OPEN_ANY_METHOD = ("/plugin/appkeys/", "/sockjs/")
# Moonraker's socket: a browser cannot put a key on the upgrade request, so its page opens the
# socket and names the key in server.connection.identify; until then the socket answers
# nothing else and is told nothing (c5xd/moonraker/websocket.py)
OPEN_SOCKETS = frozenset({"/websocket"})
# who the request's key acts as (read by OctoPrint's login/currentuser)
USER = web.RequestKey("c5xd_user", str) if hasattr(web, "RequestKey") else "c5xd_user"
# the dashboard's own files hold no data (every API call it makes is checked): open, so a
# browser without the key gets the page, which then asks for the key
OPEN_PREFIXES = ("/dashboard/",)


class Authorizer:
    def __init__(self, config: AuthConfig):
        self.keys = [k.encode() for k in config.api_keys]
        self.networks = [ipaddress.ip_network(n, strict=False) for n in config.trusted_networks]
        self.configured = config.configured
        # further key checks (granted application keys), each ``key -> its user, or None``
        self.key_checks: list[Callable[[str], str | None]] = []
        # credentials other than a key, each ``request -> its user, or None``: Moonraker's
        # one-shot tokens (c5xd/moonraker/access.py), which stand in for the key on one request
        self.request_checks: list[Callable[[web.Request], str | None]] = []

    def _peer(self, request: web.Request):
        try:
            return ipaddress.ip_address((request.remote or "").split("%")[0])
        except ValueError:
            return None  # a unix socket or an unknown transport: treat as untrusted

    def _key(self, request: web.Request) -> str | None:
        key = request.headers.get("X-Api-Key")
        auth = request.headers.get("Authorization", "")
        if not key and auth.lower().startswith("bearer "):
            key = auth[7:].strip()
        # api_key (c5xd's dashboard) or apikey (OctoPrint's spelling, e.g. in download links)
        return key or request.query.get("api_key") or request.query.get("apikey")

    def check(self, request: web.Request) -> web.Response | None:
        """None when the request may proceed, else the error response to send."""
        if request.path in OPEN_PATHS or request.path.startswith(OPEN_ANY_METHOD) or (
                request.method == "GET" and (request.path.startswith(OPEN_PREFIXES)
                                             or request.path in OPEN_SOCKETS)):
            return None
        for found in self.request_checks:
            if (user := found(request)) is not None:
                request[USER] = user
                return None
        return self.decide(request)

    def decide(self, request: web.Request) -> web.Response | None:
        """The key and network check alone (for the open paths that authenticate later, like
        OctoPrint's push socket)."""
        peer = self._peer(request)
        if not self.configured:
            if peer is not None and peer.is_loopback:
                return None
            return render_error(request, 403, "forbidden",
                                "no auth is configured, so only loopback clients are served")
        if peer is not None and any(peer in net for net in self.networks):
            return None
        status = 403 if error_style(request) == "octoprint" else 401
        key = self._key(request)
        if key is None:
            return render_error(request, status, "unauthorized",
                                "an API key is required: send it in the X-Api-Key header")
        user = self.user_for(key)
        if user is not None:
            request[USER] = user
            return None
        return render_error(request, status, "unauthorized", "the API key is not valid")

    def user_for(self, key: str) -> str | None:
        """Who a key acts as: "c5xd" for the config's keys, a granted app's user; None if
        the key is not valid."""
        raw = key.encode()
        if any(hmac.compare_digest(raw, k) for k in self.keys):
            return "c5xd"
        for check in self.key_checks:
            user = check(key)
            if user is not None:
                return user
        return None

    @web.middleware
    async def middleware(self, request: web.Request, handler):
        denied = self.check(request)
        return denied if denied is not None else await handler(request)
