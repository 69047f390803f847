"""OctoPrint's files, as c5xd's G-code jobs: the listing, one file, select/print, copy, move,
delete.

An OctoPrint file is a path (``folder/name.gcode``) that can be printed again and again; a c5xd
job prints once and keeps its record. So a path names the *newest* job holding it: an upload
keeps its path (and ``userdata``) in the job's ``sources.octoprint``; c5xd's own jobs with
G-code appear under ``c5xd/<name>-<id>.gcode``. Printing a path whose job has finished makes a
new job from the same G-code (the old one stays in the history), and the path moves to it.

Which file is *selected* (OctoPrint's "loaded" file, started by ``/api/job`` start) is kept in
the settings table, so it survives a restart as OctoPrint's does not need to.
"""
from __future__ import annotations

import asyncio
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

from aiohttp import web

from c5xd.http.errors import ApiError, bad_request, conflict, not_found
from c5xd.http.uploads import safe_name
from c5xd.jobs.store import ACTIVE, FINAL
from . import analysis, state
from .common import GCODE_TYPES, TAG, base_url, command, file_url, is_true, no_content
from .folders import C5XD_FOLDER, Folders

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

SELECTED = "octoprint.selected"
LOCATIONS = ("local", "sdcard")


def check_location(location: str) -> None:
    if location not in LOCATIONS:
        raise not_found(f"no file location {location!r} (c5xd has 'local')")
    if location == "sdcard":
        raise not_found("SD support is disabled: c5xd keeps files on its host ('local')")


def clean_folder(folder: str | None, what: str = "path") -> str:
    """A folder path from a client, each part a safe name; '' for the top level."""
    parts = [p for p in (folder or "").replace("\\", "/").split("/") if p.strip()]
    if any(p.strip() in (".", "..") for p in parts):
        raise bad_request(f"{what} {folder!r} must not contain '.' or '..'")
    return "/".join(safe_name(p, what) for p in parts)


