"""Moonraker's one-shot tokens (``access.oneshot_token``): a front end that may talk to c5xd
asks for one and puts it in a URL a browser opens by itself (a file download, a thumbnail),
which cannot carry the API key header.

As Moonraker has them: a random token, good for one request (``?token=``) from the address
that asked for it, within 5 s; it stands for whoever asked (the same key's user). Any other
request is checked as before (c5xd/http/auth.py): a used, late or foreign token lets nothing
through by itself.
"""
from __future__ import annotations

import base64
import os
import time
from typing import TYPE_CHECKING, Any

from aiohttp import web

from c5xd.http.auth import USER
from .rpc import caller

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from .rpc import Registry

TIMEOUT = 5.0   # s: Moonraker's ONESHOT_TIMEOUT


class OneshotTokens:
    def __init__(self, server: "Daemon", rpc: "Registry"):
        self.tokens: dict[str, tuple[str, str, float]] = {}   # token -> (address, user, until)
        server.authorizer.request_checks.append(self.check)
        rpc.method("access.oneshot_token", self.issue, ("GET", "/access/oneshot_token"),
                   summary="a token for one request (?token=) from this address within 5 s, "
                           "for URLs a browser opens without the key (downloads)")

    async def issue(self, params: dict, conn: Any) -> str:
        request = caller(conn)
        return self.new(_address(request), request.get(USER) or "trusted")

    def new(self, address: str, user: str) -> str:
        now = time.monotonic()
        for token, (_, _, until) in list(self.tokens.items()):
            if until < now:
                del self.tokens[token]
        token = base64.b32encode(os.urandom(20)).decode()
        self.tokens[token] = (address, user, now + TIMEOUT)
        return token

    def check(self, request: web.Request) -> str | None:
        """The user a request's ``token`` stands for (and the token is spent), or None."""
        token = request.query.get("token")
        if not token:
            return None
        found = self.tokens.pop(token, None)
        if found is None:
            return None
        address, user, until = found
        if until < time.monotonic() or address != _address(request):
            return None
        return user


def _address(request: web.Request) -> str:
    return (request.remote or "").split("%")[0]
