"""Changes to the gcodes root: ``server.files.delete_file``, ``move``, ``copy``,
``post_directory`` and ``delete_directory``, in our namespace (c5xd's jobs; files.py).

- **delete_file**: the file's jobs go (the waiting one and the records of its earlier prints,
  as OctoPrint's door deletes a file); a file printing now is refused with Moonraker's 403
  "File currently in use".
- **move**: the file (a folder: every file in it) is at the new path from now on, its earlier
  prints' records with it; a waiting file at the destination is replaced, as Moonraker
  overwrites it; a printing source or destination is refused (403). A destination that is a
  folder takes the file under its own name. The new name must be G-code (.gcode, .gco, .g):
  anything else would leave the root.
- **copy**: a new stored job with the same G-code at the destination (a folder: each file).
- **folders** are the common paths of their files, as in OctoPrint's door, and the folders
  kept without a file (files.py ``Folders``): one ``post_directory`` made, or one whose last
  file was moved or deleted out of it (a real folder stays, under Moonraker). A folder is made
  in a folder that exists, not twice, and not in ``c5xd/``; ``delete_directory`` removes an
  empty one, and one with files or folders in it with ``force`` (Moonraker's rule), never one
  printing, and not ``c5xd/``, whose jobs are c5xd's own (removed one by one through its API).

Each answers Moonraker's ``{"item", "action"}`` (``source_item`` for a move) and is told to
every socket as ``notify_filelist_changed`` (filelist.py).
"""
from __future__ import annotations

import asyncio
import os
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

from c5xd.http.uploads import safe_name
from c5xd.jobs.store import ACTIVE
from .files import octo_files
from .rpc import RpcError, boolean, invalid_params

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from .filelist import FileList
    from .files import Folders
    from .roots import DiskRoots
    from .rpc import Registry

GCODE_TYPES = (".gcode", ".gco", ".g")
IN_USE = "File currently in use"      # Moonraker's words, with its 403


def root_path(value: Any, what: str) -> str:
    """A path of a request (``gcodes/...``) -> the path in the gcodes root ('' for the root
    itself); another root is Moonraker's 400."""
    if not isinstance(value, str) or not value.strip("/"):
        raise invalid_params(f"'{what}' must be a path such as gcodes/<file>")
    parts = [p for p in value.strip("/").split("/") if p]
    if parts[0] != "gcodes":
        raise RpcError(400, f"Invalid root path ({parts[0]})")        # Moonraker's words
    rest = parts[1:]
    if any(p in (".", "..") for p in rest):
        raise RpcError(400, f"Invalid path request, '{value}' is outside root 'gcodes'")
    for p in rest:
        safe_name(p, what)      # control characters: a 400 naming them
    return "/".join(rest)