class Files:
    def __init__(self, server: "Daemon"):
        self.server = server
        self.folders = Folders(server.storage)
        self._analysis: dict[str, dict] = {}
        reg = server.register_endpoint
        reg("GET", "/api/files", self.handle_list_all, tag=TAG,
            params={"recursive": "true: folders with their contents"},
            summary="OctoPrint file list: every G-code job, uploads under their path")
        reg("GET", "/api/files/{location}", self.handle_list, tag=TAG,
            params={"recursive": "true: folders with their contents"},
            summary="OctoPrint file list of one location ('local')")
        reg("GET", "/api/files/{location}/{path:.+}", self.handle_one, tag=TAG,
            summary="OctoPrint: one file (or folder)")
        reg("POST", "/api/files/{location}/{path:.+}", self.handle_command, tag=TAG, status=204,
            also=(201,),
            summary="OctoPrint file command: select (and print), unselect, analyse, copy and "
                    "move (201 with the new file's name, path and refs)",
            body={"application/json": {"schema": {"type": "object", "required": ["command"],
                  "properties": {"command": {"type": "string", "enum": [
                                     "select", "unselect", "analyse", "copy", "move"]},
                                 "print": {"type": "boolean"},
                                 "destination": {"type": "string", "description":
                                                 "copy, move: the new path, or a folder to "
                                                 "put it in under its own name"}}}}})
        reg("DELETE", "/api/files/{location}/{path:.+}", self.handle_delete, tag=TAG, status=204,
            summary="OctoPrint: delete a file (its jobs) or a folder of uploads")

    # -- the path <-> job index -----------------------------------------------------------
    def gcode_path(self, job: dict) -> Path:
        from c5xd.jobs.files import FILES
        return self.server.storage.job_dir(job["id"]) / FILES["gcode"]

    def path_of(self, job: dict) -> str | None:
        octo = (job.get("sources") or {}).get("octoprint") or {}
        if octo.get("path"):
            return octo["path"]
        if not self.gcode_path(job).exists():
            return None
        return f"{C5XD_FOLDER}/{safe_name(job['name'] or 'job')}-{job['id']}.gcode"

    def index(self) -> dict[str, list[dict]]:
        """Every path, with the jobs holding it, newest first."""
        out: dict[str, list[dict]] = {}
        for job in sorted(self.server.storage.list_jobs(limit=100000),
                          key=lambda j: j["created"], reverse=True):
            path = self.path_of(job)
            if path is not None and self.gcode_path(job).exists():
                out.setdefault(path, []).append(job)
        return out

    def current(self, path: str) -> dict | None:
        jobs = self.index().get(path)
        return jobs[0] if jobs else None

    def selected(self) -> dict | None:
        job_id = self.server.storage.get_setting(SELECTED)
        return self.server.storage.get_job(job_id) if job_id else None

    def select(self, job: dict | None) -> None:
        self.server.storage.set_setting(SELECTED, job["id"] if job else None)

    def analysis(self, job: dict) -> dict:
        if job["id"] not in self._analysis:
            path = self.gcode_path(job)
            self._analysis[job["id"]] = analysis.analyse(path) if path.exists() else {}
        return self._analysis[job["id"]]

    # -- shapes ---------------------------------------------------------------------------
    def entry(self, request: web.Request, path: str, jobs: list[dict]) -> dict:
        job = jobs[0]
        name = path.rsplit("/", 1)[-1]
        octo = (job.get("sources") or {}).get("octoprint") or {}
        out = {"name": name, "display": name, "path": path, "type": "machinecode",
               "typePath": ["machinecode", "gcode"], "origin": "local",
               "size": self.gcode_path(job).stat().st_size, "date": int(job["created"]),
               "refs": {"resource": file_url(request, path),
                        "download": f"{base_url(request)}/api/jobs/{job['id']}/files/gcode"},
               "c5xd": {"job": job["id"], "state": job["state"]}}
        found = self.analysis(job)
        if found:
            out["gcodeAnalysis"] = found
        if "userdata" in octo:
            out["userdata"] = octo["userdata"]
        ended = [j for j in jobs if j["state"] in FINAL and j.get("started")]
        if ended:
            last = max(ended, key=lambda j: j["finished"] or 0)
            out["prints"] = {"success": sum(j["state"] == "done" for j in ended),
                             "failure": sum(j["state"] != "done" for j in ended),
                             "last": {"date": last["finished"], "success": last["state"] == "done",
                                      "printTime": round((last["finished"] or 0) - last["started"], 1)}}
        return out

    def tree(self, request: web.Request, recursive: bool, under: str = "") -> list[dict]:
        """The entries directly in folder ``under`` (with folders' contents if recursive)."""
        prefix = f"{under}/" if under else ""
        files, folders = [], set()
        for path, jobs in self.index().items():
            if not path.startswith(prefix):
                continue
            rest = path[len(prefix):]
            if "/" in rest:
                folders.add(rest.split("/", 1)[0])
            else:
                files.append(self.entry(request, path, jobs))
        folders |= {k[len(prefix):].split("/", 1)[0] for k in self.folders.kept()
                    if k.startswith(prefix)}
        for folder in sorted(folders):
            full = prefix + folder
            entry = {"name": folder, "display": folder, "path": full, "type": "folder",
                     "typePath": ["folder"], "origin": "local",
                     "refs": {"resource": file_url(request, full)}}
            if recursive:
                entry["children"] = self.tree(request, True, full)
            files.append(entry)
        return sorted(files, key=lambda e: (e["type"] != "folder", e["path"]))

    def _usage(self) -> dict:
        usage = shutil.disk_usage(self.server.storage.root)
        return {"free": usage.free, "total": usage.total}

    # -- reading --------------------------------------------------------------------------
    async def handle_list_all(self, request: web.Request) -> web.Response:
        recursive = is_true(request.query.get("recursive", "false"))
        return web.json_response({"files": self.tree(request, recursive), **self._usage()})

    async def handle_list(self, request: web.Request) -> web.Response:
        check_location(request.match_info["location"])
        return await self.handle_list_all(request)

    async def handle_one(self, request: web.Request) -> web.Response:
        check_location(request.match_info["location"])
        path = request.match_info["path"].strip("/")
        jobs = self.index().get(path)
        if jobs:
            return web.json_response(self.entry(request, path, jobs))
        recursive = is_true(request.query.get("recursive", "true"))
        children = self.tree(request, recursive, path)
        if not children and not self.folders.exists(path, {}):
            raise not_found(f"no file or folder {path!r}")
        name = path.rsplit("/", 1)[-1]
        return web.json_response({"name": name, "display": name, "path": path,
                                  "type": "folder", "typePath": ["folder"], "origin": "local",
                                  "refs": {"resource": file_url(request, path)},
                                  "children": children})

    # -- commands -------------------------------------------------------------------------
    async def printable(self, job: dict) -> dict:
        """The job to print for this file: itself while it waits, else a fresh copy."""
        if job["state"] in ("queued", "slicing", "ready"):
            return job
        return await self.duplicate(job, self.path_of(job))

    async def duplicate(self, job: dict, path: str) -> dict:
        """A new stored job with ``job``'s G-code, the file at ``path`` (a reprint's fresh copy
        at the same path, or a copy elsewhere)."""
        jobs = self.server.jobs
        staged = jobs.staging_dir()
        staged.mkdir(parents=True)
        try:
            # a large G-code file takes a while to copy: not on the event loop
            await asyncio.to_thread(shutil.copyfile, self.gcode_path(job),
                                    staged / self.gcode_path(job).name)
            sources = dict(job.get("sources") or {})
            sources["octoprint"] = {**(sources.get("octoprint") or {}), "path": path}
            return jobs.create("gcode", job["name"], staged, {}, sources, store=True)
        except BaseException:
            shutil.rmtree(staged, ignore_errors=True)
            raise

    def move(self, jobs: list[dict], path: str) -> None:
        """The file these jobs hold (its prints' records too) is at ``path`` from now on."""
        for job in jobs:
            sources = dict(job.get("sources") or {})
            sources["octoprint"] = {**(sources.get("octoprint") or {}), "path": path}
            self.server.storage.update_job(job["id"], sources=sources)

    def under(self, folder: str, index: dict | None = None) -> dict[str, list[dict]]:
        """The files in ``folder`` and the folders below it, each with its jobs."""
        return {p: jobs for p, jobs in (self.index() if index is None else index).items()
                if p.startswith(folder + "/")}

    def lookup(self, path: str, index: dict | None = None) -> tuple[dict[str, list[dict]], bool]:
        """(the file at ``path``, or the files of the folder there, each with its jobs; whether
        it is a folder): nothing found is ``({}, True)``."""
        index = self.index() if index is None else index
        if path in index:
            return {path: index[path]}, False
        return self.under(path, index), True

    async def remove_jobs(self, doomed: list[dict]) -> None:
        """Remove a file's (or a folder's) jobs; the store refuses one that started printing
        since the caller looked (409)."""
        for job in doomed:
            await self.server.jobs.remove(job["id"])
            self._analysis.pop(job["id"], None)

    async def select_and_print(self, job: dict, start: bool) -> tuple[dict, bool]:
        """Select a file's job and, if asked, print it; (the job, whether it started)."""
        if start:
            job = await self.printable(job)
        self.select(job)
        started = start and self.server.queue.print_now_or_next(job) == "started"
        return job, started

    async def handle_command(self, request: web.Request) -> web.Response:
        check_location(request.match_info["location"])
        path = request.match_info["path"].strip("/")
        name, body = await command(request, {"select": [], "unselect": [], "slice": [],
                                             "analyse": [], "copy": ["destination"],
                                             "move": ["destination"], "uploadSd": []})
        printer = self.server.printer
        if name == "unselect":
            if printer.run is not None:
                raise conflict("Printer is already printing, cannot unselect current file")
            self.select(None)
            return no_content()
        if name in ("copy", "move"):
            return await self._copy_or_move(request, name, path, body["destination"])
        job = self.current(path)
        if job is None:
            raise not_found(f"no file {path!r}")
        if name == "select":
            if printer.run is not None:
                raise conflict("Printer is already printing, cannot select a new file")
            start = is_true(body.get("print", False))
            if start and not state.operational(printer):
                raise conflict("Printer is not operational, cannot directly start printing")
            await self.select_and_print(job, start)
            return no_content()
        if name == "analyse":
            self._analysis.pop(job["id"], None)
            self.analysis(job)
            return no_content()
        if name == "slice":
            raise ApiError(415, "unsupported_media_type",
                           "Cannot slice file, not a model file: c5xd slices conformal jobs "
                           "submitted to POST /api/jobs (mesh, boundary, settings)")
        raise bad_request(f"command {name!r} is not supported by c5xd (select, unselect, analyse, "
                          "copy, move)")

    async def _copy_or_move(self, request: web.Request, name: str, path: str,
                            destination) -> web.Response:
        """OctoPrint's copy and move (its ``files.py`` rules): a destination that is a folder
        takes the file or folder under its own name; one already there is a 409; a file in use
        does not move. A copy is a new stored job with the same G-code, a move changes the
        path its jobs hold (their prints' records go with it)."""
        if not isinstance(destination, str) or not destination.strip("/ "):
            raise bad_request("'destination' must be a non-empty path")
        index = self.index()
        found, is_folder = self.lookup(path, index)
        folders = self.folders.every(index)
        if not found and path not in folders:
            raise not_found(f"no file or folder {path!r}")
        dest = clean_folder(destination, "'destination'")
        if dest in folders and dest != path:
            dest = f"{dest}/{path.rsplit('/', 1)[-1]}"
        if dest == path or (is_folder and dest.startswith(path + "/")):
            raise conflict(f"cannot {name} {path!r} onto itself")
        if dest in index or dest in folders:
            raise conflict("File or folder does already exist")
        targets = {p: dest + p[len(path):] for p in found}
        bad = [t for t in targets.values() if not t.lower().endswith(GCODE_TYPES)]
        if bad:
            raise ApiError(415, "unsupported_media_type", f"Could not {name} {path} to {dest}, "
                           f"invalid type: {bad[0]!r} is not a G-code file name (.gcode, .gco, .g)")
        if name == "copy":
            for source, jobs in found.items():
                await self.duplicate(jobs[0], targets[source])
            if is_folder:
                self.folders.moved(path, dest, copy=True)   # the empty folders in it too
        else:
            if any(j["state"] in ACTIVE for jobs in found.values() for j in jobs):
                raise conflict("Trying to move a file or folder that is currently in use")
            selected = self.selected()
            for source, jobs in found.items():
                if selected is not None and any(j["id"] == selected["id"] for j in jobs):
                    self.select(None)   # as OctoPrint: the file moved is no longer loaded
                self.move(jobs, targets[source])
            if is_folder:
                self.folders.moved(path, dest)
            self.folders.keep_parent(path)
            self.server.bus.emit("file:moved", path=path, dest=dest, folder=is_folder,
                                 paths=[*targets, *targets.values()])
        result = {"name": dest.rsplit("/", 1)[-1], "path": dest, "origin": "local",
                  "refs": {"resource": file_url(request, dest)}}
        if not is_folder:
            job = self.current(dest)
            result["refs"]["download"] = f"{base_url(request)}/api/jobs/{job['id']}/files/gcode"
        return web.json_response(result, status=201, headers={"Location": result["refs"]["resource"]})

    async def handle_delete(self, request: web.Request) -> web.Response:
        check_location(request.match_info["location"])
        path = request.match_info["path"].strip("/")
        index = self.index()
        doomed = index.get(path)
        folder = doomed is None
        if folder:
            if path == C5XD_FOLDER:
                raise conflict("c5xd's own jobs are removed one by one (or DELETE /api/jobs/{id})")
            gone = self.under(path, index)
            doomed = [j for jobs in gone.values() for j in jobs]
            if not doomed and not self.folders.under(path):
                raise not_found(f"no file or folder {path!r}")
        if any(j["state"] in ACTIVE for j in doomed):
            raise conflict("Trying to delete a file that is currently being printed")
        await self.remove_jobs(doomed)
        if folder:
            self.folders.remove(path)
            self.server.bus.emit("folder:changed", path=path, action="deleted", paths=list(gone))
        self.folders.keep_parent(path)
        return no_content()

    def make_folder(self, path: str) -> None:
        """OctoPrint's ``foldername`` upload: the folder (and those it is in) exists from now
        on (one there already is left as it is)."""
        if path.split("/", 1)[0] == C5XD_FOLDER:
            raise conflict("c5xd/ holds c5xd's own jobs: no folder is made there")
        index = self.index()
        if path in index:
            raise conflict(f"a file {path!r} is there already")
        if not self.folders.exists(path, index):
            self.folders.add(path)
            self.server.bus.emit("folder:changed", path=path, action="created", paths=[])
