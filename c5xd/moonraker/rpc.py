"""Moonraker's method registry: each method once, reachable over JSON-RPC 2.0 on the websocket
and, where Moonraker has one, over its HTTP twin (``{"result": ...}`` bodies).

Errors are Moonraker's: over JSON-RPC ``{"code", "message"}`` with -32700 (not JSON), -32600
(not a request), -32601 (no such method, or a 404 inside one, as Moonraker maps it), -32602
(params that are not an object or not what the method takes) and otherwise the HTTP status a
method raised (400, 409 ...); over HTTP ``{"error": {"code": <status>, "message"}}`` with that
status (the error middleware renders the "moonraker" style for these routes).
"""
from __future__ import annotations

import json
import logging
from contextvars import ContextVar
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Awaitable, Callable

from aiohttp import web

from c5xd.http.errors import ApiError

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

log = logging.getLogger("c5xd.moonraker")
TAG = "moonraker"
# what a socket not yet authenticated may ask (Moonraker's auth_required=False methods)
OPEN_METHODS = frozenset({"server.connection.identify"})
Method = Callable[[dict, Any], Awaitable[Any]]   # (params, the websocket connection or None)
# the HTTP request an HTTP twin answers (a websocket method has its connection's upgrade
# request): for the few methods that need who asked, from where (access.oneshot_token)
http_request: ContextVar[web.Request | None] = ContextVar("moonraker_http_request", default=None)


def caller(conn: Any) -> web.Request | None:
    """The request behind a call: the HTTP twin's, or the websocket's upgrade request."""
    return conn.request if conn is not None else http_request.get()


class RpcError(Exception):
    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = code
        self.message = message


def http_error(exc: RpcError) -> ApiError:
    """A method's failure as its HTTP twin answers it: the status it named, -32601 a 404, the
    other JSON-RPC codes a 400."""
    status = exc.code if exc.code > 0 else 404 if exc.code == -32601 else 400
    return ApiError(status, str(status), exc.message)


def invalid_params(message: str) -> RpcError:
    return RpcError(-32602, f"Invalid params: {message}")


def boolean(params: dict, key: str, default: bool = False) -> bool:
    """A boolean argument as Moonraker reads one: a JSON boolean, or "true"/"false" in any
    case (a query string's); anything else its 400."""
    value = params.get(key, default)
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.lower() in ("true", "false"):
        return value.lower() == "true"
    raise RpcError(400, f"Unable to convert argument [{key}] to <class 'bool'>: value "
                        f"received: {value}")                     # Moonraker's words


@dataclass
class Entry:
    handler: Method
    routes: list[tuple[str, str]] = field(default_factory=list)


def _rpc_code(status: int) -> int:
    return {404: -32601, 401: -32602}.get(status, status)


class Registry:
    def __init__(self, server: "Daemon"):
        self.server = server
        self.methods: dict[str, Entry] = {}

    def method(self, name: str, handler: Method, *http: tuple[str, str], summary: str,
               **doc) -> None:
        """Register ``name`` for JSON-RPC and each (HTTP method, path) twin (none: the
        websocket only, as ``server.connection.identify``); ``doc`` documents the twins'
        query parameters (``params``) for /openapi.json."""
        self.methods[name] = Entry(handler, list(http))
        for verb, path in http:
            self.server.register_endpoint(verb, path, self._http(name, handler), tag=TAG,
                                          summary=f"Moonraker {name}: {summary}", **doc)

    def _http(self, name: str, handler: Method):
        async def serve(request: web.Request) -> web.Response:
            params: dict[str, Any] = {k: v for k, v in request.query.items()}
            if request.method != "GET" and request.can_read_body:
                from c5xd.http.bodies import json_body
                params.update(await json_body(request))
            http_request.set(request)   # this handler's task's own context
            try:
                result = await handler(params, None)
            except RpcError as exc:
                raise http_error(exc) from None
            return web.json_response({"result": result})
        serve.__name__ = name.replace(".", "_")
        return serve

    # -- JSON-RPC ---------------------------------------------------------------------------
    async def dispatch(self, data: str, conn: Any) -> str | None:
        """One websocket message (a request or a batch) -> the answer to send, or None (only
        notifications were sent)."""
        try:
            obj = json.loads(data)
        except ValueError:
            return json.dumps(_error(-32700, "Parse error", None))
        if isinstance(obj, list):
            answers = [a for a in [await self.call(item, conn) for item in obj] if a is not None]
            return json.dumps(answers) if answers else None
        answer = await self.call(obj, conn)
        return json.dumps(answer) if answer is not None else None

    async def call(self, obj: Any, conn: Any) -> dict | None:
        req_id = obj.get("id") if isinstance(obj, dict) else None
        if not isinstance(obj, dict) or obj.get("jsonrpc") != "2.0":
            return _error(-32600, "Invalid Request", req_id)
        name = obj.get("method")
        if not isinstance(name, str):
            return None if "method" not in obj else _error(-32600, "Invalid Request", req_id)
        entry = self.methods.get(name)
        if entry is None:
            return _error(-32601, "Method not found", req_id)
        if conn is not None and not conn.authed and name not in OPEN_METHODS:
            return _error(_rpc_code(401), "Unauthorized", req_id)
        params = obj.get("params", {})
        if not isinstance(params, dict):
            return _error(-32602, "Invalid params:", req_id)
        try:
            result = await entry.handler(params, conn)
        except RpcError as exc:
            return _error(_rpc_code(exc.code), exc.message, req_id)
        except ApiError as exc:
            return _error(_rpc_code(exc.status), exc.message, req_id)
        except Exception as exc:  # our fault: said as Moonraker says it, and logged
            log.exception("JSON-RPC %s", name)
            return _error(500, f"internal error ({type(exc).__name__}): {exc}", req_id)
        return None if req_id is None else {"jsonrpc": "2.0", "result": result, "id": req_id}


def _error(code: int, message: str, req_id: Any) -> dict:
    return {"jsonrpc": "2.0", "error": {"code": code, "message": message}, "id": req_id}


def notification(method: str, *params: Any) -> str:
    body: dict[str, Any] = {"jsonrpc": "2.0", "method": method}
    if params:
        body["params"] = list(params)
    return json.dumps(body)
