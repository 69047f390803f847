"""What the OctoPrint-compatible modules share: OctoPrint's spellings of true, its command
bodies, its empty answer, and the absolute URLs it puts in ``Location`` headers and ``refs``."""
from __future__ import annotations

from urllib.parse import quote

from aiohttp import web

from c5xd.http.errors import bad_request

API_VERSION = "0.1"
# The OctoPrint release whose documented shapes these modules follow; clients read it as the
# server's version (Cura shows it, PrusaSlicer needs the "OctoPrint" in the text).
SERVER_VERSION = "1.11.0"
TAG = "octoprint"

# octoprint.settings.valid_boolean_trues: True, 1 and these strings, case-insensitively
_TRUES = frozenset({"true", "yes", "y", "1"})


def is_true(value) -> bool:
    if isinstance(value, bool):
        return value
    if isinstance(value, int):
        return value == 1
    return isinstance(value, str) and value.strip().lower() in _TRUES


def no_content() -> web.Response:
    return web.Response(status=204)


# the names a G-code file may have (an upload, a copy or move's destination)
GCODE_TYPES = (".gcode", ".gco", ".g")

def base_url(request: web.Request) -> str:
    return f"{request.scheme}://{request.host}"


def file_url(request: web.Request, path: str) -> str:
    """``/api/files/local/<path>``, each folder part escaped as OctoPrint's url_for does."""
    return f"{base_url(request)}/api/files/local/{quote(path)}"


async def command(request: web.Request, valid: dict[str, list[str]]) -> tuple[str, dict]:
    """OctoPrint's ``{"command": ..., <parameters>}`` body: the command and the whole body."""
    from c5xd.http.bodies import json_body
    body = await json_body(request)
    name = body.get("command")
    if not isinstance(name, str) or name not in valid:
        raise bad_request(f"command is invalid: {name!r} (valid: {', '.join(sorted(valid))})")
    missing = [p for p in valid[name] if p not in body]
    if missing:
        raise bad_request(f"Mandatory parameters missing for {name!r}: {', '.join(missing)}")
    return name, body
