"""Who is answering: ``server.info`` (with Klipper's state from our printer's), ``server.config``,
``printer.info`` and ``server.connection.identify``.

c5xd is Moonraker and Klipper at once here, so the Klipper side (``klippy_state``,
``printer.info``'s ``state``) is our printer's connection state in Klipper's words
(objects.klippy_state): connected and answering is ``ready``, an emergency stop ``shutdown``,
not connected ``startup`` (Klipper's word for "not ready yet", on which front ends wait and ask
again).
"""
from __future__ import annotations

import os
import socket
import sys
from typing import TYPE_CHECKING, Any

from c5xd import __version__
from .objects import klippy_state, server_state
from .rpc import RpcError, invalid_params

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from .rpc import Registry

# The Moonraker API release whose shapes these modules follow (moonraker/server.py API_VERSION)
API_VERSION = (1, 5, 0)
# What front ends compare against their minimum (Mainsail warns below its own): the Moonraker
# release this API matches, then who really answers
MOONRAKER_VERSION = f"v0.9.3-c5xd-{__version__}"
# Front ends ask a component's methods only when it is listed: Mainsail shows its history
# panel only with "history"; Fluidd's initComponents asks announcements and update_manager
COMPONENTS = ["klippy_apis", "file_manager", "proc_stats", "websockets", "database", "machine",
              "webcam", "history", "announcements", "update_manager"]
CLIENT_TYPES = ("web", "mobile", "desktop", "display", "bot", "agent", "other")


class ServerInfo:
    def __init__(self, server: "Daemon", rpc: "Registry", connections: Any):
        self.server = server
        self.connections = connections   # the websocket part: how many are open
        rpc.method("server.info", self.info, ("GET", "/server/info"),
                   summary="server and Klipper state (klippy_state from the printer's)")
        rpc.method("server.config", self.config, ("GET", "/server/config"),
                   summary="the server's configuration, in Moonraker's sections")
        rpc.method("printer.info", self.printer_info, ("GET", "/printer/info"),
                   summary="the printer host's state, in Klipper's words")
        rpc.method("server.connection.identify", self.identify,
                   summary="a websocket client names itself (websocket only)")
        rpc.method("server.webcams.list", self.webcams, ("GET", "/server/webcams/list"),
                   summary="the configured webcams (c5xd configures none)")

    async def info(self, params: dict, conn: Any) -> dict:
        state = server_state(self.server.printer.status())
        return {"klippy_connected": state != "disconnected", "klippy_state": state,
                "components": COMPONENTS, "failed_components": [],
                "registered_directories": ["config", "logs", "gcodes"], "warnings": [],
                "websocket_count": self.connections.count(),
                "moonraker_version": MOONRAKER_VERSION, "missing_klippy_requirements": [],
                "api_version": list(API_VERSION),
                "api_version_string": ".".join(map(str, API_VERSION))}

    async def config(self, params: dict, conn: Any) -> dict:
        cfg = self.server.config
        sections = {
            "server": {"host": cfg.server.host, "port": cfg.server.port,
                       "max_upload_size": cfg.limits.max_upload_mb},
            "file_manager": {"enable_object_processing": False, "queue_gcode_uploads": False},
            "authorization": {"trusted_clients": list(cfg.auth.trusted_networks),
                              "cors_domains": list(cfg.server.allowed_origins)}}
        return {"config": sections, "orig": sections, "files": []}

    async def printer_info(self, params: dict, conn: Any) -> dict:
        state, message = klippy_state(self.server.printer.status())
        return {"state": state, "state_message": message, "hostname": socket.gethostname(),
                "klipper_path": os.path.dirname(os.path.dirname(__file__)),
                "python_path": sys.executable, "process_id": os.getpid(),
                "user_id": os.getuid(), "group_id": os.getgid(),
                "log_file": "", "config_file": str(self.server.config.machine or ""),
                "software_version": f"c5xd-{__version__}", "cpu_info": f"{os.cpu_count()} core"}

    async def webcams(self, params: dict, conn: Any) -> dict:
        return {"webcams": []}

    def _authenticate(self, params: dict, conn: Any) -> None:
        """identify's ``access_token`` or ``api_key`` (a browser's page cannot put a key on the
        upgrade request): a key c5xd takes makes the socket authenticated; a wrong one is a
        401, as Moonraker answers it; none leaves it as it was. As in Moonraker, a token is
        checked always, an API key only on a socket not yet authenticated."""
        for name in ("access_token", "api_key"):
            key = params.get(name)
            if key is None or (name == "api_key" and conn.authed):
                continue
            user = self.server.authorizer.user_for(key) if isinstance(key, str) else None
            if user is None:
                raise RpcError(401, f"Invalid {name}")
            conn.authed, conn.user = True, user
            return
        if not conn.authed:
            raise RpcError(401, "Unauthorized")

    async def identify(self, params: dict, conn: Any) -> dict:
        if conn is None:
            raise RpcError(-32601, "Method not found for transport HTTP")
        missing = [k for k in ("client_name", "version", "type", "url") if k not in params]
        if missing:
            raise invalid_params(f"missing {', '.join(missing)}")
        if params["type"] not in CLIENT_TYPES:
            raise invalid_params(f"type {params['type']!r} is not one of {', '.join(CLIENT_TYPES)}")
        if conn.identity is not None:
            # Moonraker: identifying twice is an error
            raise RpcError(400, f"Connection already identified: {conn.identity['client_name']}")
        self._authenticate(params, conn)
        conn.identity = {k: params[k] for k in ("client_name", "version", "type", "url")}
        return {"connection_id": conn.id}
