"""OctoPrint's upload, ``POST /api/files/local``, as slicers send it.

Parts: ``file`` (the G-code), ``print`` and ``select`` (OctoPrint's true spellings), ``path``
(the folder), ``filename`` (a name to store it under), ``userdata`` (JSON kept with the file),
``noOverwrite``. What it does, as OctoPrint and better for a queue:

- without ``print`` the file is stored: a G-code job that waits, which the queue never starts;
- with ``print`` true *this* file prints now if the printer is free, else it goes first in the
  queue (OctoPrint would not print it at all); nothing else starts;
- ``select`` makes it the file ``/api/job`` start prints;
- the same path again replaces a waiting file (409 while it prints, or with ``noOverwrite``).

The answer is OctoPrint's 201 body with a ``Location`` header naming the file (Cura reads
it), plus c5xd's ``job``. Binary G-code is decoded to text first (``bgcode``).
"""
from __future__ import annotations

import shutil
from pathlib import Path
from typing import TYPE_CHECKING

from aiohttp import web

from c5xd.http.bodies import parse_json
from c5xd.http.errors import ApiError, bad_request, conflict
from c5xd.http.uploads import Part, read_multipart, safe_name
from c5xd.jobs.store import ACTIVE

from . import bgcode, state
from .common import GCODE_TYPES as TYPES, TAG, base_url, file_url, is_true
from .files import check_location, clean_folder

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from .files import Files

TEXT_PARTS = {"print", "select", "path", "filename", "userdata", "noOverwrite", "foldername"}
BINARY = ".bgcode"

BODY = {"multipart/form-data": {"schema": {"type": "object", "required": ["file"], "properties": {
    "file": {"type": "string", "format": "binary",
             "description": "G-code (.gcode, .gco, .g) or binary G-code (.bgcode)"},
    "print": {"type": "string", "description": "true (or yes, y, 1): print this file now if "
              "the printer is free, else next; otherwise it is stored and waits"},
    "select": {"type": "string", "description": "true: the file /api/job start prints"},
    "path": {"type": "string", "description": "the folder to keep it in"},
    "filename": {"type": "string", "description": "store under this name"},
    "userdata": {"type": "string", "description": "JSON kept with the file"},
    "noOverwrite": {"type": "string", "description": "true: 409 if the path exists"}}}}}


