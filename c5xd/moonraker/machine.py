"""``machine.system_info`` and ``machine.proc_stats``: the host c5xd runs on, as Moonraker
describes it (front ends show it and wait for both on connect). What c5xd does not manage (OS
services, CAN buses, a Pi's throttling) is empty, not invented."""
from __future__ import annotations

import os
import platform
import sys
import time
from typing import TYPE_CHECKING, Any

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
