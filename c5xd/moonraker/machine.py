"""``machine.system_info`` and ``machine.proc_stats``: the host c5xd runs on, as Moonraker
describes it (front ends show it and wait for both on connect). What c5xd does not manage (OS
services, CAN buses, a Pi's throttling) is empty, not invented.

``machine.update.status`` / ``refresh``: Moonraker's update manager updates Moonraker, Klipper
and the front ends from their git repositories. c5xd updates none of them (it is installed as a
Python package), so the update manager is there to say that nothing is managed: no
``version_info`` entry, never busy, no GitHub requests made (Fluidd asks on connect when the
component is listed, and shows an empty "Software updates" card)."""
from __future__ import annotations

import os
import platform
import sys
import time
from typing import TYPE_CHECKING, Any

from .rpc import RpcError

if TYPE_CHECKING:
    from c5xd.daemon import Daemon
    from .rpc import Registry
    from .websocket import Websockets


def _meminfo() -> dict:
    out = {}
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                name, _, rest = line.partition(":")
                if name in ("MemTotal", "MemAvailable"):
                    out[name] = int(rest.split()[0])
    except OSError:
        return {}
    total, available = out.get("MemTotal"), out.get("MemAvailable")
    if total is None or available is None:
        return {}
    return {"total": total, "available": available, "used": total - available}


def _uptime() -> float:
    try:
        with open("/proc/uptime") as f:
            return float(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return 0.0


class MachineInfo:
    def __init__(self, server: "Daemon", rpc: "Registry", websockets: "Websockets"):
        self.server = server
        self.websockets = websockets
        rpc.method("machine.system_info", self.system_info, ("GET", "/machine/system_info"),
                   summary="the host: CPU, memory, OS, Python")
        rpc.method("machine.proc_stats", self.proc_stats, ("GET", "/machine/proc_stats"),
                   summary="this process's recent CPU and memory, the host's uptime")
        rpc.method("machine.update.status", self.update_status, ("GET", "/machine/update/status"),
                   summary="software updates (c5xd manages none: no entries)")
        rpc.method("machine.update.refresh", self.update_refresh,
                   ("POST", "/machine/update/refresh"),
                   summary="refresh the update state (nothing managed)")

    async def system_info(self, params: dict, conn: Any) -> dict:
        mem = _meminfo()
        return {"system_info": {
            "python": {"version": list(sys.version_info[:5]),
                       "version_string": sys.version.split()[0]},
            "cpu_info": {"cpu_count": os.cpu_count(), "bits": platform.architecture()[0],
                         "processor": platform.machine(), "cpu_desc": "",
                         "serial_number": "", "hardware_desc": "", "model": "",
                         "total_memory": mem.get("total"), "memory_units": "kB"},
            "sd_info": {},
            "distribution": {"name": platform.platform(), "id": sys.platform, "version": "",
                             "version_parts": {}, "like": "", "codename": ""},
            "available_services": [], "instance_ids": {"moonraker": "c5xd", "klipper": "c5xd"},
            "service_state": {},
            "virtualization": {"virt_type": "none", "virt_identifier": "none"},
            "network": {}, "canbus": {}}}

    async def proc_stats(self, params: dict, conn: Any) -> dict:
        now = self.websockets.proc_stats()
        mem = _meminfo()
        return {"moonraker_stats": [now["moonraker_stats"]],
                "throttled_state": {"bits": 0, "flags": []}, "cpu_temp": None,
                "network": {}, "system_cpu_usage": {},
                "system_memory": mem, "system_uptime": _uptime(),
                "websocket_connections": self.websockets.count(), "time": time.time()}

    async def update_status(self, params: dict, conn: Any) -> dict:
        return {"github_rate_limit": None, "github_requests_remaining": None,
                "github_limit_reset_time": None, "version_info": {}, "busy": False}

    async def update_refresh(self, params: dict, conn: Any) -> dict:
        name = params.get("name")
        if name is not None:   # Moonraker's answer for a name it does not manage
            raise RpcError(400, f"No updater registered for '{name}'")
        return await self.update_status(params, conn)
