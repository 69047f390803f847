"""The printer profile OctoPrint clients ask for, made from the machine config.

Cura reads the current profile's name, model and axis speeds; OctoPrint's ``/api/printer``
leaves the bed out when the profile has no heated bed. c5xd has one machine, so one profile,
``_default``, always current, made from the machine component (its config, its heaters).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from aiohttp import web

from c5xd.http.errors import not_found
from .common import TAG, base_url

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

PROFILE_ID = "_default"


class PrinterProfile:
    def __init__(self, server: "Daemon"):
        self.server = server
        reg = server.register_endpoint
        reg("GET", "/api/printerprofiles", self.handle_list, tag=TAG,
            summary="OctoPrint printer profiles: the one machine, from its config")
        reg("GET", "/api/printerprofiles/{profile}", self.handle_one, tag=TAG,
            summary="One OctoPrint printer profile")

    @property
    def machine(self):
        """The machine config (None if it could not be loaded)."""
        model = self.server.machine.model
        return model.config if model is not None else None

    def letter(self, axis: str) -> str:
        """The machine's letter for OctoPrint's axis x, y or z."""
        found = [a.letter for a in self.server.machine.axes if a.role == axis]
        return found[0] if found else axis.upper()

    @property
    def extruders(self) -> list:
        """The tools with a heater (a probe is a tool too, but lays nothing)."""
        return [h for h in self.server.machine.heaters if h.tool is not None]

    @property
    def heated_bed(self) -> bool:
        return any(h.tool is None for h in self.server.machine.heaters)

    def describe(self, request: web.Request) -> dict:
        m = self.machine
        axes = {}
        volume = {"formFactor": "rectangular", "origin": "lowerleft", "width": 0.0,
                  "depth": 0.0, "height": 0.0, "custom_box": False}
        if m is not None:
            for axis, size in (("x", "width"), ("y", "depth"), ("z", "height")):
                a = getattr(m.axes, axis)
                axes[axis] = {"speed": round(float(a.max_speed) * 60), "inverted": False}
                if a.min is not None and a.max is not None:
                    volume[size] = float(a.max) - float(a.min)
        axes["e"] = {"speed": 300, "inverted": False}
        tools = self.extruders
        numbers = {h.tool for h in tools}
        nozzle = next((t.nozzle_diameter for t in (m.tools if m is not None else [])
                       if t.number in numbers and t.nozzle_diameter), 0.4)
        name = m.name if m is not None else "c5xd"
        return {"id": PROFILE_ID, "name": name, "model": name, "color": "default",
                "current": True, "default": True,
                "resource": f"{base_url(request)}/api/printerprofiles/{PROFILE_ID}",
                "volume": volume, "heatedBed": self.heated_bed, "heatedChamber": False,
                "axes": axes,
                "extruder": {"count": max(1, len(tools)), "nozzleDiameter": nozzle,
                             "sharedNozzle": False,
                             "offsets": [[0.0, 0.0] for _ in range(max(1, len(tools)))]}}

    async def handle_list(self, request: web.Request) -> web.Response:
        return web.json_response({"profiles": {PROFILE_ID: self.describe(request)}})

    async def handle_one(self, request: web.Request) -> web.Response:
        if request.match_info["profile"] != PROFILE_ID:
            raise not_found(f"no printer profile {request.match_info['profile']!r} "
                            f"(c5xd has one: {PROFILE_ID!r})")
        return web.json_response(self.describe(request))
