"""Calibration offsets: run the probe routines, store every result, apply the current one.

The routines themselves (probing over the link and fitting ``c_A``, ``c_B``, tool offsets) live
in ``c5xd/calibration*``; this component runs them, stores each result with its time, method
and residuals, and hands the current offsets to every job sliced afterwards. A job records
which offsets it was sliced with.
"""
from __future__ import annotations

import asyncio
import importlib
import inspect
import logging
import pkgutil
import threading
import time
from typing import TYPE_CHECKING, Any

from aiohttp import web
import kinematics  # noqa: F401  (loaded with the daemon: see jobs.py)

from c5xd.http.errors import ApiError, bad_request, conflict, not_found
from c5xd.http.finite import non_finite
from c5xd.printer.gcode import clean_line, command_word

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

log = logging.getLogger("c5xd.probing.offsets")


async def lift_clear(printer, stop_lines, what: str) -> None:
    """After a routine stopped: ``stop_lines(z)`` sent from where the probe really is (moves
    done, then asked), so the lift reaches the clearance above it, as a cancel's does; a link
    that fails meanwhile is logged, not raised (this runs on the way out of a failure)."""
    from c5xd.link import LinkError
    machine = printer.machine
    try:
        for line in ("M400", "M114"):
            await asyncio.wait_for(printer.conn.command(line), 60)
        z = printer.status()["position"].get(machine.linear[2:3] or "Z")
        for line in stop_lines(z):
            await asyncio.wait_for(printer.conn.command(line), 60)
    except (LinkError, asyncio.TimeoutError) as exc:
        log.warning("lifting clear after %s: %s", what, exc)

_VEC3 = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
# What Machine.with_calibration takes; the machine model still judges the values.
OFFSETS_SCHEMA = {"type": "object", "minProperties": 1, "additionalProperties": False,
                  "properties": {"c_A": _VEC3, "u_A": _VEC3, "c_B": _VEC3, "u_B": _VEC3,
                                 "tool_offsets": {"type": "object", "additionalProperties": _VEC3}}}


PROBES = frozenset({"G38.2", "G38.3", "G38.4", "G38.5", "G30"})


class CalibrationStopped(Exception):
    pass


class RoutineRun:
    """A probe routine under way: what it has done so far, and whether a stop was asked for."""

    def __init__(self, routine: str):
        self.routine, self.started = routine, time.time()
        self.commands = self.probes = 0
        self.command: str | None = None
        self.stop = False
        # the routine runs on the link's thread and the stop comes from the HTTP loop: one lock
        # makes "checked the stop, then sent" and "asked to stop, named the last command" atomic,
        # so the command a stop reports is the last one the routine ever sends
        self._lock = threading.Lock()

    def begin(self, line: str) -> None:
        with self._lock:
            if self.stop:
                raise CalibrationStopped(line)
            self.command = line

    def ask_stop(self) -> dict:
        with self._lock:
            self.stop = True
            return self.describe()

    def describe(self) -> dict:
        return {"routine": self.routine, "started": self.started,
                "elapsed": round(time.time() - self.started, 1), "commands": self.commands,
                "probes": self.probes, "command": self.command, "stopping": self.stop}


class _TrackedLink:
    """The printer link as a routine sees it: each command counted (the run's progress, on the
    calibration_progress event), and none sent once a stop is asked for."""

    def __init__(self, link, run: RoutineRun, changed):
        self._link, self._run, self._changed = link, run, changed

    def __getattr__(self, name):
        return getattr(self._link, name)

    async def command(self, line: str):
        self._run.begin(line)
        self._changed()
        out = await self._link.command(line)
        self._run.commands += 1
        if command_word(clean_line(line)) in PROBES:
            self._run.probes += 1
        self._changed()
        return out


