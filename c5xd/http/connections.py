"""How many HTTP connections the daemon holds, per client address and in all.

Every accepted socket is a file descriptor, and the daemon's descriptors are also its printer's
port, its database, the job's G-code and its workers' pipes. Left unbounded, 1,100 connections
that each sent half a request line used up the 1,024 a service gets by default, and the print
failed. So:

* a connection that has not sent a whole request head within ``header_timeout`` seconds of
  opening (or of its last answer: an idle keep-alive connection) is closed (aiohttp's
  keep-alive timer, which starts when the connection opens);
* past ``per_client`` connections from one address, or ``total`` in all, a new connection
  first makes room by closing the oldest *idle* one (no request being answered: a half-open
  head, an idle keep-alive), of that address when it is the one over its share; only when
  every connection is busy (streams, uploads) is the new one answered ``503`` and closed;
* ``total`` is never more than the descriptors the process may open less ``RESERVE``, so HTTP
  clients can never take the descriptors the print needs;
* what was refused is logged once a minute at most, as counts, not a line per connection.

The link to the printer is a serial port or a pty, not a connection here: no HTTP limit
applies to it.
"""
from __future__ import annotations

import json
import logging
import resource
import time
from collections import Counter

from aiohttp import web

log = logging.getLogger("c5xd.http")

# descriptors kept for everything but HTTP clients: the printer's port, the database and its
# journal, job files, worker processes' pipes, and one accept burst (asyncio accepts up to the
# listen backlog's 128 sockets before any of them is refused here)
RESERVE = 256
LOG_EVERY = 60.0


def descriptor_limit() -> int:
    return resource.getrlimit(resource.RLIMIT_NOFILE)[0]


class ConnectionGuard:
    def __init__(self, *, total: int, per_client: int, header_timeout: float,
                 nofile: int | None = None):
        nofile = descriptor_limit() if nofile is None else nofile
        self.total = max(8, min(total, nofile - RESERVE))
        self.per_client = min(per_client, self.total)
        self.header_timeout = header_timeout
        # handler -> client address, oldest first (dicts keep insertion order)
        self._open: dict[web.RequestHandler, str] = {}
        self._by_client: Counter[str] = Counter()
        self._busy: Counter[web.RequestHandler] = Counter()   # requests being answered
        self._refused = self._evicted = 0
        self._logged_at = -LOG_EVERY

    # -- aiohttp's connection hooks (web.Server.connection_made / connection_lost) ---------
    def attach(self, server: web.Server) -> None:
        made, lost = server.connection_made, server.connection_lost

        def connection_made(handler, transport) -> None:
            made(handler, transport)
            self._admit(handler, transport)

        def connection_lost(handler, exc=None) -> None:
            self._forget(handler)
            lost(handler, exc)
        server.connection_made = connection_made      # instance attributes: web.Server's own
        server.connection_lost = connection_lost      # methods still run

    @web.middleware
    async def middleware(self, request: web.Request, handler):
        """A connection answering a request is busy: never closed to make room."""
        proto = request.protocol
        self._busy[proto] += 1
        try:
            return await handler(request)
        finally:
            self._busy[proto] -= 1
            if self._busy[proto] <= 0:
                del self._busy[proto]

    @property
    def open_count(self) -> int:
        return len(self._open)

    def _admit(self, handler, transport) -> None:
        peer = transport.get_extra_info("peername")
        client = str(peer[0]) if peer else "?"
        self._open[handler] = client
        self._by_client[client] += 1
        if self._by_client[client] > self.per_client:
            room = self._make_room(handler, client)
        elif len(self._open) > self.total:
            room = self._make_room(handler, None)
        else:
            return
        if not room:
            self._refuse(handler, transport, client)
        self._log_now()

    def _make_room(self, new, client: str | None) -> bool:
        """Close the oldest idle connection (of ``client``, if given); False if none is."""
        for handler, owner in self._open.items():
            if handler is not new and handler not in self._busy and (
                    client is None or owner == client):
                self._evicted += 1
                self._forget(handler)
                handler.force_close()
                return True
        return False

    def _refuse(self, handler, transport, client: str) -> None:
        self._refused += 1
        body = json.dumps({"error": {
            "code": "too_many_connections", "status": 503,
            "message": f"too many connections (at most {self.per_client} from {client}, "
                       f"{self.total} in all), all of them busy; try again shortly"}}).encode()
        transport.write(b"HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\n"
                        b"Retry-After: 5\r\nConnection: close\r\nContent-Length: %d\r\n\r\n%s"
                        % (len(body), body))
        self._forget(handler)
        handler.force_close()

    def _forget(self, handler) -> None:
        client = self._open.pop(handler, None)
        if client is not None:
            self._by_client[client] -= 1
            if self._by_client[client] <= 0:
                del self._by_client[client]

    def _log_now(self) -> None:
        now = time.monotonic()
        if now - self._logged_at < LOG_EVERY:
            return
        self._logged_at = now
        log.warning("connection limits reached (at most %d a client, %d in all): %d idle "
                    "connections closed to make room, %d refused since the last report",
                    self.per_client, self.total, self._evicted, self._refused)
        self._evicted = self._refused = 0
