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
"""
from __future__ import annotations

import ipaddress
import re
import socket
from urllib.parse import urlsplit

from aiohttp import web

from c5xd.http.errors import error_response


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
        return denied if denied is not None else await handler(request)
