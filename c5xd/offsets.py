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
from typing import TYPE_CHECKING, Any

from aiohttp import web
import kinematics  # noqa: F401  (loaded with the daemon: see jobs.py)

from .errors import ApiError, bad_request, conflict, not_found

if TYPE_CHECKING:
    from .server import Server

log = logging.getLogger("c5xd.offsets")

_VEC3 = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
# What Machine.with_calibration takes; the machine model still judges the values.
OFFSETS_SCHEMA = {"type": "object", "minProperties": 1, "additionalProperties": False,
                  "properties": {"c_A": _VEC3, "u_A": _VEC3, "c_B": _VEC3, "u_B": _VEC3,
                                 "tool_offsets": {"type": "object", "additionalProperties": _VEC3}}}


class Calibration:
    def __init__(self, server: "Server"):
        self.server = server
        self.storage = server.storage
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
        reg("GET", "/api/calibration/routines", self.handle_routines, tag="calibration",
            summary="The probe routines this daemon can run")
        reg("POST", "/api/calibration/{cal_id}/activate", self.handle_activate,
            tag="calibration", path_schemas={"cal_id": {"type": "integer", "minimum": 1}}, summary="Make an earlier calibration result the current one")

    async def start(self) -> None:
        self.routines()  # import the routine modules now rather than inside a request

    def current(self) -> dict | None:
        cal_id = self.storage.get_setting("calibration.current")
        if cal_id is not None:
            cal = self.storage.get_calibration(cal_id)
            if cal is not None:
                return cal
        latest = self.storage.calibrations(limit=1)
        return latest[0] if latest else None

    async def store(self, method: str, offsets: dict, residuals: Any = None,
                    routine: str | None = None, details: Any = None) -> dict:
        """Store a result. A routine measures part of the geometry (the A axis, one tool), so the
        stored offsets are the current ones updated with what was measured; ``details.measured``
        keeps what this run alone found."""
        await asyncio.to_thread(self._check_offsets, offsets)  # loads the machine model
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
        if not isinstance(offsets.get("tool_offsets", {}), dict):
            raise bad_request("'offsets.tool_offsets' must be an object of tool: [x, y, z]",
                              "invalid_offsets")
        try:  # the machine model is the judge of what an offset is
            from kinematics import load_machine
            load_machine(str(self.server.config.machine_path())).with_calibration(offsets)
        except ImportError:
            return
        except (ValueError, TypeError, KeyError, AttributeError) as exc:
            raise bad_request(f"offsets rejected by the machine model: {exc}",
                              "invalid_offsets") from None
        except OSError:
            return  # no machine file: nothing to check against here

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
        """Public coroutine functions ``run_*`` in the c5xd.calibration* modules, by name."""
        import c5xd
        found: dict[str, Any] = {}
        for info in pkgutil.iter_modules(c5xd.__path__):
            if not info.name.startswith("calibration"):
                continue
            try:
                module = importlib.import_module(f"c5xd.{info.name}")
            except Exception as exc:
                log.warning("cannot import c5xd.%s: %s", info.name, exc)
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
        from .jobs import json_body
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
        params = {**await asyncio.to_thread(self.nominal, routines[name], params), **params}
        printer = self.server.printer
        if not printer.can_start():
            raise conflict("the printer must be connected and idle to calibrate "
                           f"(it is {printer.status()['state']})")
        try:
            result = await printer.conn.run_on_link(routines[name], **params)
        except TypeError as exc:
            raise bad_request(f"routine {name}: {exc}") from None
        except ValueError as exc:
            raise ApiError(422, "calibration_failed", f"routine {name}: {exc}") from None
        offsets = _get(result, "offsets")
        residuals = _get(result, "residuals")
        details = {k: v for k, v in (_as_dict(result) or {}).items()
                   if k not in ("offsets", "residuals")}
        cal = await self.store(f"probe:{name}", offsets, residuals, name, _jsonable(details))
        return web.json_response(cal, status=201)

    async def handle_get(self, request: web.Request) -> web.Response:
        return web.json_response({"current": self.current(),
                                  "history": self.storage.calibrations()})

    async def handle_set(self, request: web.Request) -> web.Response:
        from .jobs import json_body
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
        self.storage.set_setting("calibration.current", cal_id)
        self.server.machine.set_calibration(cal.get("offsets") or {})
        self.server.events.publish("calibration_changed", cal)
        return web.json_response(cal)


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
