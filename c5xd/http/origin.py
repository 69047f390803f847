"""Who may send a browser at the daemon: the Origin and Host checks against cross-site requests
and DNS rebinding.

A web page on any site can make the visitor's browser send "simple" requests (a form post, a
``text/plain`` fetch) to the printer on loopback or the LAN without a CORS preflight, and its
script never needs to read the answer to heat a nozzle. Browsers name the page's origin in
``Origin`` on every such request, so one whose ``Origin`` is neither this daemon's own nor listed
in ``server.allowed_origins`` is refused here, before any handler (or body read) runs. Requests
without ``Origin`` (curl, slicers, the c5x client) are not browser cross-site requests and go on.

DNS rebinding gets round the Origin check (the attacker's name resolves to the printer, so the
page's origin *is* the Host it talks to); what it cannot fake is a Host header naming this
machine. So ``Host`` must be an IP literal, ``localhost``, this machine's host name (also with
``.local``), ``server.host``, or a name in ``server.allowed_hosts``. Patterns use ``*`` the way
Moonraker's ``cors_domains`` does (``*.lan``, ``http://*.local:7125``), and like Moonraker we refuse
a wildcard in the top-level domain, which would let any registrable name through.

A page from an allowed origin (Mainsail served by another web server) also needs the browser's
leave to *read* the answers: CORS, as Moonraker gives its ``cors_domains``. Every answer to
such a page, errors too, carries ``Access-Control-Allow-Origin`` naming it (``Vary: Origin``),
and its preflights (``OPTIONS`` with ``Access-Control-Request-Method``) are answered 204 with
the methods and headers it may use, before the key check (a browser sends no credentials
with a preflight; the request after it is checked as any other). Pages from elsewhere get no
CORS headers: their browser keeps the answers from them.
"""
from __future__ import annotations

import ipaddress
import re
import socket
from urllib.parse import urlsplit

from aiohttp import web

from c5xd.http.errors import error_response

CORS_ORIGIN = web.RequestKey("c5xd_cors_origin", str) if hasattr(web, "RequestKey") \
    else "c5xd_cors_origin"
# what Moonraker lets a cross-origin page use (its application.py _set_cors_headers)
CORS_METHODS = "GET, POST, PUT, DELETE, OPTIONS"
CORS_HEADERS = ("Origin, Accept, Content-Type, X-Requested-With, X-CRSF-Token, Authorization, "
                "X-Access-Token, X-Api-Key")


def wildcard(pattern: str) -> re.Pattern:
    return re.compile("^" + ".*".join(re.escape(p) for p in pattern.lower().split("*")) + "$")


def check_pattern(pattern: str, what: str) -> str:
    """Config-time check of one allowed_hosts / allowed_origins entry."""
    host = urlsplit(pattern).netloc if "://" in pattern else pattern
    host = host.rsplit(":", 1)[0] if host.count(":") == 1 else host
    if "*" in host.rsplit(".", 1)[-1] and host != "*":
        raise ValueError(f"{pattern!r}: a wildcard in the top-level domain would let any site in")
    if what == "origin" and pattern != "*" and (pattern.endswith("/") or "://" not in pattern):
        raise ValueError(f"{pattern!r} is not an origin (scheme://host[:port], no trailing slash)")
    return pattern


def split_host(value: str) -> tuple[str, str | None]:
    """'[::1]:7125' -> ('::1', '7125'); 'name:80' -> ('name', '80'); 'name' -> ('name', None).

    ValueError for anything else after the host than ':port' ('[::1]evil.example' would
    otherwise pass as the IP literal ::1)."""
    value = value.strip().lower()
    port: str | None = None
    if value.startswith("["):
        host, bracket, rest = value[1:].partition("]")
        if not bracket or (rest and not rest.startswith(":")):
            raise ValueError(f"{value!r} is not [address] or [address]:port")
        port = rest[1:] if rest else None
    elif value.count(":") == 1:
        host, port = value.split(":")
    else:
        host = value
    if port is not None and not (port.isascii() and port.isdigit()):
        raise ValueError(f"{value!r} has a port that is not a number")
    return host, port


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host.split("%")[0])
        return True
    except ValueError:
        return False


