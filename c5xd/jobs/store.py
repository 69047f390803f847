"""Jobs: what a job is, its states, and the endpoints that create, change and remove them.

Two kinds: ``conformal`` (mesh + boundary + settings, sliced here) and ``gcode`` (uploaded, e.g.
a base part from PrusaSlicer). Files live under ``<state_dir>/jobs/<id>/`` with fixed names; the
database row is written after the files, so an accepted job is complete on disk.
"""
from __future__ import annotations

import asyncio
import shutil
import time
import uuid
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

from aiohttp import web
# Imported with the daemon, not on first use: importing the geometry stack takes most of a
# second, which would stall the event loop (and a print's stream) in the middle of a request.
from slicing import SliceInputError, SliceSettings

from c5xd.http.bodies import PAGING, json_body, page, parse_json, query_int
from c5xd.http.errors import ApiError, bad_request, conflict, not_found
from c5xd.http.openapi import comma_list
from c5xd.jobs import bundles
from c5xd.jobs.files import FILES, MESH_TYPES, mesh_file
from c5xd.http.uploads import NAME_SCHEMA, Part, content_disposition, read_multipart, safe_name

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

STATES = ("queued", "slicing", "ready", "printing", "paused", "done", "failed", "cancelled")
WAITING = ("queued", "slicing", "ready")          # in the queue, not yet printing
ACTIVE = ("printing", "paused")                    # on the printer
FINAL = ("done", "failed", "cancelled")
# The job state machine: the states each may go to (JobManager.transition writes them, and
# nothing else does). A finished or ready conformal job goes back to queued when its settings
# change (re-sliced); slicing goes back to queued when the daemon stops under it.
TRANSITIONS = {
    "queued": {"slicing", "cancelled", "failed"},
    "slicing": {"ready", "failed", "cancelled", "queued"},
    "ready": {"printing", "queued", "cancelled", "failed"},
    "printing": {"paused", "done", "failed", "cancelled"},
    "paused": {"printing", "done", "failed", "cancelled"},
    "done": {"queued"},
    "failed": {"queued"},
    "cancelled": {"queued"},
}

# /api/jobs/{id}, except that 'import' is not a job id: its own route (POST) answers other
# methods with 405 and the right Allow, rather than "no job with id 'import'"
JOB_PATH = "/api/jobs/{id:(?!import$)[^/]+}"
GCODE_EXTS = (".gcode", ".gco", ".g", ".nc", ".txt")

MULTIPART = {"multipart/form-data": {"schema": {"type": "object", "properties": {
    "mesh": {"type": "string", "format": "binary", "description": "STL, OBJ, PLY or 3MF, mm"},
    "boundary": {"type": "string", "format": "binary", "description": "the boundary file (JSON)"},
    "settings": {"$ref": "#/components/schemas/Settings"},
    "gcode": {"type": "string", "format": "binary", "description": "a plain G-code job"},
    "toolpath": {"type": "string", "format": "binary",
                 "description": "a tool-path file (as `c5x slice --toolpath` writes it, edited or not), "
                                "with the part `mesh`: turned into G-code for this printer with the checks "
                                "of `c5x gcode` (a 400 naming what is wrong), then a G-code job; its "
                                "`settings` take only tool, material, placement, units and allow_collision "
                                "(a collision allowed is named in the report and the G-code header)"},
    "base": {"type": "string", "format": "binary",
             "description": "with mesh and boundary: the base part's planar G-code (a slicer's, "
                            "rotary axes at zero), printed first; the conformal layers follow "
                            "on it in the same job, the mesh placed where the base was printed "
                            "(placement 'base' unless the settings say otherwise; refused more "
                            "than 1 mm off)"},
    "name": NAME_SCHEMA,
    "print": {"type": "string", "enum": ["true", "false"],
              "description": "true: print it once it is ready (sliced) and the printer is free, "
                             "as POST /api/jobs/{id}/start does; false (the default): it waits "
                             "at ready to be reviewed and started"}}},
    "example": {"gcode": "G28\nG1 X10 Y10 Z5 F3000\nM84\n", "name": "example"}}}


def print_part(part: Part | None) -> bool:
    """The submission's ``print`` part: exactly true or false (a typo never prints)."""
    if part is None:
        return False
    text = part.text("part 'print'").strip().lower()
    if text not in ("true", "false"):
        raise bad_request(f"part 'print' must be true or false, got {text[:40]!r}", "invalid_parts")
    return text == "true"


