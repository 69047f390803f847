"""Moonraker's file manager: the ``gcodes`` root, c5xd's G-code jobs (listing, one folder,
metadata), and the ``config`` and ``logs`` roots, folders on disk (roots.py). Uploads, downloads and the changes (delete, move, copy, folders) have their
own modules (upload.py, download.py, file_ops.py); filelist.py tells the sockets of changes.

A path is the one OctoPrint's door gives the same job (c5xd/octoprint/files.py: an upload keeps
its path, c5xd's own jobs appear under ``c5xd/<name>-<id>.gcode``), so a file shows under one
name whichever front end looks; a conformal job appears once it is sliced to G-code.

Metadata carries c5xd's own figures where it has them: ``estimated_time`` and
``filament_total`` from the firmware's motion planner over the file (c5xd/printer/progress.py,
planned once per file in a worker, the first ``metadata`` asking for it; until then the
slicer's own figures from its comments, and ``notify_filelist_changed`` ``modify_file`` says
when the planner's are in), and the slicer's preview images as ``thumbnails``.
"""
from __future__ import annotations

import asyncio
import logging
import shutil
from typing import TYPE_CHECKING, Any

from . import thumbnails
from .rpc import RpcError, boolean

log = logging.getLogger("c5xd.moonraker")

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from c5xd.octoprint.files import Files as OctoFiles
    from .rpc import Registry

ROOTS = ("gcodes", "config", "logs")
FILENAME = {"type": "string", "pattern": "[^/]", "required": True,
            "description": "the file's path in the gcodes root"}
FOLDERS = "moonraker.folders"   # setting: {path: modified} of folders made here (see Folders)


def octo_files(server: "Daemon") -> "OctoFiles":
    from c5xd.octoprint import OctoPrintCompat
    return server.lookup(OctoPrintCompat).files


def job_path(server: "Daemon", job: dict) -> str | None:
    return octo_files(server).path_of(job)


def clean_path(value: Any, what: str = "filename") -> str:
    """A file's path in the gcodes root as a client gives it (``gcodes/`` or a slash in front,
    or neither)."""
    if not isinstance(value, str) or not value.strip("/"):
        raise RpcError(-32602, f"Invalid params: '{what}' must be a path in the gcodes root")
    return value.strip("/").removeprefix("gcodes/")


class Folders:
    """The folders of the gcodes root that stay without a file in them. The root is a view of
    the job store, where a folder is the common path of its files; a front end also makes one
    before it uploads into it (``post_directory``, Mainsail's "New Folder"), and one stays when
    its last file is moved or deleted out of it, as a real folder does under Moonraker. Those
    are kept here (in c5xd's settings, so they survive a restart): a folder exists while it is
    kept or a file is in it."""

    def __init__(self, server: "Daemon"):
        self.storage = server.storage

    def kept(self) -> dict[str, float]:
        return dict(self.storage.get_setting(FOLDERS, {}) or {})

    def _save(self, kept: dict[str, float]) -> None:
        self.storage.set_setting(FOLDERS, dict(sorted(kept.items())))

    def exists(self, path: str, index: dict) -> bool:
        if not path:
            return True
        below = path + "/"
        return (any(k == path or k.startswith(below) for k in self.kept())
                or any(p.startswith(below) for p in index))

    def add(self, path: str, when: float | None = None) -> None:
        import time
        if path:
            kept = self.kept()
            kept.setdefault(path, round(time.time() if when is None else when, 3))
            self._save(kept)

    def under(self, path: str) -> list[str]:
        """The kept folders at ``path`` and below it."""
        return [k for k in self.kept() if k == path or k.startswith(path + "/")]

    def remove(self, path: str) -> None:
        """``path`` and every kept folder below it go."""
        self._save({k: v for k, v in self.kept().items()
                    if not (k == path or k.startswith(path + "/"))})

    def moved(self, source: str, dest: str, copy: bool = False) -> None:
        """The kept folders at and below ``source`` now (also, for a copy) under ``dest``."""
        kept = self.kept()
        for k in self.under(source):
            when = kept[k] if copy else kept.pop(k)
            kept.setdefault(dest + k[len(source):], when)
        self._save(kept)


