"""Reading what a request carries: query integers within their bounds, and JSON bodies: the type checked, the size limited as it streams in, the
nesting bounded.

``request.json()`` would buffer up to the upload limit (hundreds of MB) before parsing, and a
document nested 100,000 deep overflows Python's recursion while decoding; both are a caller's
mistake and get a 4xx here. So are numbers JSON has no spelling for: Python's decoder takes
``NaN``, ``Infinity`` and ``1e999`` (a float that overflows), and raises ``ValueError`` on an
integer longer than 4,300 digits; a non-finite offset or temperature would only fail later, far
from the request, and come back out as a response no ``JSON.parse`` accepts.
"""
from __future__ import annotations

import asyncio

import json
from typing import Any

from aiohttp import web

from c5xd.http.errors import ApiError, bad_request
from c5xd.http.finite import non_finite

MAX_DEPTH = 32
JSON_LIMIT = 1024 * 1024
JSON_LIMIT_KEY: web.AppKey[int] = web.AppKey("json_limit", int)   # limits.max_json_kb, set by Server
BODY_TIMEOUT_KEY: web.AppKey[float] = web.AppKey("body_timeout", float)   # server.body_timeout
BODY_TIMEOUT = 60.0
CHUNK = 64 * 1024


def too_deep(what: str) -> ApiError:
    return bad_request(f"{what} is nested more than {MAX_DEPTH} levels deep")


def depth_ok(value: Any, limit: int = MAX_DEPTH) -> bool:
    """Whether a parsed document nests at most ``limit`` containers (iterative: no recursion)."""
    stack = [(value, 1)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, dict):
            node = node.values()
        elif not isinstance(node, list):
            continue
        if depth > limit:
            return False
        stack.extend((child, depth + 1) for child in node if isinstance(child, (dict, list)))
    return True


def parse_json(text: str | bytes, what: str) -> Any:
    """Decode a JSON document, every failure a 400 naming ``what``."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise bad_request(f"{what} is not valid JSON ({exc.msg} at line {exc.lineno} column "
                          f"{exc.colno})") from None
    except UnicodeDecodeError:
        raise bad_request(f"{what} is not UTF-8 text") from None
    except RecursionError:
        raise too_deep(what) from None
    except ValueError as exc:  # int(): "Exceeds the limit (4300 digits) for integer string conversion"
        raise bad_request(f"{what} holds a number too long to read ({exc})") from None
    if not depth_ok(value):
        raise too_deep(what)
    if (where := non_finite(value)) is not None:
        raise bad_request(f"{what}: '{where}' must be a finite number (JSON has no NaN or "
                          f"Infinity, and a number this large is neither)")
    return value


def _is_json(content_type: str) -> bool:
    return content_type == "application/json" or content_type.endswith("+json")


async def read_limited(request: web.Request, limit: int, what: str) -> bytes:
    """The body, refused with 413 as soon as it passes ``limit`` (no Content-Length needed)."""
    if request.content_length is not None and request.content_length > limit:
        raise ApiError(413, "too_large", f"{what} is limited to {limit // 1024} kB")
    buf = bytearray()
    while chunk := await next_chunk(request, request.content.read(CHUNK), len(buf)):
        buf += chunk
        if len(buf) > limit:
            raise ApiError(413, "too_large", f"{what} is limited to {limit // 1024} kB")
    return bytes(buf)


async def next_chunk(request: web.Request, read, so_far: int) -> bytes:
    """One read of a request body, bounded by ``server.body_timeout``: a client that sends
    headers and then trickles nothing holds a busy connection (never closed to make room,
    c5xd/http/connections.py) and a handler for as long as it likes otherwise."""
    timeout = request.app.get(BODY_TIMEOUT_KEY, BODY_TIMEOUT)
    try:
        return await asyncio.wait_for(read, timeout)
    except asyncio.TimeoutError:

        raise ApiError(408, "body_timeout",
                       f"the request body stalled: nothing for {timeout:g} s after "
                       f"{so_far} bytes (server.body_timeout)") from None


async def json_body(request: web.Request, limit: int | None = None) -> dict:
    """The request's JSON object."""
    limit = limit or request.app.get(JSON_LIMIT_KEY, JSON_LIMIT)
    raw = await read_limited(request, limit, "a JSON request body (limits.max_json_kb)")
    if not raw.strip():
        raise bad_request("the request body must be a JSON object (it is empty)")
    if not _is_json(request.content_type):
        raise ApiError(415, "unsupported_media_type",
                       f"{request.method} {request.path} takes application/json "
                       f"(got {request.content_type or 'no Content-Type'})")
    body = parse_json(raw, "the request body")
    if not isinstance(body, dict):
        raise bad_request("the request body must be a JSON object")
    return body


def query_int(request: web.Request, name: str, default: int, lo: int, hi: int | None = None) -> int:
    """An integer query parameter within [lo, hi]; anything else is a 400 that says so."""
    raw = request.query.get(name)
    if raw is None:
        return default
    try:
        value = int(raw, 10)
    except ValueError:
        raise bad_request(f"'{name}' must be an integer (got {raw[:40]!r})") from None
    if value < lo or (hi is not None and value > hi):
        span = f"from {lo} to {hi}" if hi is not None else f"at least {lo}"
        raise bad_request(f"'{name}' must be {span} (got {value})")
    return value


PAGE = 1000          # the most jobs one answer (or one queue_changed event) lists
PAGING = {"limit": {"type": "integer", "minimum": 1, "maximum": PAGE, "default": PAGE,
                    "description": "at most this many (the answer's total says how many there are)"},
          "offset": {"type": "integer", "minimum": 0, "maximum": 2 ** 63 - 1, "default": 0,
                     "description": "skip this many first"}}


def page(request: web.Request) -> tuple[int, int]:
    """The limit and offset a listing request asks for."""
    # the database takes 64-bit integers: a larger offset was a 500 (OverflowError)
    return query_int(request, "limit", PAGE, 1, PAGE), query_int(request, "offset", 0, 0, 2 ** 63 - 1)