class OriginGuard:
    def __init__(self, host: str, allowed_hosts: list[str], allowed_origins: list[str]):
        name = socket.gethostname().lower()
        names = {"localhost", name, f"{name}.local", socket.getfqdn().lower(), host.lower()}
        self.any_host = "*" in allowed_hosts
        self.hosts = [wildcard(h) for h in [*names, *allowed_hosts] if h]
        self.any_origin = "*" in allowed_origins
        self.origins = [wildcard(o.rstrip("/")) for o in allowed_origins]

    def host_ok(self, host_header: str | None) -> bool:
        if self.any_host:
            return True
        if not host_header:
            return False  # HTTP/1.1 requires it; only an odd client leaves it out
        try:
            host, _ = split_host(host_header)
        except ValueError:
            return False
        return _is_ip(host) or any(p.match(host) for p in self.hosts)

    def origin_ok(self, origin: str, request: web.Request) -> bool:
        origin = origin.strip().rstrip("/").lower()
        if origin == f"{request.scheme}://{request.host}".lower():
            return True  # the daemon's own pages (the dashboard); Host was checked already
        return self.any_origin or any(p.match(origin) for p in self.origins)

    def cross_origin(self, request: web.Request) -> str | None:
        """The Origin of a page on another origin that is let in (None: not cross-origin, or
        not allowed: no CORS headers)."""
        origin = request.headers.get("Origin")
        if origin is None:
            return None
        clean = origin.strip().rstrip("/").lower()
        if clean == f"{request.scheme}://{request.host}".lower():
            return None   # the daemon's own pages: not cross-origin
        if self.any_origin or any(p.match(clean) for p in self.origins):
            return origin.strip()
        return None

    def _preflight(self, request: web.Request, origin: str) -> web.Response:
        headers = {"Access-Control-Allow-Origin": origin, "Vary": "Origin",
                   "Access-Control-Allow-Methods": CORS_METHODS,
                   "Access-Control-Allow-Headers": CORS_HEADERS}
        if request.headers.get("Access-Control-Request-Private-Network") == "true":
            headers["Access-Control-Allow-Private-Network"] = "true"
        return web.Response(status=204, headers=headers)

    async def add_cors(self, request: web.Request, response: web.StreamResponse) -> None:
        """``on_response_prepare``: every answer to an allowed page names it, errors too."""
        origin = request.get(CORS_ORIGIN)
        if origin is not None and "Access-Control-Allow-Origin" not in response.headers:
            response.headers["Access-Control-Allow-Origin"] = origin
            response.headers.add("Vary", "Origin")

    def check(self, request: web.Request) -> web.Response | None:
        if not self.host_ok(request.headers.get("Host")):
            return error_response(
                403, "forbidden_host",
                f"Host {request.headers.get('Host', '')!r} does not name this printer (a DNS "
                f"rebinding page would send that); add it to server.allowed_hosts if it should")
        origin = request.headers.get("Origin")
        if origin is not None and not self.origin_ok(origin, request):
            return error_response(
                403, "forbidden_origin",
                f"requests from web pages at {origin!r} are refused (cross-site); add it to "
                f"server.allowed_origins to let that site drive the printer")
        return None

    @web.middleware
    async def middleware(self, request: web.Request, handler):
        denied = self.check(request)
        if denied is not None:
            return denied
        origin = self.cross_origin(request)
        if origin is not None:
            request[CORS_ORIGIN] = origin
            # any path's: the preflight only asks leave; the request after it is answered as
            # it is (a 404 too, which the page may then read)
            if request.method == "OPTIONS" and "Access-Control-Request-Method" in request.headers:
                return self._preflight(request, origin)
        return await handler(request)
