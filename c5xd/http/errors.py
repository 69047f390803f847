"""The daemon's one error type and the middleware that turns every failure into JSON.

Callers' mistakes are 4xx with a sentence a person can act on; anything else is a 500 whose
message names the exception, and the daemon keeps serving.
"""
from __future__ import annotations

import json
import logging
from typing import Callable

from aiohttp import web
from aiohttp.http_exceptions import HttpProcessingError

from c5xd.http.disk import full_disk_message, is_disk_full
from c5xd.http.finite import non_finite, nulled

log = logging.getLogger("c5xd.http.errors")

# Which error shape a request gets: OctoPrint's endpoints answer as OctoPrint does
# (``{"error": "message"}``), so its clients show the message, Moonraker's as Moonraker does
# (``{"error": {"code": <HTTP status>, "message"}}``); all others in c5xd's shape.
ERROR_STYLE: web.AppKey[Callable[[web.Request], str]] = web.AppKey("error_style")


class ApiError(Exception):
    """An error a client caused (or could see), rendered as ``{"error": {code, message}}``."""

    def __init__(self, status: int, code: str, message: str):
        super().__init__(message)
        self.status = status
        self.code = code
        self.message = " ".join(str(message).split())


def bad_request(message: str, code: str = "bad_request") -> ApiError:
    return ApiError(400, code, message)


def not_found(message: str) -> ApiError:
    return ApiError(404, "not_found", message)


def conflict(message: str, code: str = "invalid_state") -> ApiError:
    return ApiError(409, code, message)


def error_response(status: int, code: str, message: str, style: str = "c5xd") -> web.Response:
    if style == "octoprint":
        body: dict = {"error": message}
    elif style == "moonraker":   # Moonraker's: the HTTP status is the code
        body = {"error": {"code": status, "message": message}}
    else:
        body = {"error": {"code": code, "message": message}}
    return web.Response(status=status, text=json.dumps(body), content_type="application/json")


def error_style(request: web.Request) -> str:
    style = request.app.get(ERROR_STYLE)
    return style(request) if style is not None else "c5xd"


def render_error(request: web.Request, status: int, code: str, message: str) -> web.Response:
    return error_response(status, code, message, error_style(request))


# aiohttp's own HTTP exceptions carry a status; these codes say what they mean in our API.
_HTTP_CODES = {400: "bad_request", 401: "unauthorized", 403: "forbidden", 404: "not_found",
               405: "method_not_allowed", 413: "too_large", 415: "unsupported_media_type"}


def finite_json(request: web.Request, resp: web.StreamResponse) -> web.StreamResponse:
    """The answer with any NaN or infinity sent as null: ``json.dumps`` writes them bare, and a
    client's ``JSON.parse`` then rejects the whole answer. Only an answer that spells one is
    read again, so the usual cost is one search of its bytes."""
    body = getattr(resp, "body", None)
    if (not isinstance(body, bytes) or resp.content_type != "application/json"
            or (b"NaN" not in body and b"Infinity" not in body)):
        return resp
    try:
        value = json.loads(body)
    except ValueError:
        return resp
    if (where := non_finite(value)) is None:
        return resp  # the word was inside a string
    log.warning("%s %s: a non-finite number at %r, sent as null", request.method, request.path,
                where)
    resp.body = json.dumps(nulled(value), allow_nan=False).encode()
    return resp


@web.middleware
async def error_middleware(request: web.Request, handler):
    try:
        return finite_json(request, await handler(request))
    except ApiError as exc:
        resp = render_error(request, exc.status, exc.code, exc.message)
        if exc.status == 408:
            # a stalled body's rest will not be read: send the answer and close at once
            # (aiohttp would otherwise linger up to 10 s reading it)
            resp.force_close()
            await resp.prepare(request)
            await resp.write_eof()
            request.protocol.force_close()
        return resp
    except web.HTTPException as exc:
        if exc.status < 400:
            raise
        message = exc.text if exc.text and not exc.text.startswith(f"{exc.status}:") else exc.reason
        if exc.status == 404:
            message = f"no such endpoint: {request.method} {request.path}"
        elif exc.status == 405:
            allowed = ", ".join(sorted(getattr(exc, "allowed_methods", ()) or ()))
            message = f"{request.method} is not allowed on {request.path} (allowed: {allowed})"
            resp = error_response(405, "method_not_allowed", message)
            resp.headers["Allow"] = allowed  # RFC 9110: a 405 says what is allowed
            return resp
        elif exc.status == 413:
            message = "request body too large"
        return render_error(request, exc.status, _HTTP_CODES.get(exc.status, "http_error"), message)
    except HttpProcessingError as exc:  # a malformed request aiohttp noticed while a handler read it
        text = " ".join(str(exc.message).split())[:200]
        return render_error(request, 400, "bad_request", f"malformed request: {text}")
    except (ConnectionResetError, web.HTTPException):
        raise
    except Exception as exc:  # the daemon's own fault: log it, answer 500, stay up
        if is_disk_full(exc):     # not a fault: the disk is full, said as such (507)
            message = full_disk_message(request)
            log.warning("%s %s: %s", request.method, request.path, message)
            return render_error(request, 507, "insufficient_storage", message)
        log.exception("internal error on %s %s", request.method, request.path)
        return render_error(request, 500, "internal", f"internal error ({type(exc).__name__}): {exc}")
