"""OctoPrint-compatible endpoints, so slicers' "send to printer" can upload G-code to c5xd.

PrusaSlicer, OrcaSlicer and Cura talk to OctoPrint with ``GET /api/version`` (to test the
connection) and ``POST /api/files/local`` (multipart part ``file``, optional ``print``), with the
key in ``X-Api-Key``. An upload becomes a plain G-code job at the end of the queue.
"""
from __future__ import annotations

import shutil
from typing import TYPE_CHECKING

from aiohttp import web

from . import __version__
from .uploads import read_multipart

if TYPE_CHECKING:
    from .server import Server

OCTOPRINT_API = "0.1"


class OctoPrintCompat:
    def __init__(self, server: "Server"):
        self.server = server
        reg = server.register_endpoint
        reg("GET", "/api/version", self.handle_version, tag="octoprint",
            summary="OctoPrint-compatible version (for slicers' connection test)")
        reg("POST", "/api/files/local", self.handle_upload, tag="octoprint", status=201,
            summary="OctoPrint-compatible G-code upload: becomes a G-code job in the queue",
            body={"multipart/form-data": {"schema": {"type": "object", "required": ["file"],
                  "properties": {"file": {"type": "string", "format": "binary"},
                                 "print": {"type": "string", "description": "true: start the "
                                           "queue so the job prints when it is its turn"},
                                 "select": {"type": "string"}, "path": {"type": "string"}}}}})

    async def handle_version(self, request: web.Request) -> web.Response:
        return web.json_response({"api": OCTOPRINT_API, "server": "1.10.0",
                                  "text": f"OctoPrint (c5xd {__version__})"})

    async def handle_upload(self, request: web.Request) -> web.Response:
        jobs = self.server.jobs
        limits = self.server.config.limits
        staged = jobs.staging_dir()
        try:
            parts = await read_multipart(
                request, staged, int(limits.max_upload_mb * 1024 * 1024), 4096, {"file"},
                {"print", "select", "path"}, "POST /api/files/local")
            if "file" not in parts:
                from .errors import bad_request
                raise bad_request("missing part 'file' (the G-code to upload)", "missing_parts")
            start = parts.get("print")
            gcode = parts["file"]
            gcode.name = "gcode"
            job = await jobs.accept_gcode(gcode, staged, None)
        except BaseException:
            shutil.rmtree(staged, ignore_errors=True)
            raise
        if start is not None and start.text("part 'print'").strip().lower() == "true":
            self.server.queue._set("running")
            self.server.queue.kick()
        name = (job.get("sources") or {}).get("gcode") or job["name"]
        base = f"{request.scheme}://{request.host}"
        return web.json_response(status=201, data={
            "done": True,
            "files": {"local": {"name": name, "origin": "local", "path": name,
                                "refs": {"resource": f"{base}/api/jobs/{job['id']}",
                                         "download": f"{base}/api/jobs/{job['id']}/files/gcode"}}},
            "job": job})
