"""Slicing on the host: conformal jobs are sliced and turned into G-code in worker processes.

The event loop never runs geometry. Each slicing (and each submission check) runs in its own
one-worker ``ProcessPoolExecutor`` forked from a forkserver that has the geometry libraries
preloaded, so starting one is cheap and cancelling one is killing its process. Workers report
progress by rewriting a small JSON file in the job's folder, which the daemon polls.
"""
from __future__ import annotations

import asyncio
import json
import logging
import os
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

from c5xd.http.errors import ApiError, bad_request
from c5xd.jobs.workers import discard, init_worker, noop, off_loop, worker_context

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

log = logging.getLogger("c5xd.jobs.slicer")

PROGRESS_FILE = "progress.json"
BASE_FILE = "base.gcode"  # a whole-part job's base part (jobs.FILES["base"])
# ---------------------------------------------------------------------------------------------
# Worker side: plain functions, run in the child process. They return errors as data, since a
# library's exception class may not survive pickling back to the daemon.

def _plain(obj: Any) -> Any:
    """json.dumps fallback: numpy scalars and arrays (libraries' reports hold them)."""
    if hasattr(obj, "tolist"):
        return obj.tolist()
    return str(obj)


def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, default=_plain))
    os.replace(tmp, path)


class _Progress:
    def __init__(self, job_dir: Path, lo: float = 0.0, hi: float = 1.0):
        self.path = Path(job_dir) / PROGRESS_FILE
        self.lo, self.hi = lo, hi
        self.last = 0.0

    def __call__(self, fraction: float, stage: str = "") -> None:
        now = time.monotonic()
        if now - self.last < 0.1 and fraction < 1.0:
            return
        self.last = now
        value = self.lo + (self.hi - self.lo) * max(0.0, min(1.0, float(fraction)))
        _write_json(self.path, {"fraction": round(value, 4), "stage": stage})

    def span(self, lo: float, hi: float) -> "_Progress":
        return _Progress(self.path.parent, self.lo + (self.hi - self.lo) * lo,
                         self.lo + (self.hi - self.lo) * hi)


def validate_inputs(mesh_path: str, boundary_path: str, settings: dict,
                    base_path: str | None = None, machine=None) -> str | None:
    """The checks a submission must pass: a readable mesh, a well-formed boundary on it, and
    with a base part's G-code, the mesh placed where that base was printed.

    The mesh goes through slicing's own intake, as the slice will: read as the file holds it
    (no trimesh processing of the whole part), mended and refined only in a ball round the
    boundary, grown while the region reaches its edge, so a big part costs its file's reading
    and the region's work, not a whole-mesh repair, and the errors are the slice's own."""
    try:
        from slicing import SliceSettings, load_boundary, load_mesh
        from slicing.boundary_check import check_loops, check_point_count, check_region
        from slicing.io import UNITS
        from slicing.pipeline import GROW, prepare, snap_loops
        s = SliceSettings.parse(settings)
        loops = [l * UNITS[s.units] for l in load_boundary(boundary_path)]
        check_point_count(loops)
        mesh = load_mesh(mesh_path, units=s.units, process=False)
        for grow in GROW:
            # the surface slicing plans on (mended, refined): inside and outside are its
            surface, part = prepare(mesh, loops, s, grow)
            try:
                snapped = snap_loops(surface, loops, s.snap_tolerance)
                check_loops(surface, snapped)
                region = check_region(surface, snapped, s.width)
            except ValueError as exc:
                broken = part.mended.get("broken_vertices", 0)
                if not broken:
                    raise
                # the cause is the mesh, not the boundary: faces round those vertices were left out
                raise ValueError(f"mesh {mesh_path}: {broken} vertex(es) with NaN or infinite "
                                 f"coordinates (their faces were left out, and then: {exc})") from None
            if not part.reaches_edge(region.vertices[region.distance > 0]):
                break
        if base_path is not None:
            from kinematics.placement import base_extents, resolve_placement
            vertices, faces = _finite_part(mesh)
            text = Path(base_path).read_text(encoding="utf-8", errors="replace")
            resolve_placement(s.placement or "base", vertices, faces, machine,
                              base=base_extents(text, machine))
    except ValueError as exc:
        return " ".join(str(exc).split())
    except (MemoryError, RecursionError) as exc:  # what a huge or pathological input can do
        return f"the inputs are too large or too deeply nested to check ({type(exc).__name__})"
    return None


def _finite_part(mesh):
    """The mesh's vertices and faces as read, less faces with a NaN or infinite corner."""
    import numpy as np
    v, f = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
    finite = np.isfinite(v).all(axis=1)
    f = f[finite[f].all(axis=1)]
    used, inverse = np.unique(f, return_inverse=True)
    return v[used], inverse.reshape(-1, 3)


