"""The registration part: probe a job's real part, fit it, and put the job's layers on it.

A job with ``"registration": "probe"`` is registered when it starts printing, after the start
script's homing and heating and before its first layer (:meth:`PartRegistration.before_print`,
called by the print run); ``POST /api/jobs/{id}/register`` runs one on its own (the printer
homed and heated, the part probed, heaters off and the probe lifted clear after). Either way:

1. in a worker process, ``slicing.probe_plan.plan_probes`` picks the probe points and
   :func:`c5xd.probing.registration.probe_moves` turns them into machine moves;
2. on the link's thread, the routine touches them (:func:`run_probe_moves`) with the machine's
   probe tool; on the simulator the part it touches is ``simulator.part`` (or the job's mesh),
   placed as the job's placement puts it;
3. in a worker, the touches are turned into part-frame contacts by forward kinematics and
   fitted (``fit_registration``); a probe inside the region that touched nothing, or a fit
   that does not hold, is a clear error, and nothing is printed;
4. in a worker, the job is sliced again on the corrected surface (every skin layer): the
   corrected G-code replaces ``job.gcode`` (what prints, and what ``files/gcode`` returns);
   the mesh's own is kept as ``files/nominal``.

The job's report gets ``registration`` (the fit's figures, the probe count, the seconds) and its
folder ``registration.json`` (``files/registration``: the fit and the probed points with their
deviation, for the dashboard's colour map).

A registration is reused, without probing, by any job of the same part (the same mesh and
boundary files, the same placement) while nothing has moved: "moved" is a new calibration
(``machine:changed``), anything that may have lost the machine's homing or had someone at it
(the link opened again, a reconnect after the port vanished, an emergency stop: the
connection's ``generation``), and a daemon restart (it cannot know what happened meanwhile).
"""
from __future__ import annotations

import asyncio
import hashlib
import json
import logging
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from aiohttp import web

from c5xd.http.errors import ApiError, conflict
from c5xd.jobs.files import FILES, mesh_file
from c5xd.probing.offsets import CalibrationStopped, RoutineRun, _TrackedLink, lift_clear

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

log = logging.getLogger("c5xd.probing.registrations")

REGISTRATION_FILE = FILES["registration"]
NOMINAL_FILE = FILES["nominal"]


class RegistrationFailed(Exception):
    """Probing or fitting the part failed: the job is not printed; the message says why."""