def _settings_json(parts: dict[str, Part]) -> Any:
    """The submission's ``settings`` part as JSON ({} when absent or blank)."""
    if "settings" not in parts:
        return {}
    text = parts["settings"].text("part 'settings'")
    try:
        return parse_json(text, "part 'settings'") if text.strip() else {}
    except ApiError as exc:
        raise bad_request(exc.message, "invalid_settings") from None


def _stage_mesh(mesh: Part, other: Part, staged: Path) -> tuple[str, Path]:
    """The mesh part (and its companion, both file uploads, checked) moved into the staging
    folder under a name its type says; (the client's file name, where it now is)."""
    for p in (mesh, other):
        if p.path is None:
            raise bad_request(f"part {p.name!r} must be a file upload", "invalid_parts")
    mesh_name = safe_name(mesh.filename, "mesh file name", "mesh.stl")
    ext = Path(mesh_name).suffix.lower().lstrip(".") or "stl"
    if ext not in MESH_TYPES:
        raise bad_request(f"mesh {mesh_name!r}: unknown mesh type '.{ext}' (use one of "
                          f"{', '.join(MESH_TYPES)})", "invalid_mesh")
    mesh_path = staged / f"mesh.{ext}"
    mesh.path.rename(mesh_path)
    return mesh_name, mesh_path


def new_id() -> str:
    return uuid.uuid4().hex[:12]


def parse_settings(data: Any, where: str = "settings", with_base: bool = False) -> dict:
    """Validate conformal settings (the options of ``c5x slice``); returns them all, filled in."""
    if not isinstance(data, dict):
        raise bad_request(f"{where} must be a JSON object of slicing options", "invalid_settings")
    try:
        parsed = SliceSettings.parse(data).model_dump()
    except SliceInputError as exc:
        raise bad_request(str(exc), "invalid_settings") from None
    if parsed.get("placement") == "base" and not with_base:
        raise bad_request(f"{where}: placement 'base' places the part onto a base part's G-code "
                          "print, which this job does not have; use auto, machine, identity or a "
                          "4x4 matrix", "invalid_settings")
    return parsed