class Calibration:
    def __init__(self, server: "Daemon"):
        self.server = server
        self.storage = server.storage
        self.running: RoutineRun | None = None
        reg = server.register_endpoint
        reg("GET", "/api/calibration", self.handle_get, tag="calibration",
            summary="The current offsets and every stored calibration result, newest first")
        reg("POST", "/api/calibration", self.handle_set, tag="calibration", status=201,
            summary="Store offsets measured elsewhere (method 'manual' unless given)",
            body={"application/json": {"schema": {"type": "object", "required": ["offsets"],
                  "properties": {"offsets": OFFSETS_SCHEMA, "method": {"type": "string"},
                                 "residuals": {}}}}})
        reg("POST", "/api/calibration/run", self.handle_run, tag="calibration", status=201,
            summary="Run a probe routine over the printer link and store its result",
            body={"application/json": {"schema": {"type": "object", "required": ["routine"],
                  "properties": {"routine": {"type": "string", "enum": sorted(self.routines())},
                                 "params": {"type": "object"}}}}})
        reg("POST", "/api/calibration/stop", self.handle_stop, tag="calibration",
            summary="Stop the probe routine under way: no command after the current one, the "
                    "probe lifted clear; nothing is stored")
        reg("GET", "/api/calibration/routines", self.handle_routines, tag="calibration",
            summary="The probe routines this daemon can run")
        reg("POST", "/api/calibration/{cal_id}/activate", self.handle_activate,
            tag="calibration", path_schemas={"cal_id": {"type": "integer", "minimum": 1}}, summary="Make an earlier calibration result the current one")

    async def start(self) -> None:
        self.routines()  # import the routine modules now rather than inside a request

    def current(self) -> dict | None:
        """The chosen result, else the newest; never one holding a NaN or an infinity (stored
        before offsets were checked for them: the next job would fail on it)."""
        cal_id = self.storage.get_setting("calibration.current")
        if cal_id is not None:
            cal = self.storage.get_calibration(cal_id)
            if cal is not None and _unusable(cal) is None:
                return cal
        return next((c for c in self.storage.calibrations() if _unusable(c) is None), None)

    def history(self) -> list[dict]:
        """Every stored result, newest first; one that cannot be used says why."""
        return [{**c, "invalid": why} if (why := _unusable(c)) else c
                for c in self.storage.calibrations()]

    async def store(self, method: str, offsets: dict, residuals: Any = None,
                    routine: str | None = None, details: Any = None) -> dict:
        """Store a result. A routine measures part of the geometry (the A axis, one tool), so the
        stored offsets are the current ones updated with what was measured; ``details.measured``
        keeps what this run alone found."""
        await asyncio.to_thread(self._check_offsets, offsets)  # derives a calibrated model
        merged = merge_offsets((self.current() or {}).get("offsets") or {}, offsets)
        await asyncio.to_thread(self._check_offsets, merged)
        details = {**(details or {}), "measured": offsets}
        cal = self.storage.add_calibration(method, merged, residuals, routine, details)
        self.storage.set_setting("calibration.current", cal["id"])
        self.server.machine.set_calibration(merged)
        self.server.events.publish("calibration_changed", cal)
        return cal

    def _check_offsets(self, offsets: Any) -> None:
        if not isinstance(offsets, dict) or not offsets:
            raise bad_request("'offsets' must be a non-empty JSON object", "invalid_offsets")
        if (where := non_finite(offsets, "offsets")) is not None:  # a routine's fit, too
            raise bad_request(f"'{where}' must be a finite number", "invalid_offsets")
        if not isinstance(offsets.get("tool_offsets", {}), dict):
            raise bad_request("'offsets.tool_offsets' must be an object of tool: [x, y, z]",
                              "invalid_offsets")
        nominal = self.server.machine.nominal
        if nominal is None:
            return  # no machine model: nothing to check against here
        try:  # the machine model is the judge of what an offset is
            nominal.with_calibration(offsets)
        except (ValueError, TypeError, KeyError, AttributeError) as exc:
            raise bad_request(f"offsets rejected by the machine model: {exc}",
                              "invalid_offsets") from None

    def machine(self):
        """The machine model with the current offsets applied (None when it cannot load)."""
        return self.server.machine.model

    def nominal(self, routine, params: dict | None = None) -> dict:
        """The routine's nominal-geometry parameters, from the machine model as calibrated so far,
        so a probe starts from where the machine believes its axes are: the tilt axis's line and
        direction, the platter centre (a cartesian printer's bed centre), the rotary letters and
        the firmware's sense of them, and for a tool the offset it has now and its name."""
        machine = self.machine()
        if machine is None:
            return {}
        part = self.server.machine
        geometry = machine.config.geometry
        if geometry is not None:
            known: dict[str, Any] = {"c_A": list(geometry.c_A), "c_B": list(geometry.c_B),
                                     "u_A": list(geometry.u_A), "signs": list(part.rotary_signs())}
        else:
            known = {"c_B": list(part.bed_centre())}
        rotary = part.rotary
        if len(rotary) == 2 or not rotary:
            known["axes"] = rotary
        number = (params or {}).get("tool", inspect.signature(routine).parameters.get("tool"))
        number = getattr(number, "default", number)
        tool = next((t for t in machine.config.tools if t.number == number), None)
        if tool is not None:
            known["tool_offset"], known["tool_name"] = list(tool.offset), tool.name
        accepted = inspect.signature(routine).parameters
        return {k: v for k, v in known.items() if k in accepted}

    # -- routines -------------------------------------------------------------------------
    def routines(self) -> dict[str, Any]:
        """Public coroutine functions ``run_*`` in the c5xd.probing.calibration* modules, by name."""
        from c5xd import probing
        found: dict[str, Any] = {}
        for info in pkgutil.iter_modules(probing.__path__):
            if not info.name.startswith("calibration"):
                continue
            try:
                module = importlib.import_module(f"{probing.__name__}.{info.name}")
            except Exception as exc:
                log.warning("cannot import %s.%s: %s", probing.__name__, info.name, exc)
                continue
            for name, fn in vars(module).items():
                if name.startswith("run_") and inspect.iscoroutinefunction(fn):
                    found[name[4:]] = fn
        return found

    async def handle_routines(self, request: web.Request) -> web.Response:
        return web.json_response({"routines": [
            {"name": name, "description": (inspect.getdoc(fn) or "").split("\n")[0]}
            for name, fn in sorted(self.routines().items())]})

    async def handle_run(self, request: web.Request) -> web.Response:
        from c5xd.http.bodies import json_body
        body = await json_body(request)
        routines = self.routines()
        name = body.get("routine")
        if not isinstance(name, str) or name not in routines:
            raise bad_request(f"unknown routine {name!r}; routines: "
                              f"{', '.join(sorted(routines)) or 'none available'}")
        params = body.get("params", {})
        if not isinstance(params, dict):
            raise bad_request("'params' must be a JSON object")
        if "rotary" in getattr(routines[name], "requires", {"rotary"}) \
                and not self.server.machine.rotary:
            raise conflict(f"the {self.server.machine.kind} machine has no rotary axes: "
                           f"there is no axis geometry to calibrate ({name}); "
                           "tool_z_offset works on it")
        printer = self.server.printer
        if "sideways_touch" in getattr(routines[name], "requires", ()) and \
                (missing := getattr(printer.conn, "no_sideways_touch", None)):
            raise ApiError(422, "calibration_unsupported",
                           f"routine {name} touches its reference block from the side (G38.2 "
                           f"along X and Y): {missing}; nothing was moved")
        params = {**await asyncio.to_thread(self.nominal, routines[name], params), **params}
        if self.running is not None:
            raise conflict(f"calibration {self.running.routine} is running: stop it or wait")
        if not printer.can_start():
            raise conflict("the printer must be connected and idle to calibrate "
                           f"(it is {printer.status()['state']})")
        from c5xd.link import LinkError
        run = self.running = RoutineRun(name)
        self._progress()
        try:
            # the printer is the routine's until it ends: no job starts into it (the queue
            # hears when it is free again)
            async with printer.conn.routine_session(name):
                try:
                    # the routine probes on the link's own thread (c5xd/printer/connection.py);
                    # its progress comes back to this loop
                    loop = asyncio.get_running_loop()
                    changed = lambda: loop.call_soon_threadsafe(self._progress)  # noqa: E731

                    async def tracked(link, **kw):
                        return await routines[name](_TrackedLink(link, run, changed), **kw)
                    result = await printer.conn.run_on_link(tracked, **params)
                except CalibrationStopped:
                    await self._lift_clear(printer)
                    raise conflict(f"calibration {name} stopped by request after "
                                   f"{run.commands} command(s), {run.probes} probe(s); nothing "
                                   f"stored", "stopped") from None
                except TypeError as exc:
                    raise bad_request(f"routine {name}: {exc}") from None
                except ValueError as exc:
                    raise ApiError(422, "calibration_failed", f"routine {name}: {exc}") from None
                except LinkError as exc:    # the printer went away under the routine
                    raise ApiError(502, "printer_unreachable",
                                   f"routine {name}: the printer was lost after "
                                   f"{run.commands} command(s), {run.probes} probe(s): {exc}; "
                                   "nothing stored") from None
        finally:
            self.running = None
            self._progress()
        offsets = _get(result, "offsets")
        residuals = _get(result, "residuals")
        details = {k: v for k, v in (_as_dict(result) or {}).items()
                   if k not in ("offsets", "residuals")}
        cal = await self.store(f"probe:{name}", offsets, residuals, name, _jsonable(details))
        return web.json_response(cal, status=201)

    def _progress(self) -> None:
        self.server.events.publish("calibration_progress",
                                   {"running": self.running.describe() if self.running else None})

    async def _lift_clear(self, printer) -> None:
        """After a stop: the probe lifted straight up, clear of the part, then the end script."""
        machine = self.server.machine
        await lift_clear(printer, lambda z: machine.lift_and_end(z, "calibration"),
                         "a stopped calibration")

    async def handle_stop(self, request: web.Request) -> web.Response:
        if self.running is None:
            raise conflict("no calibration is running")
        described = self.running.ask_stop()
        self._progress()
        return web.json_response({"running": described})

    async def handle_get(self, request: web.Request) -> web.Response:
        return web.json_response({"current": self.current(),
                                  "history": self.history(),
                                  "running": self.running.describe() if self.running else None})

    async def handle_set(self, request: web.Request) -> web.Response:
        from c5xd.http.bodies import json_body
        body = await json_body(request)
        method = body.get("method", "manual")
        if not isinstance(method, str):
            raise bad_request("'method' must be a string")
        cal = await self.store(method, body.get("offsets"), _jsonable(body.get("residuals")))
        return web.json_response(cal, status=201)

    async def handle_activate(self, request: web.Request) -> web.Response:
        try:
            cal_id = int(request.match_info["cal_id"])
        except ValueError:
            raise bad_request("a calibration id is an integer") from None
        cal = self.storage.get_calibration(cal_id)
        if cal is None:
            raise not_found(f"no calibration with id {cal_id}")
        if (why := _unusable(cal)) is not None:
            raise bad_request(f"calibration {cal_id} cannot be used: {why}", "invalid_offsets")
        self.storage.set_setting("calibration.current", cal_id)
        self.server.machine.set_calibration(cal.get("offsets") or {})
        self.server.events.publish("calibration_changed", cal)
        return web.json_response(cal)