class Upload:
    def __init__(self, server: "Daemon", files: "Files"):
        self.server = server
        self.files = files
        server.register_endpoint(
            "POST", "/api/files/{location}", self.handle_upload, tag=TAG, status=201, body=BODY,
            summary="OctoPrint upload: store a G-code file (a waiting job), or print it")

    async def handle_upload(self, request: web.Request) -> web.Response:
        check_location(request.match_info["location"])

        async def accept(parts, text, staged):
            if "file" not in parts:
                if "foldername" in text:
                    raise bad_request("c5xd keeps no empty folders: upload a file with "
                                      "path=FOLDER to make one", "missing_parts")
                raise bad_request("No file to upload: missing part 'file'", "missing_parts")
            path, name = self.target(text, parts["file"].filename)
            userdata = self._userdata(text)
            job, old = await self.store(parts["file"], staged, path, name,
                                        is_true(text.get("noOverwrite", "false")),
                                        {"userdata": userdata} if userdata is not None else {})
            return job, old, path, name
        text, (job, old, path, name) = await self.receive(request, TEXT_PARTS,
                                                          "POST /api/files/local", accept)
        selected = self.files.selected()
        # OctoPrint reloads a selected file that an upload replaces
        reselect = old is not None and selected is not None and selected["id"] == old["id"]
        await self.drop_replaced(old)
        return self._answer(request, job, path, name,
                            reselect or is_true(text.get("select", "false")),
                            is_true(text.get("print", "false")))

    async def receive(self, request: web.Request, text_parts: set[str], endpoint: str, accept):
        """An upload's body streamed to a staging folder under the size and disk checks
        (c5xd/http/uploads.py), then ``accept(parts, text, staged)`` (which stores it, see
        :meth:`store`); the staging folder goes if anything fails. (the text parts, what
        ``accept`` answered). Both doors' uploads (this one and Moonraker's
        ``/server/files/upload``) come through here."""
        jobs = self.server.jobs
        limits = self.server.config.limits
        staged = jobs.staging_dir()
        try:
            parts = await read_multipart(
                request, staged, int(limits.max_upload_mb * 1024 * 1024), 64 * 1024, {"file"},
                text_parts, endpoint)
            text = {k: p.text(f"part {k!r}") for k, p in parts.items() if k in text_parts}
            return text, await accept(parts, text, staged)
        except BaseException:
            shutil.rmtree(staged, ignore_errors=True)
            raise

    async def store(self, upload: Part, staged: Path, path: str, name: str, no_overwrite: bool,
                    extra: dict | None = None) -> tuple[dict, dict | None]:
        """The uploaded file as a stored G-code job at ``path`` (the same checks whichever door
        it came in by: binary G-code decoded, the type, the G-code check, a waiting file at the
        path replaced, a printing one never); (the new job, the job it replaces or None, which
        :meth:`drop_replaced` removes)."""
        jobs = self.server.jobs
        if upload.path is None:
            raise bad_request("part 'file' must be a file upload", "invalid_gcode")
        self._may_replace(path, no_overwrite)    # before the check: refused at once
        if name.lower().endswith(BINARY) or bgcode.is_bgcode(upload.path):
            decoded = staged / "part-decoded"
            await bgcode.decode(upload.path, decoded, name)
            upload.path.unlink()
            upload.path = decoded
        elif not name.lower().endswith(TYPES):
            raise ApiError(415, "unsupported_media_type",
                           f"Could not upload {name!r}: not a G-code file (use .gcode, "
                           f".gco, .g or .bgcode)")
        upload.filename = name
        octo = {"path": path, **(extra or {})}
        replaced: list = []

        def admit() -> None:
            # again after the check, which took a while: the file the path holds now (one
            # that started printing meanwhile is never replaced), and from here the job is
            # created and the old one removed without a wait between
            replaced.append(self._may_replace(path, no_overwrite))
        job = await jobs.accept_gcode(upload, staged, None, {"octoprint": octo}, store=True,
                                      admit=admit)
        return job, replaced[0]

    async def drop_replaced(self, old: dict | None) -> None:
        """Remove the job an upload replaced (after :meth:`receive`: the staging folder is the
        new job's by then, which a failure here must not sweep)."""
        if old is not None:
            await self.server.jobs.remove(old["id"])  # replaced, as OctoPrint overwrites the file

    def _may_replace(self, path: str, no_overwrite: bool) -> dict | None:
        """The waiting file at ``path`` that an upload replaces (None: there is none); a 409
        if there is one that must stay."""
        old = self.files.current(path)
        if old is not None and no_overwrite:
            raise conflict("File already exists and noOverwrite was set", "exists")
        if old is not None and old["state"] in ACTIVE:
            raise conflict("Trying to overwrite file that is currently being printed",
                           "printing")
        return old if old is not None and old["state"] in ("queued", "slicing", "ready") else None

    def target(self, text: dict, uploaded: str | None) -> tuple[str, str]:
        """The file's path and name: ``path`` the folder, ``filename`` (or the upload's own
        name) the name, which may hold folders too."""
        given = (text.get("filename") or "").strip() or uploaded or "upload.gcode"
        given = given.replace("\\", "/")
        folder, _, base = given.rpartition("/")
        folder = "/".join(filter(None, [clean_folder(text.get("path")),
                                        clean_folder(folder, "filename")]))
        name = safe_name(base, "file name", "upload.gcode")
        return (f"{folder}/{name}" if folder else name), name

    @staticmethod
    def _userdata(text: dict):
        if "userdata" not in text:
            return None
        try:
            return parse_json(text["userdata"], "the part")
        except ApiError as exc:
            raise ApiError(exc.status, "invalid_userdata",
                           f"userdata contains invalid JSON: {exc.message}") from None

    def _answer(self, request: web.Request, job: dict, path: str, name: str, select: bool,
                start: bool) -> web.Response:
        printer = self.server.printer
        ready = state.operational(printer) and printer.run is None
        effective_select = (select or start) and ready
        if effective_select:
            self.files.select(job)
        started = start and self.server.queue.print_now_or_next(job) == "started"
        location = file_url(request, path)
        job = self.server.jobs.public(self.server.jobs.get(job["id"]))
        body = {"files": {"local": {"name": name, "path": path, "origin": "local",
                                    "refs": {"resource": location,
                                             "download": f"{base_url(request)}/api/jobs/"
                                                         f"{job['id']}/files/gcode"}}},
                "done": True, "effectiveSelect": effective_select, "effectivePrint": started,
                "job": job}
        return web.json_response(body, status=201, headers={"Location": location})

