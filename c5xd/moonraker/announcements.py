"""``server.announcements.*``: Moonraker's announcements come from RSS feeds of the Moonraker and
Klipper projects (its ``announcements`` component, a core one, so front ends ask on connect:
Fluidd's announcements store, Mainsail's notification menu). c5xd fetches no feeds, so there
is never an entry; the methods answer in Moonraker's shapes so a front end shows an empty list
rather than an error, and a dismiss names the entry it does not have, as Moonraker does."""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .rpc import RpcError, invalid_params

if TYPE_CHECKING:
    from .rpc import Registry


class Announcements:
    def __init__(self, rpc: "Registry"):
        rpc.method("server.announcements.list", self.list_entries,
                   ("GET", "/server/announcements/list"),
                   summary="announcements (c5xd subscribes to no feeds: none)")
        rpc.method("server.announcements.update", self.update,
                   ("POST", "/server/announcements/update"),
                   summary="refresh the feeds (none to refresh)")
        rpc.method("server.announcements.dismiss", self.dismiss,
                   ("POST", "/server/announcements/dismiss"),
                   summary="dismiss an entry (there are none)")
        rpc.method("server.announcements.feeds", self.feeds,
                   ("GET", "/server/announcements/feeds"),
                   summary="the subscribed feeds (none)")

    async def list_entries(self, params: dict, conn: Any) -> dict:
        return {"entries": [], "feeds": []}

    async def update(self, params: dict, conn: Any) -> dict:
        subs = params.get("subscriptions")
        if subs:   # Moonraker refuses a feed it is not subscribed to; c5xd has none
            name = subs[0] if isinstance(subs, list) else str(subs).split(",")[0]
            raise RpcError(400, f"No subscription for {name}")
        return {"entries": [], "modified": False}

    async def dismiss(self, params: dict, conn: Any) -> dict:
        entry_id = params.get("entry_id")
        if not isinstance(entry_id, str) or not entry_id:
            raise invalid_params("'entry_id' must be a non-empty string")
        raise RpcError(400, f"No key matching entry id: {entry_id}")

    async def feeds(self, params: dict, conn: Any) -> dict:
        return {"feeds": []}
