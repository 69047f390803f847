"""The bundled web dashboard: its static files, and a part's mesh as STL for its 3D preview.

The files live in ``clients/dashboard/`` and are served as they are (no build step, nothing
fetched from elsewhere), to anyone: they hold no data. When the daemon wants an API key the page
asks for it the first time an API call is refused and keeps it in the browser's local storage
(``/dashboard/?api_key=KEY`` gives it up front); the script sends it with every request.
"""
from __future__ import annotations

import asyncio
import importlib.resources
from pathlib import Path
from typing import TYPE_CHECKING

from aiohttp import web

from c5xd.http.errors import conflict, not_found

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

# the package clients.dashboard, wherever it is installed (pip installs it as a plain folder)
ROOT = Path(str(importlib.resources.files("clients.dashboard")))
PATHS = "paths.json"    # the G-code's replay, kept beside the job
TYPES = {".html": "text/html", ".js": "text/javascript", ".css": "text/css", ".svg": "image/svg+xml"}


class Dashboard:
    def __init__(self, server: "Daemon", root: Path = ROOT):
        self.server = server
        self.root = root
        reg = server.register_endpoint
        reg("GET", "/", self.handle_root, tag="dashboard", summary="Redirect to the dashboard",
            response_type="text/html")
        reg("GET", "/dashboard/", self.handle_index, tag="dashboard",
            summary="The web dashboard", response_type="text/html")
        reg("GET", "/dashboard/{file}", self.handle_file, tag="dashboard",
            summary="The dashboard's static files", response_type="application/octet-stream")
        reg("GET", "/api/jobs/{id}/mesh.stl", self.handle_mesh_stl, tag="dashboard",
            response_type="model/stl",
            summary="The job's mesh as binary STL (whatever format it was uploaded in)")
        reg("GET", "/api/jobs/{id}/paths.json", self.handle_paths, tag="dashboard",
            summary="The job's G-code replayed through forward kinematics into part-frame "
                    "paths (a tool-path file's shape, each point with its G-code line), for the "
                    "preview of G-code jobs and the printed-so-far overlay")
        reg("GET", "/api/c5xd/machine", self.handle_machine, tag="dashboard",
            summary="The machine a job is for: its tools, materials and platter (what the "
                    "dashboard's job form offers and its preview draws)")
        reg("GET", "/api/jobs/{id}/placement", self.handle_placement, tag="dashboard",
            summary="Where the job's part sits on the platter: the platter (frame P: its centre "
                    "on its top surface, z up the B axis) and the part -> platter 4x4 matrix, "
                    "resolved from the settings before the job is sliced (auto, machine and "
                    "base as the slicer will: in a worker process), or the reason it cannot be")
        self._pool = None
        self._placed: dict[tuple, asyncio.Future] = {}   # (job, revision, calibration) -> facts

    async def handle_root(self, request: web.Request) -> web.Response:
        raise web.HTTPFound("/dashboard/" + (f"?{request.query_string}" if request.query_string else ""))

    async def handle_index(self, request: web.Request) -> web.Response:
        return web.Response(text=(self.root / "index.html").read_text(), content_type="text/html",
                            headers={"Cache-Control": "no-cache"})

    async def handle_file(self, request: web.Request) -> web.StreamResponse:
        name = request.match_info["file"]
        path = self.root / name
        # Only plain files of this folder: nothing a request names leaves it.
        if "/" in name or name.startswith(".") or path.suffix not in TYPES or not path.is_file():
            raise not_found(f"no dashboard file {name!r}")
        return web.FileResponse(path, headers={"Content-Type": TYPES[path.suffix],
                                               "Cache-Control": "no-cache"})

    async def handle_paths(self, request: web.Request) -> web.StreamResponse:
        from c5xd.jobs.files import FILES
        job = self.server.jobs.get(request.match_info["id"])
        folder = self.server.storage.job_dir(job["id"])
        gcode, cached = folder / FILES["gcode"], folder / PATHS
        if not gcode.exists():
            raise conflict(f"job {job['id']} has no G-code yet ({job['state']})", "no_gcode")
        if not (cached.exists() and cached.stat().st_mtime >= gcode.stat().st_mtime):
            # a worker process: the replay is seconds of CPU on a Pi
            problem = await self._in_worker(_write_paths, str(gcode), self.server.machine.shared(),
                                            str(cached))
            if problem:
                raise conflict(f"job {job['id']}: {problem}", "no_preview")
        return web.FileResponse(cached, headers={"Content-Type": "application/json"})

    async def _in_worker(self, fn, *args):
        """``fn(*args)`` in the dashboard's worker process (started by its first call)."""
        from c5xd.jobs.workers import batch_pool, in_pool
        if self._pool is None:
            self._pool = batch_pool()
        return await in_pool(self._pool, fn, *args)

    def _platter(self) -> dict | None:
        model = self.server.machine.model
        if model is None:
            return None
        p = model.config.platter
        return {"diameter": p.diameter, "thickness": p.thickness, "centre": [0.0, 0.0, 0.0],
                "axis": [0.0, 0.0, 1.0]}

    async def handle_machine(self, request: web.Request) -> web.Response:
        model = self.server.machine.model
        cfg = model.config if model is not None else None
        return web.json_response({
            "name": cfg.name if cfg else None, "kind": self.server.machine.kind,
            "platter": self._platter(),
            # prints: a tool a job may name (a probe, or a tool without a nozzle, may not)
            "tools": [{"name": t.name, "number": t.number, "kind": t.kind, "material": t.material,
                       "nozzle_diameter": t.nozzle_diameter,
                       "prints": t.kind != "probe" and bool(t.nozzle_diameter)}
                      for t in cfg.tools] if cfg else [],
            "conformal_tool": cfg.conformal_tool if cfg else None,
            "materials": sorted(cfg.materials) if cfg else []})

    async def handle_placement(self, request: web.Request) -> web.Response:
        """The slicer's resolved placement (the report's) when there is one; a G-code job's from
        its header (a plain slicer's G-code names none: its moves are in P, identity); before
        slicing, the setting resolved as the slicer will (``_resolve_placement``), or why not."""
        from c5xd.jobs.files import FILES
        job = self.server.jobs.get(request.match_info["id"])
        placed = ((job.get("report") or {}).get("gcode") or {}).get("placement")
        how = (job.get("settings") or {}).get("placement")
        if how is None and (self.server.storage.job_dir(job["id"]) / FILES["base"]).exists():
            how = "base"   # a whole-part job's default: onto what the base printed
        out = {"platter": self._platter(), "how": "identity" if how is None else
               how if isinstance(how, str) else "matrix", "matrix": None, "resolved": False}
        if isinstance(placed, dict) and placed.get("matrix"):
            out.update(how=placed.get("how", out["how"]), matrix=placed["matrix"], resolved=True)
        elif job["kind"] == "gcode":
            gcode = self.server.storage.job_dir(job["id"]) / FILES["gcode"]
            matrix = await asyncio.to_thread(_header_placement, gcode)
            out.update(how="matrix" if matrix else "identity", resolved=True,
                       matrix=matrix or [[float(i == j) for j in range(4)] for i in range(4)])
        elif how in (None, "identity") or isinstance(how, list):
            out.update(resolved=True, matrix=how if isinstance(how, list) else
                       [[float(i == j) for j in range(4)] for i in range(4)])
        elif job["kind"] == "conformal":    # auto, machine, base
            facts = await self._resolve(job, how)
            if "error" in facts:
                out["reason"] = (f"{facts['error']} (the slice stops at the same, so the job "
                                 "will fail: resubmit with another placement)")
            else:
                out.update(how=facts["how"], matrix=facts["matrix"], resolved=True)
        return web.json_response(out)

    async def _resolve(self, job: dict, how) -> dict:
        """The job's placement before it is sliced, once per job revision and calibration (the
        machine's geometry is in it): auto and base are the mesh's work, in the worker."""
        from c5xd.jobs.files import FILES, mesh_file
        import json
        calibration = self.server.machine.calibration
        key = (job["id"], job["revision"], json.dumps(calibration, sort_keys=True, default=str))
        if key not in self._placed:
            folder = self.server.storage.job_dir(job["id"])
            base = folder / FILES["base"]
            self._placed[key] = asyncio.ensure_future(self._in_worker(
                _resolve_placement, str(mesh_file(folder)), (job.get("settings") or {}).get("units"),
                how, str(base) if base.exists() else None, self.server.machine.shared(),
                calibration))
            while len(self._placed) > 64:   # a few jobs' worth: the report has it after slicing
                self._placed.pop(next(iter(self._placed)))
        return await asyncio.shield(self._placed[key])

    async def stop(self) -> None:
        if self._pool is not None:
            from c5xd.jobs.workers import close_pool
            close_pool(self._pool)

    async def handle_mesh_stl(self, request: web.Request) -> web.StreamResponse:
        from c5xd.jobs.files import mesh_file
        job = self.server.jobs.get(request.match_info["id"])
        path = mesh_file(self.server.storage.job_dir(job["id"]))
        if path is None:
            # 409, not 404: the job is there, and a G-code job has no mesh to give
            raise conflict(f"job {job['id']} has no mesh (it is a {job['kind']} job)", "no_mesh")
        if path.suffix.lower() == ".stl" and _is_binary_stl(path):
            return web.FileResponse(path, headers={"Content-Type": "model/stl"})
        body = await asyncio.to_thread(_to_binary_stl, path)
        return web.Response(body=body, content_type="model/stl")