SMALL_GCODE = 64 * 1024   # bytes: G-code this small is checked in a thread, not a process


def gcode_file_error(path: str, name: str, max_line: int, extended: bool,
                     machine=None) -> str | None:
    """The G-code upload check (c5xd/jobs/gcode_check.py), its error as text; with the machine
    model, a planar file's extrusion is also checked against the platter top and the travel
    (kinematics/placement.py ``planar_range_error``, the reading ``base_extents`` does)."""
    from c5xd.jobs.gcode_check import GcodeError, check_gcode
    try:
        check_gcode(path, name, max_line, extended)
    except GcodeError as exc:
        return str(exc)
    if machine is None:
        return None
    from c5xd.jobs.gcode_check import heater_error
    c = machine.config
    error = heater_error(path, name, {t.number: t.max_temperature for t in c.tools},
                         c.platter.max_temperature)
    if error is not None:
        return error
    from kinematics.placement import planar_range_error
    error = planar_range_error(path, machine)
    return None if error is None else f"G-code {name!r} {error}"


TOOLPATH_OPTIONS = {"tool", "material", "placement", "units", "allow_collision"}


def toolpath_gcode(toolpath_path: str, mesh_path: str, options: dict, machine,
                   calibration: dict | None, out_path: str, job_name: str) -> dict:
    """A tool-path file (edited or not) into G-code with `c5x gcode`'s checks: readable, within
    the machine, no collision unless allowed (then recorded in the report and the header), and the
    closing verify. {"report": ...} or {"error": one line}."""
    try:
        import numpy as np
        from kinematics.gcode import toolpath_to_gcode
        from kinematics.placement import resolve_placement
        from kinematics.verify import require_verified
        from slicing.io import load_mesh
        try:
            toolpath = json.loads(Path(toolpath_path).read_text())
        except (UnicodeDecodeError, ValueError) as exc:
            return {"error": f"not a JSON tool-path file ({exc})"}
        if calibration:
            machine = machine.with_calibration(calibration)
        machine = machine.with_job(options.get("tool"), options.get("material"))
        mesh = load_mesh(mesh_path, units=options.get("units") or "mm")
        placement, placed = resolve_placement(options.get("placement"), mesh.vertices, mesh.faces, machine)
        res = toolpath_to_gcode(toolpath, machine, job_name=job_name, mesh=mesh, placement=placement,
                                allow_collision=bool(options.get("allow_collision")))
        res.report["placement"] = placed
        heights = [h for p in toolpath["paths"] for h in p["heights"]]
        verified = require_verified(mesh, machine, res.text, layer_height=float(np.median(heights)),
                                    toolpath=toolpath)
        res.report["verify"] = {k: {"worst": c["worst"], "limit": c["limit"]}
                                for k, c in verified["checks"].items()}
        Path(out_path).write_text(res.text)
        return {"report": json.loads(json.dumps(res.report, default=_plain))}
    except ValueError as exc:
        return {"error": " ".join(str(exc).split())}
    except (KeyError, TypeError, AttributeError) as exc:
        return {"error": f"not a tool-path file ({type(exc).__name__}: {exc})"}


