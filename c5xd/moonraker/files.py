"""Moonraker's file manager, as far as the ``gcodes`` root: c5xd's G-code jobs.

A path is the one OctoPrint's door gives the same job (c5xd/octoprint/files.py: an upload keeps
its path, c5xd's own jobs appear under ``c5xd/<name>-<id>.gcode``), so a file shows under one
name whichever front end looks; a conformal job appears once it is sliced to G-code. Only the
``gcodes`` root exists.
"""
from __future__ import annotations

import shutil
from typing import TYPE_CHECKING, Any

from .rpc import RpcError

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from c5xd.octoprint.files import Files as OctoFiles
    from .rpc import Registry

ROOTS = ("gcodes",)


def octo_files(server: "Daemon") -> "OctoFiles":
    from c5xd.octoprint import OctoPrintCompat
    return server.lookup(OctoPrintCompat).files


def job_path(server: "Daemon", job: dict) -> str | None:
    return octo_files(server).path_of(job)


class FileManager:
    def __init__(self, server: "Daemon", rpc: "Registry"):
        self.server = server
        rpc.method("server.files.list", self.list_files, ("GET", "/server/files/list"),
                   summary="every G-code job of the gcodes root, as {path, modified, size, "
                           "permissions}",
                   params={"root": {"type": "string", "enum": list(ROOTS),
                                    "description": "the root (gcodes, the default)"}})
        rpc.method("server.files.get_directory", self.get_directory,
                   ("GET", "/server/files/directory"),
                   summary="one folder of the gcodes root: its folders and files, disk usage",
                   params={"path": {"type": "string", "pattern": "^/?gcodes(/.*)?$",
                                    "description": "gcodes, or gcodes/<folder> (the default)"}})
        rpc.method("server.files.metadata", self.metadata, ("GET", "/server/files/metadata"),
                   summary="a file's size, dates, its slicer's time and filament estimates, "
                           "when it last printed",
                   params={"filename": {"type": "string", "pattern": "[^/]",
                                        "required": True,
                                        "description": "the file's path in the gcodes root"}})
        rpc.method("server.files.roots", self.roots, ("GET", "/server/files/roots"),
                   summary="the registered roots (gcodes)")

    @staticmethod
    def check_root(params: dict) -> str:
        root = params.get("root", "gcodes")
        if root not in ROOTS:
            # Moonraker: a 400 "Invalid root request: <root>"
            raise RpcError(400, f"Invalid root request: {root}")
        return root

    def _files(self) -> list[dict]:
        """Every file of the gcodes root: {path, modified, size, permissions}."""
        files = octo_files(self.server)
        out = []
        for path, jobs in sorted(files.index().items()):
            stat = files.gcode_path(jobs[0]).stat()
            out.append({"path": path, "modified": round(stat.st_mtime, 3),
                        "size": stat.st_size, "permissions": "rw"})
        return out

    async def list_files(self, params: dict, conn: Any) -> list[dict]:
        self.check_root(params)
        return self._files()

    async def get_directory(self, params: dict, conn: Any) -> dict:
        path = params.get("path", "gcodes")
        if not isinstance(path, str):
            raise RpcError(400, f"Invalid path: {path!r}")
        root, _, folder = path.strip("/").partition("/")
        self.check_root({"root": root})
        prefix = f"{folder}/" if folder else ""
        dirs: dict[str, dict] = {}
        files = []
        for f in self._files():
            if not f["path"].startswith(prefix):
                continue
            rest = f["path"][len(prefix):]
            if "/" in rest:   # in a folder below: the folder, as new as its newest file
                name = rest.split("/", 1)[0]
                d = dirs.setdefault(name, {"dirname": name, "modified": 0.0, "size": 4096,
                                           "permissions": "rw"})
                d["modified"] = max(d["modified"], f["modified"])
            else:
                files.append({"filename": rest, "modified": f["modified"], "size": f["size"],
                              "permissions": "rw"})
        if folder and not dirs and not files:
            raise RpcError(400, f"Directory does not exist ({path})")
        usage = shutil.disk_usage(self.server.storage.jobs_dir)
        return {"dirs": sorted(dirs.values(), key=lambda d: d["dirname"]), "files": files,
                "disk_usage": {"total": usage.total, "used": usage.used, "free": usage.free},
                "root_info": {"name": root, "permissions": "rw"}}

    async def metadata(self, params: dict, conn: Any) -> dict:
        path = params.get("filename")
        if not isinstance(path, str) or not path.strip("/"):
            raise RpcError(-32602, "Invalid params: 'filename' must be a path in the gcodes root")
        path = path.strip("/").removeprefix("gcodes/")
        files = octo_files(self.server)
        jobs = files.index().get(path)
        if not jobs:
            raise RpcError(404, f"Metadata not available for <{path}>")   # Moonraker's words
        stat = files.gcode_path(jobs[0]).stat()
        # the slicer's own figures, as the file states them (c5xd/octoprint/analysis.py)
        analysed = files.analysis(jobs[0])
        printed = [j for j in jobs if j.get("started")]
        out: dict[str, Any] = {"filename": path, "size": stat.st_size,
                               "modified": round(stat.st_mtime, 3), "file_processors": [],
                               "thumbnails": [],
                               "print_start_time": printed[0]["started"] if printed else None,
                               "job_id": printed[0]["id"] if printed else None}
        if analysed.get("estimatedPrintTime") is not None:
            out["estimated_time"] = analysed["estimatedPrintTime"]
        if analysed.get("filament"):
            out["filament_total"] = round(sum(t["length"] for t in analysed["filament"].values()), 2)
        return out

    async def roots(self, params: dict, conn: Any) -> list[dict]:
        return [{"name": "gcodes", "path": str(self.server.storage.jobs_dir),
                 "permissions": "rw"}]
