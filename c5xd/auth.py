"""Who may talk to the daemon: API keys, trusted networks, and loopback when neither is set.

A key is accepted from ``X-Api-Key`` (what OctoPrint clients and slicers send), from
``Authorization: Bearer KEY``, or from an ``api_key`` query parameter (for browsers' EventSource,
which cannot set headers). ``/healthz`` is always open so supervisors can probe it, and so are
the dashboard's static files (``/``, ``/dashboard/…``): they hold no data.
"""
from __future__ import annotations

import hmac
import ipaddress

from aiohttp import web

from .config import AuthConfig
from .errors import error_response

OPEN_PATHS = frozenset({"/healthz", "/"})
# the dashboard's own files hold no data (every API call it makes is checked): open, so a
# browser without the key gets the page, which then asks for the key
OPEN_PREFIXES = ("/dashboard/",)


class Authorizer:
    def __init__(self, config: AuthConfig):
        self.keys = [k.encode() for k in config.api_keys]
        self.networks = [ipaddress.ip_network(n, strict=False) for n in config.trusted_networks]
        self.configured = config.configured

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
        return key or request.query.get("api_key")

    def check(self, request: web.Request) -> web.Response | None:
        """None when the request may proceed, else the error response to send."""
        if request.path in OPEN_PATHS or (request.method == "GET" and request.path.startswith(OPEN_PREFIXES)):
            return None
        peer = self._peer(request)
        if not self.configured:
            if peer is not None and peer.is_loopback:
                return None
            return error_response(403, "forbidden",
                                  "no auth is configured, so only loopback clients are served")
        if peer is not None and any(peer in net for net in self.networks):
            return None
        key = self._key(request)
        if key is None:
            return error_response(401, "unauthorized",
                                  "an API key is required: send it in the X-Api-Key header")
        if any(hmac.compare_digest(key.encode(), k) for k in self.keys):
            return None
        return error_response(401, "unauthorized", "the API key is not valid")

    @web.middleware
    async def middleware(self, request: web.Request, handler):
        denied = self.check(request)
        return denied if denied is not None else await handler(request)