def slice_job(job_dir: str, mesh_path: str, settings: dict, machine,
              calibration: dict | None, job_name: str, registration: dict | None = None) -> dict:
    """Slice one conformal job and write its tool-path file, G-code and report. ``machine``:
    the daemon's nominal model (loaded once, sent here), ``calibration`` the offsets on it.

    With ``registration`` (``slicing.registration.Registration.to_json()``: the part as probed,
    in the mesh's frame) every layer is sliced on the corrected surface, and the tool-path's
    kinematics, collision check and verify run against it; the placement stays the one the
    nominal mesh resolves to, since that is where the part was put and the probing measured
    its deviation from."""
    job_dir = Path(job_dir)
    progress = _Progress(job_dir)
    try:
        from kinematics.gcode import toolpath_to_gcode
        from slicing import SliceSettings, slice_files
        progress(0.01, "loading machine")
        if calibration:
            machine = machine.with_calibration(calibration)
        progress(0.02, "slicing")
        parsed = SliceSettings.parse(settings)
        machine = machine.with_job(parsed.tool, parsed.material)   # the job's tool and material
        from slicing.io import load_mesh
        nominal = mesh = load_mesh(mesh_path, units=parsed.units)
        if registration is None:
            tp = slice_files(mesh_path, str(job_dir / "boundary.json"), parsed,
                             progress=progress.span(0.02, 0.7))
        else:
            tp, mesh = _slice_registered(nominal, job_dir / "boundary.json", parsed, registration,
                                         progress.span(0.02, 0.7))
        toolpath = tp.to_dict()
        _write_json(job_dir / "toolpath.json", toolpath)
        progress(0.7, "writing G-code")
        from kinematics.verify import require_verified
        from kinematics.placement import join_base
        placement, placed, base_text, base = job_placement(job_dir, parsed, nominal, machine)
        res = toolpath_to_gcode(toolpath, machine, job_name=job_name, mesh=mesh,
                                placement=placement)
        res.report["placement"] = placed
        progress(0.9, "verifying the G-code")
        # what is printed passes `c5x verify` on the same (calibrated) machine
        verified = require_verified(mesh, machine, res.text, layer_height=parsed.layer_height,
                                    toolpath=toolpath)
        res.report["verify"] = {k: {"worst": c["worst"], "limit": c["limit"]}
                                for k, c in verified["checks"].items()}
        text = res.text
        if base_text is not None:  # the whole part: the base print, then the conformal layers
            text, res.report["base"] = join_base(base_text, base, text)
        tmp = job_dir / "job.gcode.tmp"
        tmp.write_text(text)
        os.replace(tmp, job_dir / "job.gcode")
        report = {"slicing": getattr(tp, "report", None) or toolpath.get("report"),
                  "gcode": getattr(res, "report", None)}
        _write_json(job_dir / "report.json", report)
        progress(1.0, "done")
        # what goes back to the daemon (and into its database) is plain JSON
        return {"report": json.loads(json.dumps(report, default=_plain)),
                "lines": text.count("\n")}
    except ValueError as exc:  # the libraries' user-facing errors (SliceInputError, ...)
        return {"error": " ".join(str(exc).split())}
    except Exception as exc:
        return {"error": f"internal error while slicing ({type(exc).__name__}): {exc}",
                "internal": True}


def job_placement(job_dir: Path, parsed, mesh, machine):
    """Where a job's part sits on the platter: (4x4, the report's facts, the base G-code's
    text and extents, or None for both without a base part)."""
    from kinematics.placement import base_extents, resolve_placement
    base_path = Path(job_dir) / BASE_FILE
    base_text = base_path.read_text(encoding="utf-8", errors="replace") if base_path.exists() else None
    base = base_extents(base_text, machine) if base_text is not None else None
    how = parsed.placement if parsed.placement is not None or base is None else "base"
    placement, placed = resolve_placement(how, mesh.vertices, mesh.faces, machine, base=base)
    return placement, placed, base_text, base


def _slice_registered(mesh, boundary_path: Path, parsed, registration: dict, progress):
    """The tool-path on the surface a registration found, and that surface (a mesh in the
    nominal part frame): the mesh and the boundary moved onto the part as probed."""
    from slicing import load_boundary
    from slicing.entry import slice_surface
    from slicing.io import UNITS
    from slicing.registration import Registration, corrected_inputs
    loops = [l * UNITS[parsed.units] for l in load_boundary(str(boundary_path))]
    corrected, loops = corrected_inputs(Registration.from_json(registration), mesh, loops)
    return slice_surface(corrected, loops, parsed, progress=progress), corrected


# ---------------------------------------------------------------------------------------------
# Daemon side.

class WorkerRun:
    """One call in its own worker process, which ``kill`` ends at once.

    Starting a process waits for the forkserver to fork it (and, the first time, to import the
    preloaded libraries: seconds), so the launch happens in a thread, never on the event loop
    (``workers.off_loop``).
    """

    def __init__(self, context, fn: Callable, *args, nice: int = 10):
        self.context, self.fn, self.args, self.nice = context, fn, args, nice
        self.executor: ProcessPoolExecutor | None = None
        self.future: asyncio.Future | None = None
        self.killed = False

    async def start(self) -> "WorkerRun":
        def start():
            executor = ProcessPoolExecutor(max_workers=1, mp_context=self.context,
                                           initializer=init_worker,
                                           initargs=(os.getpid(), self.nice))
            return executor, executor.submit(self.fn, *self.args)
        self.executor, future = await off_loop(start, abandon=lambda run: discard(run[0]))
        self.future = asyncio.wrap_future(future)
        if self.killed:
            self.kill()
        return self

    def kill(self, cancelled: bool = True) -> None:
        """End the call's process. ``cancelled``: someone else (a cancel, a re-slice) decides
        the job's state; False for a kill whose reason the caller reports itself."""
        self.killed = self.killed or cancelled
        if self.executor is None:
            return  # still launching: start() kills it once it exists
        discard(self.executor)

    async def result(self, timeout: float | None = None):
        """The call's result; on timeout (TimeoutError) the call keeps running."""
        try:
            return await asyncio.wait_for(asyncio.shield(self.future), timeout)
        finally:
            if self.future.done():
                self.executor.shutdown(wait=False)


