"""Moonraker's file route, ``/server/files/<root>/<path>``: ``GET`` (and ``HEAD``) a file of the
gcodes root (its job's G-code, as an attachment under its name) or one of its preview images
(``<folder>/.thumbs/<stem>-<w>x<h>.png``, which Mainsail and Fluidd show), ``DELETE`` a file
(as ``server.files.delete_file``).

A browser opens a download by itself, without the key header: it carries ``?token=`` from
``access.oneshot_token`` (access.py), or the key as ``?api_key=``; otherwise the same checks as
every door (c5xd/http/auth.py). Ranges and conditional requests are aiohttp's
``FileResponse``, which reads the file off the event loop.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from aiohttp import web

from c5xd.http.errors import not_found
from c5xd.http.uploads import content_disposition
from . import thumbnails
from .rpc import TAG, RpcError, http_error

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from .file_ops import FileOps
    from .files import FileManager

ROUTE = "/server/files/{root:[^/]+}/{path:.+}"


class Downloads:
    def __init__(self, server: "Daemon", files: "FileManager", ops: "FileOps"):
        self.server = server
        self.files = files
        self.ops = ops
        server.register_endpoint(
            "GET", ROUTE, self.handle_get, tag=TAG, response_type="application/octet-stream",
            summary="Moonraker file download: a file of the gcodes root (its job's G-code) or "
                    "one of its preview images (.thumbs/...), or of the config or logs root; "
                    "?token= from access.oneshot_token")
        server.register_endpoint(
            "DELETE", ROUTE, self.handle_delete, tag=TAG,
            summary="Moonraker: delete a file of the gcodes root (its jobs; not while it "
                    "prints) or of the config root")

    def _root(self, request: web.Request) -> str:
        root = request.match_info["root"]
        if root != "gcodes" and self.files.disk.get(root) is None:
            raise not_found(f"no file {root}/{request.match_info['path']}: no root {root}")
        return root

    def _on_disk(self, request: web.Request):
        """The file a config or logs path names (roots.py), or None for gcodes."""
        from .roots import split
        root = self._root(request)
        disk = self.files.disk.get(root)
        if disk is None:
            return None
        try:
            rel = split(f"{root}/{request.match_info['path']}", "path")[1]
            if rel in disk.virtual:
                return disk.virtual[rel]
            found = disk.path(rel)
        except RpcError as exc:
            raise http_error(exc) from None
        if not found.is_file():
            raise not_found(f"no file {root}/{request.match_info['path']}")
        return found

    async def handle_get(self, request: web.Request) -> web.StreamResponse:
        from .files import octo_files
        if (found := self._on_disk(request)) is not None:
            if callable(found):      # a file made when read (the daemon's log)
                body, _ = found()
                return web.Response(body=body, content_type="text/plain", headers={
                    "Content-Disposition": content_disposition(
                        request.match_info["path"].rsplit("/", 1)[-1])})
            return web.FileResponse(found, headers={
                "Content-Disposition": content_disposition(found.name)})
        path = request.match_info["path"].strip("/")
        files = octo_files(self.server)
        jobs = files.index().get(path)
        if jobs:
            gcode = files.gcode_path(jobs[0])
            return web.FileResponse(gcode, headers={
                "Content-Disposition": content_disposition(path.rsplit("/", 1)[-1])})
        picture = await self._picture(path)
        if picture is not None:
            return web.FileResponse(picture)
        raise not_found(f"no file gcodes/{path}")

    async def _picture(self, path: str):
        """The preview image a thumbnail path names, or None."""
        from .files import octo_files
        served = thumbnails.parse_served(path)
        if served is None:
            return None
        folder, stem, name = served
        prefix = f"{folder}/" if folder else ""
        files = octo_files(self.server)
        for candidate, jobs in files.index().items():
            rest = candidate[len(prefix):] if candidate.startswith(prefix) else None
            if rest is None or "/" in rest or rest.rpartition(".")[0] != stem:
                continue
            found = await self.files.pictures(jobs[0])
            if any(f["file"] == name for f in found):
                return self.server.storage.job_dir(jobs[0]["id"]) / thumbnails.FOLDER / name
        return None

    async def handle_delete(self, request: web.Request) -> web.Response:
        root = self._root(request)
        path = request.match_info["path"].strip("/")
        try:
            result = await self.ops.delete_file({"path": f"{root}/{path}"}, None)
        except RpcError as exc:
            raise http_error(exc) from None
        return web.json_response({"result": result})
