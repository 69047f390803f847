"""Moonraker's database (``server.database.*``): the front ends keep their own settings in it
(Mainsail its whole UI state under the ``mainsail`` namespace, and waits for it on connect).

Kept in c5xd's SQLite (the settings table, one row holding every namespace: a front end's
settings are kilobytes), so they survive a restart. A key is a dotted path into its namespace
(``"general.printername"``) or a list of its parts, as in Moonraker; a namespace left empty by
a delete is gone.
"""
from __future__ import annotations

import copy
from typing import TYPE_CHECKING, Any

from .rpc import RpcError, invalid_params

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from .rpc import Registry

SETTING = "moonraker.database"
_NAMESPACE = {"type": "string", "minLength": 1, "description": "the namespace",
              "required": True}
_KEY = {"type": "string", "pattern": "^[^.]+(\\.[^.]+)*$", "description": "a dotted key"}


def _parts(key: Any) -> list[str]:
    if isinstance(key, str) and key and all(key.split(".")):
        return key.split(".")
    if isinstance(key, list) and key and all(isinstance(k, str) and k for k in key):
        return list(key)
    raise invalid_params(f"key must be a dotted string or a list of strings (got {key!r})")


def _namespace(params: dict) -> str:
    ns = params.get("namespace")
    if not isinstance(ns, str) or not ns:
        raise invalid_params("'namespace' must be a non-empty string")
    return ns


class Database:
    def __init__(self, server: "Daemon", rpc: "Registry"):
        self.storage = server.storage
        rpc.method("server.database.list", self.list_namespaces, ("GET", "/server/database/list"),
                   summary="the namespaces")
        item = "/server/database/item"
        rpc.method("server.database.get_item", self.get_item, ("GET", item),
                   summary="a namespace's value, or one key's", params={
                       "namespace": _NAMESPACE, "key": {**_KEY, "description": "a dotted key "
                                                        "(none: the whole namespace)"}})
        rpc.method("server.database.post_item", self.post_item, ("POST", item),
                   summary="set a key's value (a JSON body: namespace, key, value)")
        rpc.method("server.database.delete_item", self.delete_item, ("DELETE", item),
                   summary="delete a key; answers its value", params={
                       "namespace": _NAMESPACE, "key": {**_KEY, "required": True}})

    def _load(self) -> dict:
        return self.storage.get_setting(SETTING, {}) or {}

    async def list_namespaces(self, params: dict, conn: Any) -> dict:
        return {"namespaces": sorted(self._load()), "backups": []}

    async def get_item(self, params: dict, conn: Any) -> dict:
        ns, db = _namespace(params), self._load()
        if ns not in db:
            raise RpcError(404, f"Namespace '{ns}' not found")
        value, key = db[ns], params.get("key")
        if key is not None:
            for part in _parts(key):
                if not isinstance(value, dict) or part not in value:
                    raise RpcError(404, f"Key '{key}' in namespace '{ns}' not found")
                value = value[part]
        return {"namespace": ns, "key": key, "value": value}

    async def post_item(self, params: dict, conn: Any) -> dict:
        ns = _namespace(params)
        if "value" not in params:
            raise invalid_params("'value' is required")
        parts, value = _parts(params.get("key")), params["value"]
        db = self._load()
        node = db.setdefault(ns, {})
        for part in parts[:-1]:
            if not isinstance(node.get(part), dict):
                node[part] = {}
            node = node[part]
        node[parts[-1]] = copy.deepcopy(value)
        self.storage.set_setting(SETTING, db)
        return {"namespace": ns, "key": params["key"], "value": value}

    async def delete_item(self, params: dict, conn: Any) -> dict:
        ns, key = _namespace(params), params.get("key")
        parts, db = _parts(key), self._load()
        node = db.get(ns)
        for part in parts[:-1]:
            node = node.get(part) if isinstance(node, dict) else None
        if not isinstance(node, dict) or parts[-1] not in node:
            raise RpcError(404, f"Key '{key}' in namespace '{ns}' not found")
        value = node.pop(parts[-1])
        if not db[ns]:
            del db[ns]
        self.storage.set_setting(SETTING, db)
        return {"namespace": ns, "key": key, "value": value}