class Slicer:
    def __init__(self, server: "Daemon"):
        self.server = server
        self.storage = server.storage
        self.config = server.config.slicing
        self.context = worker_context(self.config.start_method)
        self.progress: dict[str, float] = {}
        self.runs: dict[str, WorkerRun] = {}
        self.tasks: dict[str, asyncio.Task] = {}
        self._closing = False
        self._checks = asyncio.Semaphore(self.config.max_checks)
        self._waiting = 0
        self._warm: asyncio.Task | None = None
        # a new job, or one re-sliced, is told by the store on the bus: slicing starts on it
        server.bus.subscribe("job:created", lambda id, queued: self.kick())
        server.bus.subscribe("job:state_changed",
                             lambda id, old, new: self.kick() if new == "queued" else None)

    async def start(self) -> None:
        # Start the forkserver and let it import the geometry libraries now, in the background,
        # so the first submission does not wait for them.
        self._warm = asyncio.get_running_loop().create_task(self._warm_up())
        self.kick()

    async def _warm_up(self) -> None:
        try:
            run = await WorkerRun(self.context, noop).start()
            await run.result()
        except Exception as exc:  # a broken worker setup shows again, with context, on use
            log.warning("warming the slicing workers failed: %s", exc)

    async def stop(self) -> None:
        self._closing = True
        if self._warm is not None:
            self._warm.cancel()
        for job_id, run in list(self.runs.items()):
            run.kill()
            job = self.storage.get_job(job_id)
            if job is not None and job["state"] == "slicing":
                self.server.jobs.transition(job_id, "queued",
                                            history="daemon stopping: slicing will restart")
        for task in list(self.tasks.values()):
            task.cancel()
        await asyncio.gather(*self.tasks.values(), return_exceptions=True)

    # -- submission checks ---------------------------------------------------------------
    async def run_check(self, fn: Callable, *args, timeout: float, what: str, code: str):
        """``fn(*args)`` in its own worker process, at most ``slicing.max_checks`` at once: a
        flood of submissions waits its turn (or is told to come back) instead of starting a
        process each. Returns what ``fn`` returns; a timeout or a crash is the input's 400."""
        if self._checks.locked() and self._waiting >= self.config.max_waiting_checks:
            raise ApiError(429, "busy", f"{self._waiting} submissions are waiting to be checked; "
                                        f"try again in a minute")
        self._waiting += 1
        try:
            await self._checks.acquire()
        finally:
            self._waiting -= 1
        try:
            run = await WorkerRun(self.context, fn, *args, nice=self.config.nice).start()
            try:
                return await run.result(timeout=timeout)
            except asyncio.TimeoutError:
                run.kill()
                raise bad_request(f"{what} took longer than {timeout:.0f} s to check; is it "
                                  f"reasonable?", code) from None
            except BrokenProcessPool:
                raise bad_request(f"{what} crashed the checker (is it a valid file?)", code) from None
            except asyncio.CancelledError:  # the client went away: so does the check
                run.kill()
                raise
        finally:
            self._checks.release()

    async def validate(self, mesh_path: Path, boundary_path: Path, settings: dict,
                       names: dict[str, str], base_path: Path | None = None) -> None:
        error = await self.run_check(validate_inputs, str(mesh_path), str(boundary_path), settings,
                                     None if base_path is None else str(base_path),
                                     self.server.machine.shared(),
                                     timeout=120, what="the mesh", code="invalid_mesh")
        if error:
            # The libraries name our staging paths; the client knows its own file names.
            for key, path in (("mesh", mesh_path), ("boundary", boundary_path)):
                error = error.replace(f"{key} {path}", str(path))
                error = error.replace(str(path), f"{key} {names[key]!r}")
                if error.startswith(f"{key}: "):  # the geometry checks name no file
                    error = f"{key} {names[key]!r}: " + error[len(key) + 2:]
            code = "invalid_boundary" if error.startswith("boundary") else (
                "invalid_settings" if error.startswith("setting") else
                "invalid_base" if error.startswith(("placement", "base")) else "invalid_mesh")
            raise bad_request(error, code)

    async def check_gcode(self, path: Path, name: str, code: str = "invalid_gcode") -> None:
        max_line = int(self.server.config.limits.max_gcode_line_kb * 1024)
        model = self.server.machine.model
        extended = model is not None and model.config.flavour == "klipper"
        if path.stat().st_size <= SMALL_GCODE:
            # a fraction of a millisecond of scanning: a worker process (a fork, a pool, its
            # exit) would cost far more, at every submission of a flood, than the check itself
            error = await asyncio.to_thread(gcode_file_error, str(path), name, max_line, extended,
                                            model)
        else:
            error = await self.run_check(gcode_file_error, str(path), name, max_line, extended, model,
                                         timeout=300, what=f"G-code {name!r}", code=code)
        if error:
            raise bad_request(error, code)

    # -- scheduling ------------------------------------------------------------------------
    def kick(self) -> None:
        if self._closing:
            return
        free = self.config.workers - len(self.tasks)
        if free <= 0:
            return
        for job in self.storage.list_jobs(states=["queued"]):
            if free <= 0:
                break
            if job["id"] in self.tasks:
                continue
            self.tasks[job["id"]] = asyncio.get_running_loop().create_task(self._slice(job))
            free -= 1

    async def _slice(self, job: dict) -> None:
        job_id = job["id"]
        jobs = self.server.jobs
        job_dir = self.storage.job_dir(job_id)
        try:
            job = self.storage.get_job(job_id)
            if job is None or job["state"] != "queued":
                return  # cancelled or removed between the kick and this task's first step
            calibration = self.server.calibration.current()
            (job_dir / PROGRESS_FILE).unlink(missing_ok=True)
            self.progress[job_id] = 0.0
            jobs.set_state(job_id, "slicing", reason=None)
            from c5xd.jobs.files import mesh_file
            run = WorkerRun(self.context, slice_job, str(job_dir), str(mesh_file(job_dir)),
                            job["settings"], self.server.machine.shared(),
                            calibration["offsets"] if calibration else None,
                            job["name"] or job_id, nice=self.config.nice)
            self.runs[job_id] = run
            await run.start()
            result = await self._watch(job_id, run, job_dir)
            if run.killed:
                return  # cancelled or re-sliced: whoever killed it set the state
            if "error" in result:
                jobs.set_state(job_id, "failed", reason=f"slicing failed: {result['error']}")
            else:
                used = None if calibration is None else {
                    k: calibration[k] for k in ("id", "time", "method", "routine", "offsets")}
                self.progress[job_id] = 1.0
                # "sliced": the job's place in the queue is the queue's, and may have moved
                jobs.set_state(job_id, "ready", report=result["report"], calibration=used)
        except BrokenProcessPool:
            if not self.runs.get(job_id) or not self.runs[job_id].killed:
                jobs.set_state(job_id, "failed", reason="slicing failed: the worker process died")
        except asyncio.CancelledError:
            raise
        except Exception as exc:
            log.exception("slicing %s", job_id)
            if self.storage.get_job(job_id):
                jobs.set_state(job_id, "failed", reason=f"slicing failed: {exc}")
        finally:
            self.runs.pop(job_id, None)
            self.tasks.pop(job_id, None)
            self.progress.pop(job_id, None)
            if not self._closing:
                self.kick()     # the queue hears of a ready job from the store (job:state_changed)

    async def _watch(self, job_id: str, run: WorkerRun, job_dir: Path) -> dict:
        path = job_dir / PROGRESS_FILE
        last = -1.0
        limit = self.config.time_limit_s
        deadline = time.monotonic() + limit
        while True:
            try:
                return await run.result(timeout=0.25)
            except asyncio.TimeoutError:
                if run.killed:
                    return {}
                if time.monotonic() > deadline:  # the worker is killed; the job says why
                    run.kill(cancelled=False)
                    return {"error": f"it took longer than {limit:g} s (slicing.time_limit_s); "
                                     f"coarser settings (a wider bead, a longer max_segment) "
                                     f"slice faster"}
            except (BrokenProcessPool, asyncio.CancelledError):
                # A killed worker ends its future one way or the other; a real cancel of this
                # task still propagates.
                if run.killed and not asyncio.current_task().cancelling():
                    return {}
                raise
            try:
                data = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
            fraction = float(data.get("fraction", 0))
            if fraction != last:
                last = fraction
                self.progress[job_id] = fraction
                self.server.events.publish("slicing_progress", {
                    "id": job_id, "progress": fraction, "stage": data.get("stage")})

    async def cancel(self, job_id: str) -> None:
        run = self.runs.get(job_id)
        task = self.tasks.get(job_id)
        if run:
            run.kill()
        if task:
            await asyncio.gather(task, return_exceptions=True)