class FileOps:
    def __init__(self, server: "Daemon", rpc: "Registry", filelist: "FileList",
                 folders: "Folders", disk: "DiskRoots"):
        self.server = server
        self.disk = disk
        self.filelist = filelist
        self.folders = folders
        path_param = {"type": "string", "pattern": "^/?(gcodes|config)/", "required": True}
        rpc.method("server.files.delete_file", self.delete_file,
                   summary="delete a file of the gcodes root (its jobs); 403 while it prints "
                           "(HTTP: DELETE /server/files/gcodes/<path>)")
        rpc.method("server.files.move", self.move, ("POST", "/server/files/move"),
                   summary="move or rename a file or folder of the gcodes root",
                   params={"source": {**path_param, "description": "gcodes/<path>"},
                           "dest": {**path_param, "description": "gcodes/<new path>, or a "
                                                                 "folder to move it into"}})
        rpc.method("server.files.copy", self.copy, ("POST", "/server/files/copy"),
                   summary="copy a file or folder of the gcodes root (a new stored job each)",
                   params={"source": {**path_param, "description": "gcodes/<path>"},
                           "dest": {**path_param, "description": "gcodes/<new path>"}})
        rpc.method("server.files.post_directory", self.post_directory,
                   ("POST", "/server/files/directory"),
                   summary="make a folder in the gcodes root (listed while empty)",
                   params={"path": {**path_param, "description": "gcodes/<folder>"}})
        rpc.method("server.files.delete_directory", self.delete_directory,
                   ("DELETE", "/server/files/directory"),
                   summary="delete a folder of the gcodes root: an empty one, or with its "
                           "files and folders (force=true)",
                   params={"path": {**path_param, "pattern": "^/?gcodes/+[^/]",
                                    "description": "gcodes/<folder> (not the root itself)"},
                           "force": {"type": "boolean", "description": "true: with its files "
                                     "and folders"}})

        rpc.method("server.files.zip", self.zip_files, ("POST", "/server/files/zip"),
                   summary="a zip archive of files and folders (each folder's own files) of "
                           "any root, written into the config root",
                   params={"items": {"type": "string", "required": True,
                                     "description": "root/path of each file or folder, "
                                                    "comma-separated (a JSON list in a body)"},
                           "dest": {"type": "string", "pattern": "^/?config/+[^/]",
                                    "description": "config/<name>.zip (default "
                                                   "config/collection-<date>-<time>.zip)"},
                           "store_only": {"type": "boolean",
                                          "description": "true: stored, not deflated"}})

    def _check_free(self, jobs: list[dict]) -> None:
        if any(j["state"] in ACTIVE for j in jobs):
            raise RpcError(403, IN_USE)

    # -- the config and logs roots (folders on disk, roots.py) -------------------------------
    async def _on_disk(self, action: str, params: dict) -> dict | None:
        """The change done, when its paths are in the config or logs root; None for gcodes."""
        from .rpc import notification
        from .roots import split
        keys = ("source", "dest") if action in ("move", "copy") else ("path",)
        paths = [split(params.get(k), k) for k in keys]
        disks = {r for r, _ in paths if self.disk.get(r) is not None}
        if not disks:
            return None             # gcodes (or a root that is not there: its own 400)
        if len({r for r, _ in paths}) > 1:
            raise RpcError(400, "c5xd moves and copies within a root: the gcodes root holds "
                                "its G-code jobs, config and logs their own files")
        disk = self.disk.get(paths[0][0])
        rel = paths[0][1]
        out: dict
        if action == "delete_file":
            disk.delete_file(rel)
            out = {"item": disk.item(rel), "action": "delete_file"}
        elif action == "post_directory":
            disk.mkdir(rel)
            out = {"item": disk.item(rel), "action": "create_dir"}
        elif action == "delete_directory":
            await disk.rmdir(rel, boolean(params, "force"))
            out = {"item": disk.item(rel), "action": "delete_dir"}
        else:
            copy = action == "copy"
            existed = disk.path(paths[1][1]).is_file() if paths[1][1] else False
            dest, is_dir = await disk.move_or_copy(rel, paths[1][1], copy)
            kind = "dir" if is_dir else "file"
            out = {"item": disk.item(dest),
                   "action": (f"move_{kind}" if not copy else "modify_file"
                              if existed and not is_dir else f"create_{kind}")}
            if not copy:
                out["source_item"] = {"path": rel, "root": disk.name}
        await self.filelist.websockets.broadcast(notification("notify_filelist_changed", out))
        return out

    # -- archives ---------------------------------------------------------------------------
    def _zip_sources(self, item: Any) -> list[tuple[Path, str]]:
        """(file on disk, its name in the archive ``root/path``) for one item: a file, or a
        folder's own files (not its folders', as Moonraker zips one)."""
        from .roots import split
        root, rel = split(item, "items")
        disk = self.disk.get(root)
        if disk is not None:
            found = disk.path(rel)
            if found.is_file():
                return [(found, f"{root}/{rel}")]
            if found.is_dir():
                return [(p, f"{root}/{p.relative_to(disk.folder).as_posix()}")
                        for p in sorted(found.iterdir()) if p.is_file()]
        elif root == "gcodes":
            files = octo_files(self.server)
            index = files.index()
            if rel in index:
                return [(files.gcode_path(index[rel][0]), f"gcodes/{rel}")]
            if self.folders.exists(rel, index):
                prefix = f"{rel}/" if rel else ""
                return [(files.gcode_path(jobs[0]), f"gcodes/{p}") for p, jobs in
                        sorted(index.items()) if p.startswith(prefix)
                        and "/" not in p[len(prefix):]]
        else:
            raise RpcError(400, f"Invalid root path ({root})")
        raise RpcError(400, f"No file/directory exists at '{item}'")

    async def zip_files(self, params: dict, conn: Any) -> dict:
        import time
        from .rpc import notification
        from .roots import split
        items = params.get("items")
        if isinstance(items, str):      # over HTTP's query: comma-separated, as Moonraker
            items = [i.strip() for i in items.split(",") if i.strip()]
        if not isinstance(items, list) or not items:
            raise RpcError(400, "At least one file or directory must be specified")
        dest = params.get("dest") or f"config/collection-{time.strftime('%Y%m%d-%H%M%S')}.zip"
        root, rel = split(dest, "dest")
        if root != "config":
            raise RpcError(400, f"Destination Root '{root}' is read-only" if root == "logs"
                           else f"Cannot create archive at '{dest}': archives go in the "
                                f"config root (gcodes holds G-code jobs)")
        disk = self.disk.get("config")
        target = disk.writable_path(rel)
        if target.is_dir():
            raise RpcError(400, f"Cannot create archive at '{dest}'.  Path exists as a "
                                f"directory.")
        if not target.parent.is_dir():
            raise RpcError(400, f"Cannot create archive at '{dest}'.  Parent directory does "
                                f"not exist.")
        sources = [found for item in items for found in self._zip_sources(item)]
        await asyncio.to_thread(_write_zip, sources, target, boolean(params, "store_only"))
        out = {"destination": disk.item(rel), "action": "zip_files"}
        await self.filelist.websockets.broadcast(notification(
            "notify_filelist_changed", {"action": "create_file", "item": out["destination"]}))
        return out

    # -- files ----------------------------------------------------------------------------
    async def delete_file(self, params: dict, conn: Any) -> dict:
        if (done := await self._on_disk("delete_file", params)) is not None:
            return done
        path = root_path(params.get("path"), "path")
        files = octo_files(self.server)
        jobs = files.index().get(path)
        if not jobs:
            raise RpcError(400, f"Invalid file path: gcodes/{path}")   # Moonraker's words
        self._check_free(jobs)
        note = self.filelist.note("delete_file", path)
        async with self.filelist.change([note]):
            await files.remove_jobs(jobs)
            self._keep_parent(path)
        return {"item": dict(note["item"]), "action": "delete_file"}

    def _keep_parent(self, path: str) -> None:
        """The folder a file left stays (not ``c5xd/``, a view of c5xd's own jobs)."""
        from c5xd.octoprint.files import C5XD_FOLDER
        parent = path.rpartition("/")[0]
        if parent and parent.split("/", 1)[0] != C5XD_FOLDER:
            self.folders.add(parent)

    def _sources(self, params: dict) -> tuple[str, str, dict[str, list[dict]], bool]:
        """(source, destination, the files moved or copied: {path: jobs}, whether the source
        is a folder), the destination's folder form resolved."""
        source = root_path(params.get("source"), "source")
        dest = root_path(params.get("dest"), "dest")
        if not source:
            raise RpcError(400, "Cannot move or copy the root folder")
        files = octo_files(self.server)
        index = files.index()
        found, is_dir = files.lookup(source, index)
        if not found and not self.folders.under(source):
            raise RpcError(400, f"File gcodes/{source} does not exist")
        dest_is_dir = self.folders.exists(dest, index)
        if dest_is_dir:       # into a folder, under its own name (shutil.move's rule)
            dest = "/".join(filter(None, [dest, source.rsplit("/", 1)[-1]]))
        if dest == source or (is_dir and dest.startswith(source + "/")):
            raise RpcError(400, f"Cannot move or copy gcodes/{source} onto itself")
        return source, dest, found, is_dir

    @staticmethod
    def _target(path: str, source: str, dest: str) -> str:
        return dest + path[len(source):]

    def _check_targets(self, targets: list[str], index: dict) -> list[dict]:
        """The jobs the destinations replace (a 403 if one prints, a 400 for a name that is
        not G-code)."""
        replaced = []
        for target in targets:
            if not target.lower().endswith(GCODE_TYPES):
                raise RpcError(400, f"gcodes/{target}: not a G-code file name (.gcode, .gco, "
                                    f".g): it would leave the gcodes root")
            replaced += index.get(target, [])
        self._check_free(replaced)
        return replaced

    async def move(self, params: dict, conn: Any) -> dict:
        if (done := await self._on_disk("move", params)) is not None:
            return done
        source, dest, found, is_dir = self._sources(params)
        files = octo_files(self.server)
        self._check_free([j for jobs in found.values() for j in jobs])
        moves = {p: self._target(p, source, dest) for p in found}
        replaced = self._check_targets(list(moves.values()), files.index())
        note = self.filelist.note("move_dir" if is_dir else "move_file", dest, source, is_dir)
        note["_covers"] = [*moves, *moves.values()]
        async with self.filelist.change([note]):
            await files.remove_jobs(replaced)
            for path, jobs in found.items():
                files.move(jobs, moves[path])
            if is_dir:
                self.folders.moved(source, dest)
                self.folders.add(dest)
            else:
                self._keep_parent(source)
        return {"item": {k: v for k, v in note["item"].items()},
                "source_item": note["source_item"], "action": note["action"]}

    async def copy(self, params: dict, conn: Any) -> dict:
        if (done := await self._on_disk("copy", params)) is not None:
            return done
        source, dest, found, is_dir = self._sources(params)
        files = octo_files(self.server)
        copies = {p: self._target(p, source, dest) for p in found}
        replaced = self._check_targets(list(copies.values()), files.index())
        exists = any(files.index().get(t) for t in copies.values())
        action = "create_dir" if is_dir else "modify_file" if exists else "create_file"
        note = self.filelist.note(action, dest, is_dir=is_dir)
        note["_covers"] = list(copies.values())
        async with self.filelist.change([note]):
            for path, jobs in found.items():
                await files.duplicate(jobs[0], copies[path])
            await files.remove_jobs(replaced)
            if is_dir:
                self.folders.moved(source, dest, copy=True)
                self.folders.add(dest)
        return {"item": dict(note["item"]), "action": action}

    # -- folders ----------------------------------------------------------------------------
    async def post_directory(self, params: dict, conn: Any) -> dict:
        from c5xd.octoprint.files import C5XD_FOLDER
        if (done := await self._on_disk("post_directory", params)) is not None:
            return done
        path = root_path(params.get("path"), "path")
        index = octo_files(self.server).index()
        if self.folders.exists(path, index) or path in index:
            raise RpcError(400, f"File exists: gcodes/{path}")    # Moonraker's (os.mkdir)
        parent = path.rpartition("/")[0]
        if not self.folders.exists(parent, index):
            raise RpcError(400, f"No such file or directory: gcodes/{parent} (make it first)")
        if path.split("/", 1)[0] == C5XD_FOLDER:
            raise RpcError(409, f"gcodes/{C5XD_FOLDER}/ shows c5xd's own jobs: no folders "
                                f"are made in it")
        note = self.filelist.note("create_dir", path, is_dir=True)
        async with self.filelist.change([note]):
            self.folders.add(path)
        return {"item": dict(note["item"]), "action": "create_dir"}

    async def delete_directory(self, params: dict, conn: Any) -> dict:
        from c5xd.octoprint.files import C5XD_FOLDER
        from c5xd.octoprint.common import is_true
        if (done := await self._on_disk("delete_directory", params)) is not None:
            return done
        path = root_path(params.get("path"), "path")
        if not path:
            raise RpcError(400, "Cannot delete root directory")       # Moonraker's words
        files = octo_files(self.server)
        found = files.under(path)
        kept = self.folders.under(path)
        if not found and not kept:
            raise RpcError(400, f"Directory does not exist (gcodes/{path})")
        if (found or kept != [path]) and not is_true(params.get("force", False)):
            raise RpcError(400, f"Directory not empty: gcodes/{path} (force=true deletes it "
                                f"with its {len(found)} file(s) and "
                                f"{len([k for k in kept if k != path])} folder(s))")
        if path == C5XD_FOLDER or path.startswith(C5XD_FOLDER + "/"):
            raise RpcError(409, "c5xd's own jobs are removed one by one (DELETE /api/jobs/{id})")
        doomed = [j for jobs in found.values() for j in jobs]
        self._check_free(doomed)
        note = self.filelist.note("delete_dir", path, is_dir=True)
        note["_covers"] = list(found)
        async with self.filelist.change([note]):
            await files.remove_jobs(doomed)
            self.folders.remove(path)
            self._keep_parent(path)
        return {"item": dict(note["item"]), "action": "delete_dir"}


def _write_zip(sources: list[tuple[Path, str]], target: Path, store_only: bool) -> None:
    """The archive written beside its place, then put there (a reader never sees half of one);
    each file once. Blocking: in a thread."""
    partial = target.with_name(f".{target.name}.partial")
    seen: set[str] = set()
    try:
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_STORED if store_only
                             else zipfile.ZIP_DEFLATED) as zf:
            for path, name in sources:
                if name not in seen:
                    seen.add(name)
                    zf.write(path, arcname=name)
        os.replace(partial, target)
    finally:
        partial.unlink(missing_ok=True)