class FileManager:
    def __init__(self, server: "Daemon", rpc: "Registry"):
        self.server = server
        self.folders = Folders(server)
        from .roots import DiskRoots
        self.disk = DiskRoots(server)
        self._planning: dict[str, asyncio.Task] = {}   # job id -> the planner on its file
        self.on_estimated = None   # called with a path once its planner figures are in
        rpc.method("server.files.list", self.list_files, ("GET", "/server/files/list"),
                   summary="every file of a root (gcodes: every G-code job), as {path, "
                           "modified, size, permissions}",
                   params={"root": {"type": "string", "enum": list(ROOTS),
                                    "description": "the root (gcodes, the default; config, "
                                                   "logs)"}})
        rpc.method("server.files.get_directory", self.get_directory,
                   ("GET", "/server/files/directory"),
                   summary="one folder of a root: its folders and files (with extended=true "
                           "each G-code file with its metadata), disk usage",
                   params={"path": {"type": "string",
                                    "pattern": "^/?(gcodes|config|logs)(/.*)?$",
                                    "description": "gcodes (the default), gcodes/<folder>, "
                                                   "config/..., logs/..."},
                           "extended": {"type": "boolean",
                                        "description": "true: each file entry carries its "
                                                       "metadata (server.files.metadata's "
                                                       "fields), as Fluidd asks"}})
        rpc.method("server.files.metadata", self.metadata, ("GET", "/server/files/metadata"),
                   summary="a file's size, dates, its slicer's time and filament estimates, "
                           "when it last printed",
                   params={"filename": FILENAME})
        rpc.method("server.files.metascan", self.metascan, ("POST", "/server/files/metascan"),
                   summary="a file's metadata read again (its preview images decoded anew, "
                           "the planner's figures waited for), as server.files.metadata answers",
                   params={"filename": FILENAME})
        rpc.method("server.files.roots", self.roots, ("GET", "/server/files/roots"),
                   summary="the registered roots (gcodes, config, logs)")
        rpc.method("server.files.thumbnails", self.list_thumbnails,
                   ("GET", "/server/files/thumbnails"),
                   summary="a file's preview images (its slicer's), with their paths",
                   params={"filename": FILENAME})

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
        root = self.check_root(params)
        if (disk := self.disk.get(root)) is not None:
            return await asyncio.to_thread(disk.list_files)
        return self._files()

    async def get_directory(self, params: dict, conn: Any) -> dict:
        path = params.get("path", "gcodes")
        extended = boolean(params, "extended")
        if not isinstance(path, str):
            raise RpcError(400, f"Invalid path: {path!r}")
        root, _, folder = path.strip("/").partition("/")
        self.check_root({"root": root})
        if (disk := self.disk.get(root)) is not None:
            from .roots import split
            return await asyncio.to_thread(disk.directory, split(path, "path")[1])
        folder = folder.strip("/")
        prefix = f"{folder}/" if folder else ""
        index = octo_files(self.server).index()
        if not self.folders.exists(folder, index):
            raise RpcError(400, f"Directory does not exist ({path})")
        dirs: dict[str, dict] = {}

        def subfolder(name: str, modified: float) -> None:
            d = dirs.setdefault(name, {"dirname": name, "modified": 0.0, "size": 4096,
                                       "permissions": "rw"})
            d["modified"] = max(d["modified"], modified)

        for kept, when in self.folders.kept().items():
            if kept.startswith(prefix) and kept != folder:
                subfolder(kept[len(prefix):].split("/", 1)[0], when)
        files = []
        for f in self._files():
            if not f["path"].startswith(prefix):
                continue
            rest = f["path"][len(prefix):]
            if "/" in rest:   # in a folder below: the folder, as new as its newest file
                subfolder(rest.split("/", 1)[0], f["modified"])
                continue
            entry = {"filename": rest, "modified": f["modified"], "size": f["size"],
                     "permissions": "rw"}
            if extended and f["path"] in index:
                # Moonraker lays the file's metadata over its entry (its own filename kept:
                # the name in this folder, not the path)
                meta = await self.describe(f["path"], index[f["path"]])
                meta.pop("filename", None)
                entry.update(meta)
            files.append(entry)
        usage = shutil.disk_usage(self.server.storage.jobs_dir)
        return {"dirs": sorted(dirs.values(), key=lambda d: d["dirname"]), "files": files,
                "disk_usage": {"total": usage.total, "used": usage.used, "free": usage.free},
                "root_info": {"name": root, "permissions": "rw"}}

    async def metadata(self, params: dict, conn: Any) -> dict:
        path = clean_path(params.get("filename"))
        files = octo_files(self.server)
        jobs = files.index().get(path)
        if not jobs:
            raise RpcError(404, f"Metadata not available for <{path}>")   # Moonraker's words
        return await self.describe(path, jobs)

    async def metascan(self, params: dict, conn: Any) -> dict:
        path = clean_path(params.get("filename"))
        jobs = octo_files(self.server).index().get(path)
        if not jobs:
            raise RpcError(404, f"File '{path}' does not exist")        # Moonraker's words
        # the pictures are decoded again; the planner's figures are kept while the file is
        # unchanged (they are the same figures), else planned now, and waited for: a scan
        # answers the metadata it made
        thumbnails.forget(self.server.storage.job_dir(jobs[0]["id"]))
        await self.server.progress.file_estimate(jobs[0]["id"])
        return await self.describe(path, jobs)

    async def describe(self, path: str, jobs: list[dict]) -> dict:
        """Moonraker's metadata of the file at ``path`` (``jobs``: those holding it, newest
        first)."""
        files = octo_files(self.server)
        job = jobs[0]
        gcode = files.gcode_path(job)
        stat = gcode.stat()
        printed = [j for j in jobs if j.get("started")]
        out: dict[str, Any] = {"filename": path, "size": stat.st_size,
                               "modified": round(stat.st_mtime, 3), "file_processors": [],
                               "print_start_time": printed[0]["started"] if printed else None,
                               "job_id": printed[0]["id"] if printed else None}
        planned = self.planned(job, path)
        # the slicer's own figures, as the file states them (c5xd/octoprint/analysis.py), where
        # the planner has not been over the file yet
        analysed = files.analysis(job)
        if planned is not None:
            out["estimated_time"] = planned["seconds"]
        elif analysed.get("estimatedPrintTime") is not None:
            out["estimated_time"] = analysed["estimatedPrintTime"]
        if planned is not None:      # what the moves feed, 0 for a file that extrudes nothing
            out["filament_total"] = planned["filament_mm"]
        elif analysed.get("filament"):
            out["filament_total"] = round(sum(t["length"] for t in analysed["filament"].values()), 2)
        material = (job.get("settings") or {}).get("material")
        if material:
            out["filament_name"] = material
        out["thumbnails"] = thumbnails.listed(path, await self.pictures(job))
        return out

    def planned(self, job: dict, path: str) -> dict | None:
        """The planner's figures of the job's file if they are in; else None, and they are
        asked for (once): ``on_estimated(path)`` when they are."""
        found = self.server.progress.known_estimate(job["id"])
        if found is None and job["id"] not in self._planning:
            self._planning[job["id"]] = asyncio.ensure_future(self._plan(job["id"], path))
        return found

    async def _plan(self, job_id: str, path: str) -> None:
        try:
            found = await self.server.progress.file_estimate(job_id)
        finally:
            self._planning.pop(job_id, None)
        if found is not None and self.on_estimated is not None:
            await self.on_estimated(path)

    async def pictures(self, job: dict) -> list[dict]:
        """The job's preview images (decoded once, in a thread: the G-code's first MiB)."""
        files = octo_files(self.server)
        try:
            return await asyncio.to_thread(thumbnails.extract, files.gcode_path(job),
                                           self.server.storage.job_dir(job["id"]))
        except OSError as exc:   # the job went meanwhile
            log.warning("thumbnails of job %s: %s", job["id"], exc)
            return []

    async def list_thumbnails(self, params: dict, conn: Any) -> list[dict]:
        path = clean_path(params.get("filename"))
        jobs = octo_files(self.server).index().get(path)
        if not jobs:
            return []    # Moonraker: no metadata, no thumbnails
        folder = path.rpartition("/")[0]
        return [{"width": t["width"], "height": t["height"], "size": t["size"],
                 "thumbnail_path": f"{folder}/{t['relative_path']}" if folder
                 else t["relative_path"]}
                for t in thumbnails.listed(path, await self.pictures(jobs[0]))]

    async def roots(self, params: dict, conn: Any) -> list[dict]:
        return [{"name": "gcodes", "path": str(self.server.storage.jobs_dir),
                 "permissions": "rw"},
                *({"name": r.name, "path": str(r.folder), "permissions": r.permissions}
                  for r in self.disk.roots.values())]