class PartRegistration:
    def __init__(self, server: "Daemon"):
        self.server = server
        self.storage = server.storage
        # key (part files, placement, calibration, connection generation) -> record
        self.valid: dict[str, dict] = {}
        self.running: RoutineRun | None = None
        self._lock = asyncio.Lock()
        reg = server.register_endpoint
        path = {"id": {"type": "string"}}
        reg("POST", "/api/jobs/{id}/register", self.handle_register, tag="jobs", status=201,
            path_schemas=path,
            summary="Probe the job's real part and fit it: the printer homes and heats, probes "
                    "the region, turns its heaters off and lifts clear; the job's G-code is "
                    "sliced again on the surface found (reused by a print of the same part "
                    "while nothing has moved)")
        server.bus.subscribe("machine:changed", lambda: self.forget("a new calibration"))

    def forget(self, why: str) -> None:
        if self.valid:
            log.info("registrations forgotten: %s", why)
        self.valid.clear()

    # -- the key: what must not have moved -------------------------------------------------
    def _key(self, job: dict) -> str:
        d = self.storage.job_dir(job["id"])
        h = hashlib.sha256()
        for path in (mesh_file(d), d / FILES["boundary"], d / FILES["base"]):
            if path is not None and path.exists():
                h.update(hashlib.sha256(path.read_bytes()).digest())
        s = job["settings"] or {}
        cal = self.server.calibration.current()
        h.update(json.dumps([s.get("placement"), s.get("units"), (cal or {}).get("id"),
                             self.server.printer.conn.generation]).encode())
        return h.hexdigest()[:24]

    # -- entry points ---------------------------------------------------------------------
    async def before_print(self, run) -> str | None:
        """A print of a job with registration on: registered (or a valid registration reused)
        and its G-code sliced on it, before the print run reads the G-code. None when it may
        print; else why not, with the heaters off and the probe clear."""
        try:
            await self._register(run.job, printing=True, run=run)
            return None
        except CalibrationStopped:
            why = "cancelled by request while probing the part"
        except RegistrationFailed as exc:
            why = str(exc)
        except Exception as exc:    # never a print on a part that was not registered
            log.exception("registering job %s", run.job["id"])
            why = f"registration: internal error ({type(exc).__name__}: {exc})"
        await self._safe_stop()
        return why

    async def handle_register(self, request: web.Request) -> web.Response:
        job = self.server.jobs.get(request.match_info["id"])
        if job["kind"] != "conformal":
            raise conflict(f"job {job['id']} is a G-code job: there is no mesh to register")
        if job["state"] not in ("ready", "done", "failed", "cancelled"):
            raise conflict(f"job {job['id']} is {job['state']}: it can be registered once it is "
                           "sliced and not printing")
        printer = self.server.printer
        if self.running is not None:
            raise conflict("a registration is already running")
        if not printer.can_start():
            raise conflict("the printer must be connected and idle to probe the part "
                           f"(it is {printer.status()['state']})")
        try:
            async with printer.conn.routine_session("registration"):
                record = await self._register(job, printing=False, force=True)
        except CalibrationStopped:
            raise conflict("registration stopped by request", "stopped") from None
        except RegistrationFailed as exc:
            raise ApiError(422, "registration_failed", str(exc)) from None
        return web.json_response(self._public(job["id"], record), status=201)

    def _public(self, job_id: str, record: dict) -> dict:
        return {"job": job_id, "registration": record["summary"]}

    # -- the work -----------------------------------------------------------------------------
    async def _register(self, job: dict, *, printing: bool, run=None, force: bool = False) -> dict:
        async with self._lock:
            key = await asyncio.to_thread(self._key, job)
            record = None if force else self.valid.get(key)
            if record is None:
                record = await self._probe_and_fit(job, key, printing, run)
                self.valid[key] = record
            else:
                record = {**record, "summary": {**record["summary"], "reused": True}}
                log.info("job %s: registration %s reused (nothing moved)", job["id"], key)
            await self._apply(job, record)
            return record

    def _worker_args(self) -> tuple:
        cal = self.server.calibration.current()
        return (self.server.machine.shared(), cal["offsets"] if cal else None)

    async def _in_worker(self, fn, *args):
        """``fn(*args)`` in a worker process of its own (the geometry never runs on the event
        loop); a worker that dies is the registration's failure, said as such."""
        from concurrent.futures.process import BrokenProcessPool
        from c5xd.jobs.slicer import WorkerRun
        worker = await WorkerRun(self.server.slicer.context, fn, *args, nice=0).start()
        try:
            return await worker.result()
        except BrokenProcessPool:
            raise RegistrationFailed(f"registration: its worker process died ({fn.__name__})") from None
        except asyncio.CancelledError:      # the daemon stopping, the print cancelled under it
            worker.kill()
            raise

    async def _probe_and_fit(self, job: dict, key: str, printing: bool, run) -> dict:
        from c5xd.probing.registration import fit_probed, prepare_probing, run_probe_moves
        started = time.monotonic()
        d = self.storage.job_dir(job["id"])
        machine, calibration = self._worker_args()
        config = self.server.config
        prep = await self._in_worker(prepare_probing, str(d), str(mesh_file(d)), job["settings"],
                                     machine, calibration, job["name"] or job["id"],
                                     config.simulator.part, config.simulate)
        if "error" in prep:
            raise RegistrationFailed(f"registration: {prep['error']}")
        conn = self.server.printer.conn
        place = getattr(conn, "place_sim_part", None)   # the serial connection's simulator
        if prep["sim_part"] is not None and place is not None:
            await place(*prep["sim_part"])
        moves = prep["moves"]
        routine = self.running = RoutineRun("registration")
        if run is not None:
            run.registering = routine
        letters = self.server.machine.letters
        loop = asyncio.get_running_loop()
        events = self.server.events

        def progress(done: int, total: int) -> None:
            loop.call_soon_threadsafe(events.publish, "registration_progress",
                                      {"id": job["id"], "probes": done, "of": total})

        async def routine_fn(link):
            tracked = _TrackedLink(link, routine, lambda: None)
            for line in prep["start"]:       # home and heat, as the job's start script does
                await tracked.command(line)
            return await run_probe_moves(tracked, moves, letters=letters,
                                         probe_tool=prep["probe_tool"], on_probe=progress)
        probe_started = time.monotonic()
        try:
            z_touch = await conn.run_on_link(routine_fn)
        except CalibrationStopped:
            raise
        except Exception as exc:
            raise RegistrationFailed(f"registration: probing failed: {exc}") from None
        finally:
            self.running = None
            if run is not None:
                run.registering = None
            if not printing:        # on its own: heaters off and the probe clear, come what may
                await self._safe_stop()
        probe_seconds = time.monotonic() - probe_started
        parsed_units = (job["settings"] or {}).get("units") or "mm"
        fit = await self._in_worker(fit_probed, prep["plan"], moves, machine, calibration,
                                    prep["placement"], z_touch, str(mesh_file(d)), parsed_units)
        if "error" in fit:
            raise RegistrationFailed(f"registration: {fit['error']}")
        summary = {**_figures(fit["report"]), "probes": int(len(moves.poses)),
                   "left_out": [{"point": i, "why": w} for i, w in moves.left_out],
                   "probe_seconds": round(probe_seconds, 2),
                   # what it takes at the machine's own speeds (the simulator runs faster)
                   "probe_seconds_machine": round(prep["machine_seconds"], 1),
                   "seconds": round(time.monotonic() - started, 2),
                   "time": time.time(), "key": key, "reused": False}
        return {"json": fit["json"], "summary": summary,
                "file": {"summary": summary, "fit": fit["report"], "registration": fit["json"],
                         "points": fit["points"],
                         "nominal": fit["nominal"], "deviation_mm": fit["deviation_mm"],
                         "face_deviation_mm": fit["face_deviation_mm"],
                         "placement": np.asarray(prep["placement"]).tolist()}}

    async def _apply(self, job: dict, record: dict) -> None:
        """The job sliced again on the registration (unless its G-code already is), its report
        and its registration file written."""
        from c5xd.jobs.slicer import slice_job
        d = self.storage.job_dir(job["id"])
        current = self.storage.get_job(job["id"]) or job
        report = dict(current.get("report") or {})
        had = report.get("registration") or {}
        on_it = (d / FILES["gcode"]).exists() and \
            (had.get("key"), had.get("time")) == (record["summary"]["key"], record["summary"]["time"])
        if not on_it:
            nominal = d / NOMINAL_FILE
            if (d / FILES["gcode"]).exists() and not nominal.exists():
                await asyncio.to_thread(_copy, d / FILES["gcode"], nominal)
            machine, calibration = self._worker_args()
            result = await self._in_worker(slice_job, str(d), str(mesh_file(d)), job["settings"],
                                           machine, calibration, job["name"] or job["id"],
                                           record["json"])
            if "error" in result:
                raise RegistrationFailed(f"registration: slicing on the probed surface failed: "
                                         f"{result['error']}")
            report = {**report, **result["report"]}
        report["registration"] = record["summary"]
        await asyncio.to_thread(_write, d / REGISTRATION_FILE,
                                {**record["file"], "summary": record["summary"]})
        self.storage.update_job(job["id"], report=report)
        self.server.jobs.changed(job["id"])

    async def _safe_stop(self) -> None:
        """As every stop path: heaters off, the probe lifted clear, the end script."""
        machine = self.server.machine
        await lift_clear(self.server.printer, lambda z: machine.stop_lines(z, "registration"),
                         "a registration")


def _figures(report: dict) -> dict:
    """The job report's figures: the fit's numbers (its lists, the outliers' indices, stay in
    the registration file)."""
    return {k: v for k, v in report.items() if not isinstance(v, (list, dict))}


def _copy(src: Path, dst: Path) -> None:
    tmp = dst.with_suffix(".tmp")
    tmp.write_bytes(src.read_bytes())
    tmp.replace(dst)


def _write(path: Path, data: Any) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data))
    tmp.replace(path)
