"""Moonraker's upload, ``POST /server/files/upload``, as Mainsail, Fluidd and the slicers'
Klipper mode send it: a multipart ``file``, ``root`` (gcodes), ``path`` (the folder), ``print``
(``true``: print it), ``checksum`` (its SHA-256, checked).

The upload becomes a job exactly as an OctoPrint upload does: the same reading of the body (size
limit, disk reserve, a 413 or 507 before it is stored), the same checks of the G-code, the same
naming (c5xd/octoprint/upload.py ``receive``, ``target``, ``store``: one path for both doors), a
waiting file at the same path replaced, a printing one never. With ``print=true`` the file
prints at once when the printer is free, else it goes first in the queue (``print_queued``),
as OctoPrint's door does. The answer is Moonraker's 201 ``{"item", "print_started",
"print_queued", "action"}`` with a ``Location`` header naming the file's download.
"""
from __future__ import annotations

import asyncio
import hashlib
import os
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import quote

from aiohttp import web

from c5xd.http.errors import ApiError, bad_request
from .rpc import TAG

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from .filelist import FileList
    from .files import FileManager

TEXT_PARTS = {"root", "path", "print", "checksum"}
BODY = {"multipart/form-data": {"schema": {"type": "object", "required": ["file"], "properties": {
    "file": {"type": "string", "format": "binary",
             "description": "G-code (.gcode, .gco, .g) or binary G-code (.bgcode)"},
    "root": {"type": "string", "enum": ["gcodes", "config"],
             "description": "the root (gcodes, the default: a job; config: a file as it is)"},
    "path": {"type": "string", "description": "the folder in the root"},
    "print": {"type": "string", "description": "true: print it now if the printer is free, "
              "else first in the queue"},
    "checksum": {"type": "string", "description": "the file's SHA-256 (hex): a 422 if it "
                 "differs"}}}}}


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(1024 * 1024):
            digest.update(chunk)
    return digest.hexdigest()