def _is_binary_stl(path: Path) -> bool:
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(84)
    return len(head) == 84 and 84 + int.from_bytes(head[80:84], "little") * 50 == size


def _to_binary_stl(path: Path) -> bytes:
    import trimesh
    mesh = trimesh.load(path, force="mesh")
    return trimesh.exchange.stl.export_stl(mesh)


def _header_placement(gcode: Path) -> list | None:
    """The ``placement:`` line of a G-code file's header (c5xd writes one), or None."""
    from kinematics.errors import KinematicsError
    from kinematics.gcode_parse import read_header
    if not gcode.exists():
        return None
    with open(gcode, errors="replace") as fh:
        head = [line for _, line in zip(range(200), fh)]
    try:
        matrix = read_header(head).get("placement")
    except KinematicsError:
        return None
    return None if matrix is None else matrix.tolist()


def _resolve_placement(mesh: str, units: str | None, how, base: str | None, machine,
                       calibration: dict | None) -> dict:
    """In a worker process: the placement's facts as the slicer resolves them (``slice_job``:
    the same machine, calibration, mesh units and base), or {"error": the reason}."""
    import numpy as np

    from kinematics.placement import base_extents, resolve_placement
    from slicing.io import load_mesh
    try:
        model = machine
        if calibration:
            model = model.with_calibration(calibration)
        extents = None if base is None else base_extents(
            Path(base).read_text(encoding="utf-8", errors="replace"), model)
        if how == "machine" and extents is None:    # the machine alone: no mesh to read
            vertices, faces = np.zeros((0, 3)), np.zeros((0, 3), int)
        else:
            part = load_mesh(mesh, units=units or "mm")
            vertices, faces = part.vertices, part.faces
        return resolve_placement(how, vertices, faces, model, base=extents)[1]
    except ValueError as exc:   # KinematicsError is one
        return {"error": " ".join(str(exc).split())}


def _write_paths(gcode: str, machine, out: str) -> str | None:
    """In a worker process: the replay written to ``out``; the reason when there is none."""
    import json
    import os

    from kinematics.errors import KinematicsError
    from kinematics.replay import part_paths
    try:
        text = Path(gcode).read_text(errors="replace")
        paths = part_paths(machine, text)
    except (KinematicsError, ValueError) as exc:
        return str(exc)
    tmp = out + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(paths, fh, separators=(",", ":"))
    os.replace(tmp, out)
    return None