class JobManager:
    def __init__(self, server: "Daemon"):
        self.server = server
        self.storage = server.storage
        self.limits = server.config.limits
        reg = server.register_endpoint
        reg("POST", "/api/jobs", self.handle_submit, tag="jobs", status=201, schema="Job",
            summary="Submit a job", body=MULTIPART,
            description="Conformal: parts `mesh`, `boundary`, `settings` (JSON, the options of "
                        "`c5x slice`). Plain G-code: a part `gcode`. Optional parts `name` and "
                        "`print` (`true`: print it once ready, unasked for otherwise unless "
                        "`queue.autostart` is on). The inputs are checked before the job is "
                        "accepted.")
        reg("GET", "/api/jobs", self.handle_list, tag="jobs", schema="JobList",
            summary="List jobs (queue order first, then the rest; paged: limit, offset, total)",
            params={"state": comma_list(STATES, "states to include (default all)"), **PAGING})
        reg("POST", "/api/jobs/import", self.handle_import, tag="jobs", status=201, schema="Job",
            summary="Submit a job exported earlier",
            body={"multipart/form-data": {"schema": {"type": "object", "properties": {
                "bundle": {"type": "string", "format": "binary"}}}}})
        reg("GET", JOB_PATH, self.handle_get, tag="jobs", schema="Job",
            summary="One job, with its quality report once sliced")
        reg("PATCH", JOB_PATH, self.handle_patch, tag="jobs", schema="Job",
            summary="Rename a job or change its settings (which re-slices it; a finished job "
                    "goes back in the queue)",
            body={"application/json": {"schema": {
                "type": "object", "additionalProperties": False, "properties": {
                    "name": NAME_SCHEMA, "settings": {"$ref": "#/components/schemas/Settings"}}}}})
        reg("DELETE", JOB_PATH, self.handle_delete, tag="jobs",
            summary="Remove a job and its files (not while it prints)")
        reg("POST", "/api/jobs/{id}/start", self.handle_start, tag="jobs", schema="Job",
            summary="Print this job: now if the printer is free, else next in the queue "
                    "(also a stored upload, which the queue never starts by itself)")
        reg("POST", "/api/jobs/{id}/cancel", self.handle_cancel, tag="jobs", schema="Job",
            also=(202,),
            summary="Cancel a job: stop its slicing or its print, or take it off the queue",
            description="A print's cancel answers 202 at once (the job still printing): the "
                        "heaters go off, the moves already planned run out, the nozzle lifts, "
                        "and the job ends cancelled (job_changed, print_action).")
        reg("GET", "/api/jobs/{id}/files/{file}", self.handle_file, tag="jobs",
            response_type="application/octet-stream",
            summary="Download a job file: mesh, boundary, settings, toolpath, gcode, report, base; "
                    "a registered job's nominal (its G-code before registration) and registration")
        reg("GET", "/api/jobs/{id}/export", self.handle_export, tag="jobs",
            response_type="application/zip",
            summary="Export the job as one self-contained file (zip) to submit again later")
        reg("GET", "/api/jobs/{id}/history", self.handle_job_history, tag="jobs",
            summary="The job's state changes, newest first")
        reg("GET", "/api/history", self.handle_history, tag="jobs",
            summary="State changes of all jobs, newest first",
            params={"limit": {"type": "integer", "minimum": 1, "maximum": 5000, "default": 200,
                              "description": "at most this many"}})

    # -- lifecycle ------------------------------------------------------------------------
    async def start(self) -> None:
        self._recover()
        self.server.slicer.kick()  # jobs the recovery put back in the queue (the queue, started
        # after the store, looks for the next print itself)

    def _recover(self) -> None:
        """Bring jobs left mid-way by a stopped daemon to an honest state."""
        interrupted = False
        for job in self.storage.list_jobs(states=["slicing"]):
            self.transition(job["id"], "queued",
                            history="slicing restarts: the daemon stopped while slicing")
        # newest first: a print that can outlive the daemon (Klipper's, behind Moonraker) is
        # taken back by the printer rather than failed, and only one can be on the printer
        active = sorted(self.storage.list_jobs(states=list(ACTIVE)),
                        key=lambda j: j.get("started") or 0, reverse=True)
        for job in active:
            if self.server.printer.reclaim(job):
                continue
            line, file_line = self.server.printer.recovered_line(job["id"],
                                                                 job.get("last_line") or 0)
            total = job.get("total_lines") or "?"
            in_file = f" (G-code file line {file_line})" if file_line else ""
            reason = (f"the daemon stopped while this job was {job['state']}; last acknowledged "
                      f"line {line} of {total}{in_file}; not restarted (check the part before "
                      f"printing again)")
            self.transition(job["id"], "failed", reason=reason, last_line=line)
            interrupted = True
        for orphan in self.storage.jobs_dir.iterdir():
            if orphan.is_dir() and self.storage.get_job(orphan.name) is None:
                shutil.rmtree(orphan, ignore_errors=True)  # an upload cut off before it was accepted
        if interrupted:
            self.server.queue.hold("a print was interrupted by a daemon stop")

    # -- model ----------------------------------------------------------------------------
    def get(self, job_id: str) -> dict:
        job = self.storage.get_job(job_id)
        if job is None:
            raise not_found(f"no job with id {job_id!r}")
        return job

    def public(self, job: dict, queue: dict[str, int] | None = None) -> dict:
        jid = job["id"]
        d = self.storage.job_dir(jid)
        files = {}
        for key in ("mesh", "boundary", "gcode", "toolpath", "report", "base", "nominal",
                    "registration"):
            path = mesh_file(d) if key == "mesh" else d / FILES[key]
            if path is not None and path.exists():
                files[key] = f"/api/jobs/{jid}/files/{key}"
        progress = {"slicing": self.server.slicer.progress.get(jid)}
        if job["kind"] == "conformal" and job["state"] in ("ready", "printing", "paused", "done"):
            progress["slicing"] = 1.0
        total, line = job.get("total_lines"), job.get("last_line")
        live = self.server.printer.job_progress(jid)
        if live:   # printing: the printer's status and print_progress figures, the same model
            line, total = live
            figures = self.server.progress.figures(jid, line, total)
            progress.update(line=line, total_lines=total, fraction=figures["progress"],
                            time_left=figures["time_left"], finish_at=figures["finish_at"])
        else:
            progress.update(line=line, total_lines=total,
                            fraction=round(line / total, 4) if line and total else
                            (1.0 if job["state"] == "done" else 0.0))
        if queue is None:
            queue = {k: n for n, k in enumerate(self.storage.queued_ids())}
        out = {k: job.get(k) for k in ("id", "name", "kind", "state", "reason", "settings",
                                        "report", "calibration", "sources", "created", "updated",
                                        "started", "finished", "revision")}
        out.update(queue_position=queue.get(jid),
                   stored=job["state"] in WAITING and job.get("position") is None,
                   progress=progress, files=files)
        return out

    def set_state(self, job_id: str, state: str, **fields) -> dict:
        old = self.transition(job_id, state, **fields)
        self._announce(job_id, old, state)     # first: the queue's order follows the state
        return self.changed(job_id)

    def _announce(self, job_id: str, old: str | None, new: str) -> None:
        if old != new:
            self.server.bus.emit("job:state_changed", id=job_id, old=old, new=new)

    def transition(self, job_id: str, state: str, **fields) -> str | None:
        """The only writer of a job's state: ``old -> state`` must be in TRANSITIONS (a
        programming error otherwise, said as such); the old state back. No client event here:
        :meth:`set_state` is the one that tells everyone. The state is read here, at the write:
        a caller that waited since it last looked decides again on what it gets back."""
        if state not in STATES:
            raise ValueError(f"unknown job state {state!r}")
        job = self.storage.get_job(job_id)
        old = job["state"] if job else None
        if job is not None and old != state and state not in TRANSITIONS[old]:
            raise RuntimeError(f"job {job_id}: no transition from {old} to {state}")
        if state in FINAL:
            fields.setdefault("finished", time.time())
        self.storage.update_job(job_id, state=state, **fields)
        return old

    def changed(self, job_id: str) -> dict:
        job = self.public(self.get(job_id))
        self.server.events.publish("job_changed", job)
        return job

    def create(self, kind: str, name: str, staged: Path, settings: dict,
               sources: dict[str, Any], store: bool = False) -> dict:
        """Turn a staging folder holding the job's input files into an accepted job; a
        stored one waits outside the queue's order until asked for by name."""
        job_id = staged.name
        final = self.storage.job_dir(job_id)
        staged.rename(final)
        now = time.time()
        state = "queued" if kind == "conformal" else "ready"
        self.storage.insert_job({"id": job_id, "name": name, "kind": kind, "state": state,
                                 "settings": settings, "sources": sources,
                                 "created": now, "updated": now})
        self.server.bus.emit("job:created", id=job_id, queued=not store)   # the queue places it
        return self.changed(job_id)

    def staging_dir(self) -> Path:
        # Staged inside jobs/ so the final rename is atomic; an unaccepted one is swept at start.
        return self.storage.jobs_dir / new_id()

    # -- submission -----------------------------------------------------------------------
    async def handle_submit(self, request: web.Request) -> web.Response:
        staged = self.staging_dir()
        try:
            parts = await read_multipart(
                request, staged, int(self.limits.max_upload_mb * 1024 * 1024),
                int(self.limits.max_settings_kb * 1024), {"mesh", "boundary", "gcode", "settings", "toolpath", "base"},
                {"settings", "name", "print"}, "POST /api/jobs")
            start = print_part(parts.pop("print", None))
            job = await self.accept_parts(parts, staged)
        except BaseException:
            shutil.rmtree(staged, ignore_errors=True)
            raise
        if start:  # asked for with the upload: as POST /api/jobs/{id}/start would
            self.server.queue.print_now_or_next(self.get(job["id"]))
            job = self.public(self.get(job["id"]))
        return web.json_response(job, status=201)

    async def accept_parts(self, parts: dict[str, Part], staged: Path,
                           default_name: str | None = None) -> dict:
        name_part = parts.pop("name", None)
        name = safe_name(name_part.text("part 'name'") if name_part else None, "job name", "")
        if "gcode" in parts:
            extra = sorted(set(parts) - {"gcode"})
            if extra:
                raise bad_request(f"a G-code job takes only the part 'gcode'; also got "
                                  f"{', '.join(extra)}", "invalid_parts")
            return await self.accept_gcode(parts["gcode"], staged, name or default_name)
        if "toolpath" in parts:
            return await self.accept_toolpath(parts, staged, name or default_name)
        missing = [p for p in ("mesh", "boundary") if p not in parts]
        if missing:
            raise bad_request(
                f"missing part(s) {', '.join(missing)}: a conformal job needs parts mesh, "
                f"boundary and settings (JSON); a G-code job needs a part gcode", "missing_parts")
        return await self.accept_conformal(parts, staged, name or default_name)

    async def accept_gcode(self, part: Part, staged: Path, name: str | None,
                           sources: dict | None = None, store: bool = False,
                           admit: Callable[[], None] | None = None) -> dict:
        """``admit``: called once the file is checked, just before the job is created (nothing
        comes between them), to refuse it on what holds then (it raises)."""
        if part.path is None:
            raise bad_request("part 'gcode' must be a file upload", "invalid_gcode")
        src_name = safe_name(part.filename, "gcode file name", "job.gcode")
        await self.server.slicer.check_gcode(part.path, src_name)
        if admit is not None:
            admit()
        part.path.rename(staged / FILES["gcode"])
        return self.create("gcode", name or Path(src_name).stem, staged, {},
                           {"gcode": src_name, **(sources or {})}, store=store)

    async def accept_toolpath(self, parts: dict[str, Part], staged: Path, name: str | None) -> dict:
        """A tool-path file and its mesh, turned into G-code here (as `c5x gcode` does): a G-code job."""
        from c5xd.jobs.slicer import TOOLPATH_OPTIONS, toolpath_gcode
        extra = sorted(set(parts) - {"toolpath", "mesh", "settings"})
        if extra or "mesh" not in parts:
            raise bad_request("a tool-path job takes the parts toolpath and mesh (and settings); "
                              + (f"also got {', '.join(extra)}" if extra else "the part mesh is missing"),
                              "invalid_parts" if extra else "missing_parts")
        options = _settings_json(parts)
        if not isinstance(options, dict):
            raise bad_request("part 'settings' must be a JSON object", "invalid_settings")
        unknown = sorted(set(options) - TOOLPATH_OPTIONS)
        if unknown:
            raise bad_request(f"setting '{unknown[0]}': not an option of a tool-path job (those are "
                              f"{', '.join(sorted(TOOLPATH_OPTIONS))})", "invalid_settings")
        if not isinstance(options.get("allow_collision", False), bool):
            raise bad_request("setting 'allow_collision': must be true or false", "invalid_settings")
        checked = parse_settings({k: v for k, v in options.items() if k != "allow_collision"}, "part 'settings'")
        self.check_tool(checked)
        options = {**{k: checked[k] for k in ("tool", "material", "placement", "units")},
                   "allow_collision": options.get("allow_collision", False)}
        toolpath = parts["toolpath"]
        mesh_name, mesh_path = _stage_mesh(parts["mesh"], toolpath, staged)
        tp_name = safe_name(toolpath.filename, "tool-path file name", "toolpath.json")
        toolpath.path.rename(staged / FILES["toolpath"])
        calibration = self.server.calibration.current()
        out = staged / "from-toolpath.gcode"
        result = await self.server.slicer.run_check(
            toolpath_gcode, str(staged / FILES["toolpath"]), str(mesh_path), options,
            self.server.machine.shared(), calibration["offsets"] if calibration else None,
            str(out), name or Path(tp_name).stem, timeout=600, what=f"tool-path {tp_name!r}", code="invalid_toolpath")
        if "error" in result:
            raise bad_request(f"tool-path {tp_name!r}: {result['error']}", "invalid_toolpath")
        job = await self.accept_gcode(Part("gcode", Path(tp_name).stem + ".gcode", out), staged,
                                      name or Path(tp_name).stem,
                                      sources={"toolpath": tp_name, "mesh": mesh_name})
        self.storage.update_job(job["id"], report={"gcode": result["report"]})
        return self.public(self.get(job["id"]))

    def check_tool(self, settings: dict) -> None:
        """A job's tool and material are the printer's: one it does not have is the caller's 400;
        so is a registration on a machine without a probe tool to do it with."""
        model = self.server.machine.model
        if model is not None and settings.get("registration") == "probe" and \
                not any(t.kind == "probe" for t in model.config.tools):
            raise bad_request(f"setting 'registration': probe needs a probe tool (a tool of kind: "
                              f"probe), and the machine {model.name!r} has none", "invalid_settings")
        if model is None or (settings.get("tool") is None and settings.get("material") is None):
            return
        from kinematics.errors import MachineConfigError
        try:
            model.with_job(settings.get("tool"), settings.get("material"))
        except MachineConfigError as exc:
            raise bad_request(str(exc), "invalid_settings") from None

    async def accept_conformal(self, parts: dict[str, Part], staged: Path,
                               name: str | None) -> dict:
        base = parts.get("base")
        settings = parse_settings(_settings_json(parts), "part 'settings'", with_base=base is not None)
        self.check_tool(settings)
        boundary = parts["boundary"]
        if base is not None and base.path is None:
            raise bad_request(f"part {base.name!r} must be a file upload", "invalid_parts")
        mesh_name, mesh_path = _stage_mesh(parts["mesh"], boundary, staged)
        boundary_name = safe_name(boundary.filename, "boundary file name", "boundary.json")
        sources = {"mesh": mesh_name, "boundary": boundary_name}
        base_path = None
        if base is not None:  # the whole part in one job: checked as any G-code upload
            sources["base"] = safe_name(base.filename, "base file name", "base.gcode")
            await self.server.slicer.check_gcode(base.path, sources["base"], "invalid_base")
            base_path = staged / FILES["base"]
            base.path.rename(base_path)
        boundary.path.rename(staged / FILES["boundary"])
        await self.server.slicer.validate(mesh_path, staged / FILES["boundary"], settings,
                                          {"mesh": mesh_name, "boundary": boundary_name},
                                          base_path=base_path)
        return self.create("conformal", name or Path(mesh_name).stem, staged, settings, sources)

    # -- reading --------------------------------------------------------------------------
    async def handle_list(self, request: web.Request) -> web.Response:
        states = [s for s in request.query.get("state", "").split(",") if s]
        bad = [s for s in states if s not in STATES]
        if bad:
            raise bad_request(f"unknown state(s) {', '.join(bad)}; states are {', '.join(STATES)}")
        limit, offset = page(request)
        queue = {jid: k for k, jid in enumerate(self.storage.queued_ids())}
        jobs = [self.public(j, queue) for j in self.storage.list_jobs(states or None, limit, offset)]
        return web.json_response({"jobs": jobs, "total": self.storage.count_jobs(states or None),
                                  "limit": limit, "offset": offset})

    async def handle_get(self, request: web.Request) -> web.Response:
        return web.json_response(self.public(self.get(request.match_info["id"])))

    async def handle_file(self, request: web.Request) -> web.StreamResponse:
        job = self.get(request.match_info["id"])
        key = request.match_info["file"]
        d = self.storage.job_dir(job["id"])
        if key == "settings":
            return web.json_response(job["settings"])
        if key not in (*FILES, "mesh"):
            raise not_found(f"no file {key!r}; files are mesh, settings, "
                            f"{', '.join(FILES)}")
        path = mesh_file(d) if key == "mesh" else d / FILES[key]
        if path is None or not path.exists():
            raise not_found(f"job {job['id']} has no {key} file (yet): it is {job['state']}")
        download = (job.get("sources") or {}).get(key) or f"{job['name'] or job['id']}{path.suffix}"
        return web.FileResponse(path, headers={
            "Content-Disposition": content_disposition(safe_name(download))})

    async def handle_job_history(self, request: web.Request) -> web.Response:
        job = self.get(request.match_info["id"])
        return web.json_response({"history": self.storage.history(job["id"])})

    async def handle_history(self, request: web.Request) -> web.Response:
        limit = query_int(request, "limit", 200, 1, 5000)
        return web.json_response({"history": self.storage.history(limit=limit)})

    # -- changing -------------------------------------------------------------------------
    async def handle_patch(self, request: web.Request) -> web.Response:
        self.get(request.match_info["id"])          # an unknown job is a 404 whatever the body
        body = await json_body(request)
        job = self.get(request.match_info["id"])    # as it is now that the body is in
        unknown = set(body) - {"name", "settings"}
        if unknown:
            raise bad_request(f"unknown field(s) {', '.join(sorted(unknown))}; a job's name and "
                              f"settings can be changed")
        fields: dict[str, Any] = {}
        if "name" in body:
            if not isinstance(body["name"], str):
                raise bad_request("name must be a string")
            fields["name"] = safe_name(body["name"], "job name", job["name"])
        reslice = False
        if "settings" in body:
            if job["kind"] != "conformal":
                raise conflict(f"job {job['id']} is a G-code job: it has no slicing settings")
            if job["state"] in ACTIVE:
                raise conflict(f"job {job['id']} is {job['state']}: its settings cannot change "
                               f"now (cancel it first)")
            if not isinstance(body["settings"], dict):
                raise bad_request("settings must be a JSON object", "invalid_settings")
            fields["settings"] = parse_settings(
                {**job["settings"], **body["settings"]},
                with_base=(self.storage.job_dir(job["id"]) / FILES["base"]).exists())
            self.check_tool(fields["settings"])
            reslice = True
        if reslice:
            if job["state"] == "slicing":
                await self.server.slicer.cancel(job["id"])
                job = self.get(job["id"])   # and from here to the write, nothing waits
                if job["state"] in ACTIVE:
                    raise conflict(f"job {job['id']} is {job['state']}: its settings cannot "
                                   f"change now (cancel it first)")
            fields.update(reason=None, report=None, calibration=None,
                          finished=None, revision=job["revision"] + 1)
            old = self.transition(job["id"], "queued", history="settings changed: re-slicing",
                                  **fields)
            for key in ("toolpath", "gcode", "report", "nominal"):   # the old slice's, never a print's
                (self.storage.job_dir(job["id"]) / FILES[key]).unlink(missing_ok=True)
            self._announce(job["id"], old, "queued")     # the slicer starts on it
        elif fields:
            self.storage.update_job(job["id"], **fields)
        return web.json_response(self.changed(job["id"]))

    async def handle_start(self, request: web.Request) -> web.Response:
        job = self.get(request.match_info["id"])
        self.server.queue.print_now_or_next(job)
        return web.json_response(self.public(self.get(job["id"])))

    async def handle_cancel(self, request: web.Request) -> web.Response:
        job = await self.cancel(request.match_info["id"])
        # a print's cancel is under way (the job ends "cancelled": job_changed says when)
        return web.json_response(job, status=202 if job["state"] in ACTIVE else 200)

    async def cancel(self, job_id: str) -> dict:
        job = self.get(job_id)
        if job["state"] == "slicing":
            await self.server.slicer.cancel(job_id)
            job = self.get(job_id)      # as it is after the wait
        state = job["state"]
        if state in FINAL:
            raise conflict(f"job {job_id} is already {state}")
        if state in ACTIVE:
            await self.server.printer.cancel_job(job_id)
            return self.public(self.get(job_id))
        return self.set_state(job_id, "cancelled", reason="cancelled by request")

    async def handle_delete(self, request: web.Request) -> web.Response:
        job_id = request.match_info["id"]
        await self.remove(job_id)
        return web.json_response({"removed": job_id})

    async def remove(self, job_id: str) -> None:
        """Remove a job and its files (not while it prints), decided on its state at the
        removal: a slicing job's worker is stopped first, and the state read again after."""
        job = self.get(job_id)
        if job["state"] == "slicing":
            await self.server.slicer.cancel(job_id)
            job = self.get(job_id)
        if job["state"] in ACTIVE:
            raise conflict(f"job {job_id} is {job['state']}: cancel it before removing it")
        self.storage.delete_job(job_id)
        self.server.slicer.progress.pop(job_id, None)
        self.server.events.publish("job_removed", {"id": job_id})
        self.server.bus.emit("job:removed", id=job_id)

    # -- export / import ------------------------------------------------------------------
    async def handle_export(self, request: web.Request) -> web.Response:
        job = self.get(request.match_info["id"])
        # deflating a mesh takes a while: not on the event loop
        body = await asyncio.to_thread(bundles.pack, job, self.storage.job_dir(job["id"]))
        name = safe_name(f"{job['name'] or job['id']}.c5xjob.zip")
        return web.Response(body=body, content_type="application/zip",
                            headers={"Content-Disposition": content_disposition(name)})

    async def handle_import(self, request: web.Request) -> web.Response:
        staged = self.staging_dir()
        try:
            parts = await read_multipart(
                request, staged, int(self.limits.max_upload_mb * 1024 * 1024),
                int(self.limits.max_settings_kb * 1024), {"bundle"}, set(),
                "POST /api/jobs/import")
            if "bundle" not in parts:
                raise bad_request("missing part 'bundle' (a file from GET /api/jobs/{id}/export)",
                                  "missing_parts")
            bundle = parts.pop("bundle").path
            unpacked = await asyncio.to_thread(bundles.unpack, bundle, staged,
                                                 int(self.limits.max_upload_mb * 1024 * 1024))
            bundle.unlink()
            job = await self.accept_parts(unpacked, staged)
        except BaseException:
            shutil.rmtree(staged, ignore_errors=True)
            raise
        return web.json_response(job, status=201)