def _unusable(cal: dict) -> str | None:
    where = non_finite(cal.get("offsets"), "offsets")
    return None if where is None else f"'{where}' is not a finite number"


def merge_offsets(base: dict, new: dict) -> dict:
    """``new`` over ``base``; tool offsets merge per tool."""
    out = {**base, **{k: v for k, v in new.items() if k != "tool_offsets"}}
    tools = {**(base.get("tool_offsets") or {}), **(new.get("tool_offsets") or {})}
    if tools:
        out["tool_offsets"] = tools
    return out


def _as_dict(obj: Any) -> dict | None:
    if isinstance(obj, dict):
        return obj
    if hasattr(obj, "to_dict"):
        return obj.to_dict()
    if hasattr(obj, "__dataclass_fields__"):
        import dataclasses
        return dataclasses.asdict(obj)
    return None


def _get(obj: Any, name: str) -> Any:
    d = _as_dict(obj)
    return _jsonable(d.get(name) if d is not None else getattr(obj, name, None))


def _jsonable(value: Any) -> Any:
    try:
        import numpy as np
    except ImportError:  # pragma: no cover
        np = None
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if np is not None and isinstance(value, np.ndarray):
        return value.tolist()
    if np is not None and isinstance(value, np.generic):
        return value.item()
    if hasattr(value, "__dataclass_fields__") or hasattr(value, "to_dict"):
        return _jsonable(_as_dict(value))
    return value
