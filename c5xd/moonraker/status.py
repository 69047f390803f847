"""``printer.objects.list`` / ``query`` / ``subscribe``: the printer objects (objects.py) asked
for by name, whole (``null``) or by field, over HTTP (query only) and the websocket."""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .objects import PrinterObjects, eventtime
from .rpc import RpcError, invalid_params

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from .rpc import Registry


def wanted_objects(params: dict) -> dict[str, list[str] | None]:
    """``{"objects": {name: null | [field, ...]}}``, or the HTTP query string's
    ``?toolhead&extruder=target,temperature`` (every parameter an object)."""
    if "objects" in params:
        objects = params["objects"]
        if not isinstance(objects, dict):
            raise invalid_params("'objects' must be an object of {name: null or [fields]}")
        out: dict[str, list[str] | None] = {}
        for name, fields in objects.items():
            if fields is not None and not (isinstance(fields, list)
                                           and all(isinstance(f, str) for f in fields)):
                raise invalid_params(f"objects.{name} must be null or a list of field names")
            out[name] = fields
        return out
    # HTTP query string: each value a comma list of fields, empty for the whole object
    return {name: ([f for f in value.split(",") if f] or None) if isinstance(value, str) else None
            for name, value in params.items()}


class StatusApi:
    def __init__(self, server: "Daemon", rpc: "Registry", objects: PrinterObjects):
        self.server = server
        self.objects = objects
        rpc.method("printer.objects.list", self.list_objects, ("GET", "/printer/objects/list"),
                   summary="the printer objects there are")
        rpc.method("printer.objects.query", self.query, ("GET", "/printer/objects/query"),
                   ("POST", "/printer/objects/query"),
                   summary="the named objects' fields now")
        rpc.method("printer.objects.subscribe", self.subscribe,
                   summary="the named objects now, then their changed fields as "
                           "notify_status_update (websocket only)")

    async def list_objects(self, params: dict, conn: Any) -> dict:
        return {"objects": self.objects.names()}

    async def query(self, params: dict, conn: Any) -> dict:
        return {"eventtime": eventtime(), "status": self.objects.snapshot(wanted_objects(params))}

    async def subscribe(self, params: dict, conn: Any) -> dict:
        if conn is None:
            raise RpcError(-32601, "Method not found for transport HTTP")
        wanted = wanted_objects(params)
        status = self.objects.snapshot(wanted)
        conn.subscribe(wanted, status)   # an empty one ends the subscription, as in Moonraker
        return {"eventtime": eventtime(), "status": status}
