"""OctoPrint's small endpoints clients read on connecting: version, server, a minimal settings,
login (passive) and the current user, and the system commands (none).

The settings hold what clients look for, no more: Cura reads ``feature.sdSupport``,
``webcam`` and ``gcodeAnalysis``; Home Assistant reads ``plugins.discovery.upnpUuid`` as the
printer's unique id (kept in the database, so it survives restarts) and ``webcam``. c5xd has no
user accounts: whoever holds a key acts as the user the key was granted to (``c5xd`` for the
keys in the config and for trusted networks).
"""
from __future__ import annotations

import secrets
import uuid
from typing import TYPE_CHECKING

from aiohttp import web

from c5xd import __version__
from c5xd.http.errors import ApiError, not_found
from .common import API_VERSION, SERVER_VERSION, TAG, no_content

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from .profiles import PrinterProfile

UUID_SETTING = "octoprint.uuid"
DEFAULT_USER = "c5xd"
MAX_SESSIONS = 256
PERMISSIONS = ["STATUS", "CONNECTION", "CONTROL", "FILES_LIST", "FILES_UPLOAD",
               "FILES_DOWNLOAD", "FILES_DELETE", "FILES_SELECT", "PRINT", "GCODE_VIEWER",
               "MONITOR_TERMINAL", "WEBCAM"]


class ServerInfo:
    def __init__(self, server: "Daemon", profile: "PrinterProfile"):
        self.server = server
        self.profile = profile
        self.sessions: dict[str, str] = {}   # passive-login session -> user, newest last
        reg = server.register_endpoint
        reg("GET", "/api/version", self.handle_version, tag=TAG,
            summary="OctoPrint version (slicers' connection test)")
        reg("GET", "/api/server", self.handle_server, tag=TAG,
            summary="OctoPrint server information")
        reg("GET", "/api/settings", self.handle_settings, tag=TAG,
            summary="OctoPrint settings: the few that clients read")
        reg("POST", "/api/login", self.handle_login, tag=TAG,
            summary="OctoPrint login: passive (with the API key) answers the user")
        reg("POST", "/api/logout", self.handle_logout, tag=TAG, status=204,
            summary="OctoPrint logout (nothing to end: c5xd keeps no login sessions)")
        reg("GET", "/api/currentuser", self.handle_currentuser, tag=TAG,
            summary="OctoPrint: the user the API key acts as")
        reg("GET", "/api/system/commands", self.handle_system, tag=TAG,
            summary="OctoPrint system commands (none: c5xd does not shut its host down)")
        reg("GET", "/api/system/commands/{source}", self.handle_system_source, tag=TAG,
            summary="OctoPrint system commands of one source (none)")
        reg("POST", "/api/system/commands/{source}/{action}", self.handle_system_run, tag=TAG,
            status=204, summary="OctoPrint: run a system command (there are none: 404)")

    @property
    def unique_id(self) -> str:
        storage = self.server.storage
        value = storage.get_setting(UUID_SETTING)
        if not value:
            value = str(uuid.uuid4())
            storage.set_setting(UUID_SETTING, value)
        return value

    def user(self, request: web.Request) -> dict:
        from c5xd.http.auth import USER
        name = request.get(USER) or DEFAULT_USER
        return {"name": name, "active": True, "user": True, "admin": True, "apikey": None,
                "settings": {}, "groups": ["admins", "users"], "permissions": PERMISSIONS,
                "needs": {"group": ["admins", "users"], "role": [p.lower() for p in PERMISSIONS]},
                "roles": ["user", "admin"]}

    async def handle_version(self, request: web.Request) -> web.Response:
        return web.json_response({"api": API_VERSION, "server": SERVER_VERSION,
                                  "text": f"OctoPrint {SERVER_VERSION} (c5xd {__version__})"})

    async def handle_server(self, request: web.Request) -> web.Response:
        from c5xd.http.disk import DISK_KEY, describe
        # OctoPrint's two fields, and the state folder's free space (c5xd/http/disk.py)
        return web.json_response({"version": SERVER_VERSION, "safemode": None,
                                  "disk": describe(*request.app[DISK_KEY])})

    async def handle_settings(self, request: web.Request) -> web.Response:
        config = self.server.config
        name = self.profile.describe(request)["name"]
        materials = self.profile.machine.materials if self.profile.machine is not None else {}
        return web.json_response({
            "api": {"allowCrossOrigin": False},
            "appearance": {"name": name, "color": "default"},
            "feature": {"sdSupport": False, "temperatureGraph": True, "keyboardControl": False,
                        "modelSizeDetection": False},
            "gcodeAnalysis": {"runAt": "never"},
            "serial": {"port": config.printer.port, "baudrate": config.printer.baud,
                       "autoconnect": True},
            "temperature": {"profiles": [
                {"name": key, "extruder": m.temperature, "bed": m.bed_temperature or 0,
                 "chamber": None} for key, m in materials.items()]},
            "webcam": {"webcamEnabled": False, "timelapseEnabled": False, "streamUrl": "",
                       "snapshotUrl": "", "snapshotSslValidation": True, "flipH": False,
                       "flipV": False, "rotate90": False, "bitrate": ""},
            "plugins": {"discovery": {"upnpUuid": self.unique_id, "publicHost": None,
                                      "publicPort": None, "httpUsername": "", "httpPassword": "",
                                      "pathPrefix": "/"},
                        "tracking": {"enabled": False, "unique_id": self.unique_id}}})

    async def handle_login(self, request: web.Request) -> web.Response:
        from c5xd.http.bodies import json_body
        if request.content_type == "application/x-www-form-urlencoded":
            # OctoPrint takes form values too (its own client posts a form)
            from c5xd.http.bodies import read_limited
            from urllib.parse import parse_qsl
            raw = await read_limited(request, 64 * 1024, "a login form")
            body = dict(parse_qsl(raw.decode("utf-8", "replace")))
        else:
            body = await json_body(request) if request.can_read_body else {}
        if "user" in body or "pass" in body:
            raise ApiError(403, "forbidden", "c5xd has no user accounts: send an API key "
                                             "(X-Api-Key) and log in passively")
        user = self.user(request)
        # the session is what a push-socket client sends back as {"auth": "name:session"}
        session = secrets.token_hex(16)
        self.sessions[session] = user["name"]
        while len(self.sessions) > MAX_SESSIONS:
            self.sessions.pop(next(iter(self.sessions)))
        user.update(session=session, _is_external_client=False, _login_mechanism="apikey")
        return web.json_response(user)

    async def handle_logout(self, request: web.Request) -> web.Response:
        return no_content()

    async def handle_currentuser(self, request: web.Request) -> web.Response:
        user = self.user(request)
        return web.json_response({"name": user["name"], "permissions": user["permissions"],
                                  "groups": user["groups"]})

    async def handle_system(self, request: web.Request) -> web.Response:
        return web.json_response({"core": [], "custom": []})

    async def handle_system_source(self, request: web.Request) -> web.Response:
        if request.match_info["source"] not in ("core", "custom"):
            raise not_found(f"no system command source {request.match_info['source']!r}")
        return web.json_response([])

    async def handle_system_run(self, request: web.Request) -> web.Response:
        raise not_found(f"Command {request.match_info['source']}:{request.match_info['action']} "
                        f"not found: c5xd defines no system commands")