class MoonrakerUpload:
    def __init__(self, server: "Daemon", files: "FileManager", filelist: "FileList"):
        self.server = server
        self.files = files
        self.filelist = filelist
        server.register_endpoint(
            "POST", "/server/files/upload", self.handle, tag=TAG, status=201, body=BODY,
            summary="Moonraker upload: a G-code file into the gcodes root (a stored job, as an "
                    "OctoPrint upload), printed with print=true")

    async def handle(self, request: web.Request) -> web.Response:
        from c5xd.octoprint import OctoPrintCompat
        door = self.server.lookup(OctoPrintCompat).upload

        async def accept(parts, text, staged):
            root = text.get("root", "gcodes").strip().lower() or "gcodes"
            if root not in ("gcodes", "config"):
                # Moonraker's words (logs is read-only there too)
                raise ApiError(403 if root == "logs" else 400, "root_not_writable",
                               f"Root {root} not available" if root != "logs"
                               else "Destination path is read-only: logs")
            upload = parts.get("file")
            if upload is None:
                raise bad_request("No file to upload: missing part 'file'", "missing_parts")
            if upload.path is None:
                raise bad_request("part 'file' must be a file upload", "invalid_gcode")
            if not (upload.filename or "").strip():
                raise bad_request("Multipart filename omitted")     # Moonraker's words
            if text.get("checksum"):
                given = text["checksum"].strip().lower()
                found = await asyncio.to_thread(_sha256, upload.path)
                if given != found:
                    raise ApiError(422, "checksum_mismatch", f"File checksum mismatch: "
                                   f"expected {given}, calculated {found}")
            if root == "config":
                return await self._to_config(upload, staged, text.get("path"))
            # Moonraker's "path" is the folder and the upload's name the file: OctoPrint's
            # door reads them the same way (a name holding folders is refused in both)
            path, name = door.target({"path": text.get("path")}, upload.filename)
            job, old = await door.store(upload, staged, path, name, no_overwrite=False)
            return job, old, path
        text, stored = await door.receive(request, TEXT_PARTS, "POST /server/files/upload",
                                          accept)
        if isinstance(stored, dict):          # a file of the config root
            return web.json_response(stored, status=201)
        job, old, path = stored
        # held from here, not while the body streams in (other doors' changes are told
        # meanwhile); nothing waits between the job's creation and here, so the file list's
        # look after it comes after this
        async with self.filelist.change([]) as told:
            await door.drop_replaced(old)
            told.append(self.filelist.note("create_file", path))   # Moonraker's, replaced or not
            print_started = print_queued = False
            if text.get("print", "false").strip().lower() == "true":   # Moonraker's one spelling
                from .history import record_user
                outcome = self.server.queue.print_now_or_next(self.server.jobs.get(job["id"]))
                record_user(self.server, job["id"], request=request)
                print_started, print_queued = outcome == "started", outcome == "next"
        # the planner's figures for its metadata, ahead of the front end asking
        self.files.planned(job, path)
        stat = octo_gcode(self.server, job).stat()
        body = {"item": {"path": path, "root": "gcodes", "modified": round(stat.st_mtime, 3),
                         "size": stat.st_size, "permissions": "rw"},
                "print_started": print_started, "print_queued": print_queued,
                "action": "create_file"}
        location = (f"{request.scheme}://{request.host}/server/files/gcodes/"
                    f"{'/'.join(quote(p) for p in path.split('/'))}")
        return web.json_response(body, status=201, headers={"Location": location})


    async def _to_config(self, upload, staged: Path, folder: str | None) -> dict:
        """An upload into the config root (a theme's files for Mainsail, Fluidd's saved
        config): stored as it came, folders made, an existing file replaced; never over the
        machine config (403, roots.py)."""
        import shutil
        from .roots import split
        from .rpc import RpcError, http_error, notification
        disk = self.files.disk.get("config")
        try:
            _, rel = split("/".join(filter(None, ["config", (folder or "").strip("/"),
                                                  upload.filename.strip("/")])), "path")
            target = disk.writable_path(rel)
        except RpcError as exc:
            raise http_error(exc) from None

        def store() -> str | None:
            target.parent.mkdir(parents=True, exist_ok=True)
            if target.suffix.lower() in (".yaml", ".yml"):
                # checked where it will be (a machine config's base: and urdf: are relative
                # to it), under a name no listing shows, and put in place only if it is good
                checking = target.with_name(f".{target.name}.checking{target.suffix}")
                shutil.move(upload.path, checking)
                try:
                    if (why := check_yaml(checking, f"config/{rel}")) is not None:
                        return why
                    os.replace(checking, target)
                finally:
                    checking.unlink(missing_ok=True)
                    shutil.rmtree(staged, ignore_errors=True)
                return None
            shutil.move(upload.path, target)
            shutil.rmtree(staged, ignore_errors=True)
            return None
        if (why := await asyncio.to_thread(store)) is not None:
            raise bad_request(why, "invalid_config")
        body = {"item": disk.item(rel), "print_started": False, "print_queued": False,
                "action": "create_file"}
        await self.filelist.websockets.broadcast(notification(
            "notify_filelist_changed", {"action": "create_file", "item": body["item"]}))
        return body


MACHINE_KEYS = {"kind", "axes", "base", "urdf"}   # what only a machine config holds at its top


def check_yaml(path: Path, shown: str) -> str | None:
    """Why a YAML file uploaded into the config root is refused, or None: it must be YAML, and
    a machine config (c5xd's kind of file there) must be one c5xd would load, so an editor's
    slip is said at once, naming the line or the option, not when c5xd next starts on it."""
    import yaml
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        return f"{shown}: not UTF-8 text"
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        return f"{shown}: not valid YAML" + (f" at line {mark.line + 1}" if mark else "")
    if isinstance(raw, dict) and MACHINE_KEYS & raw.keys():
        from kinematics import load_machine
        try:
            load_machine(str(path))
        except (ValueError, OSError) as exc:
            return (f"{shown}: not a machine config c5xd can load: "
                    f"{str(exc).replace(path.name, Path(shown).name)}")
    return None


def octo_gcode(server: "Daemon", job: dict) -> Path:
    from .files import octo_files
    return octo_files(server).gcode_path(job)
