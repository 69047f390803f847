"""Klipper's printer objects, made from c5xd's own state: what ``printer.objects.query`` and
``subscribe`` answer and ``notify_status_update`` pushes.

Every object is computed from the printer's status (one dict: c5xd/printer/printer.py) and the
job that printed last; nothing here is a second copy of the printer's state. Klipper's
``toolhead.position`` is ``[x, y, z, e]``; a 5-axis machine's rotary axes follow as
``[x, y, z, e, a, b]`` (by the machine config's letters, ``toolhead.axes`` names them), so a
front end that reads the first four sees what it expects and nothing hides the rotary axes.

What no firmware report tells (the axes homed, the fans, babysteps, the display message, the
modes and factors) is the printer's ``commanded`` status: what the lines sent have set, kept
by its console feed (c5xd/printer/console.py), the one writer. ``configfile`` is the machine
YAML in Klipper's sections (configfile.py), ``gcode`` the commands c5xd takes
(commands.py).
"""
from __future__ import annotations

import re

import time
from typing import TYPE_CHECKING, Any, Callable

from .names import heater_object

if TYPE_CHECKING:
    from c5xd.daemon import Daemon

# c5xd's job state -> Klipper's print_stats.state
PRINT_STATES = {"printing": "printing", "paused": "paused", "done": "complete",
                "failed": "error", "cancelled": "cancelled"}


def klippy_state(status: dict) -> tuple[str, str]:
    """(Klipper's state, its message) for the printer's status."""
    state = status["state"]
    if state == "halted":
        # the way back in this door's words: Mainsail and Fluidd offer FIRMWARE_RESTART (their
        # "Firmware Restart" button), not c5xd's own route
        why = re.sub(r"\s*\(POST /api/printer/connect[^)]*\)", "",
                     status.get("error") or "emergency stop")
        return "shutdown", (f"Printer is halted: {why}\nOnce the underlying issue is corrected, "
                            'use the "FIRMWARE_RESTART" command to reconnect the printer.')
    if state == "unresponsive":
        return "error", status.get("error") or "the firmware does not answer"
    if state == "offline":
        return "startup", f"Printer is not connected: {status.get('error') or 'connecting'}"
    return "ready", "Printer is ready"


def server_state(status: dict) -> str:
    """server.info's klippy_state: Klipper's state, or "disconnected" without a printer."""
    return "disconnected" if status["state"] == "offline" else klippy_state(status)[0]


class PrinterObjects:
    def __init__(self, server: "Daemon"):
        self.server = server
        self.last_job: dict | None = None    # the job that printed last (print_stats after it)
        self.makers: dict[str, Callable[[dict], dict]] = {
            "webhooks": self._webhooks, "configfile": self._configfile, "gcode": self._gcode,
            "print_stats": self._print_stats, "virtual_sdcard": self._virtual_sdcard,
            "pause_resume": self._pause_resume, "display_status": self._display_status,
            "idle_timeout": self._idle_timeout, "toolhead": self._toolhead,
            "gcode_move": self._gcode_move, "fan": self._fan, "heaters": self._heaters,
            "motion_report": self._motion_report}
        self._config: tuple[Any, dict] | None = None   # (the machine model, its configfile)
        self._motion: tuple[Any, dict] | None = None   # (the machine model, its speeds)
        self._commands: tuple[Any, dict] | None = None  # (the machine model, its commands)

    def job_changed(self, job: dict) -> None:
        if job.get("state") in PRINT_STATES:
            self.last_job = job

    def reset_print_stats(self) -> None:
        """Klipper's SDCARD_RESET_FILE (Mainsail's "clear job"): print_stats back to standby."""
        self.last_job = None

    def names(self) -> list[str]:
        heaters = [heater_object(h.tool) for h in self.server.machine.heaters]
        return [*self.makers, *heaters]

    def snapshot(self, wanted: dict[str, list[str] | None]) -> dict[str, dict]:
        """The objects asked for, each whole (None) or only the named fields; an unknown object
        is ``{}`` and an unknown field None, as Klipper answers them."""
        status = self.server.printer.status()
        heaters = {heater_object(h["tool"]): h for h in (status.get("heaters") or {}).values()}
        out: dict[str, dict] = {}
        for name, fields in wanted.items():
            if name in self.makers:
                obj = self.makers[name](status)
            elif name in heaters:
                obj = self._heater(heaters[name], status)
            else:
                out[name] = {}
                continue
            out[name] = obj if fields is None else {f: obj.get(f) for f in fields}
        return out

    # -- the objects --------------------------------------------------------------------------
    def _webhooks(self, status: dict) -> dict:
        state, message = klippy_state(status)
        return {"state": state, "state_message": message}

    def _job(self, status: dict) -> tuple[dict | None, dict | None]:
        """(the job now on the printer as the status has it, its record or the last one)"""
        live = status.get("job")
        if live is not None:
            record = self.last_job if self.last_job and self.last_job["id"] == live["id"] else None
            return live, record or self.server.storage.get_job(live["id"])
        return None, self.last_job

    def _print_stats(self, status: dict) -> dict:
        live, record = self._job(status)
        if record is None:
            return {"filename": "", "total_duration": 0.0, "print_duration": 0.0,
                    "filament_used": 0.0, "state": "standby", "message": "",
                    "info": {"total_layer": None, "current_layer": None}}
        state = PRINT_STATES.get(record.get("state"), "standby")
        if live is not None:
            state = "paused" if live.get("paused_at") else "printing"
            duration = float(live.get("elapsed") or 0.0)
        elif record.get("started") and record.get("finished"):
            duration = record["finished"] - record["started"]
        else:
            duration = 0.0
        info = self._layers(live, record)
        return {"filename": self.filename(record), "total_duration": round(duration, 3),
                "print_duration": round(duration, 3), "filament_used": 0.0, "state": state,
                "message": (record.get("reason") or "") if state in ("error", "cancelled") else "",
                "info": info}

    def _layers(self, live: dict | None, record: dict) -> dict:
        """print_stats.info: the layer of how many, from the file's marks while it prints
        (c5xd/printer/layers.py, as Klipper's SET_PRINT_STATS_INFO sets it); after it, where
        it ended, as Klipper keeps it until the next print or SDCARD_RESET_FILE."""
        if live is not None:
            job, line = live, live.get("line")
        else:   # the job event's (public) record says it under progress, the store's row not
            job, line = record, record.get("last_line", (record.get("progress") or {}).get("line"))
        current, total = self.server.progress.layer(job["id"], int(line or 0))
        return {"total_layer": total, "current_layer": current}

    def filename(self, job: dict) -> str:
        from .files import job_path
        return job_path(self.server, job) or job.get("name") or ""

    def _virtual_sdcard(self, status: dict) -> dict:
        live, record = self._job(status)
        progress = 0.0
        if live is not None:
            progress = float(live.get("progress") or 0.0)
        elif record is not None and record.get("state") == "done":
            progress = 1.0
        line, total = (live or {}).get("line") or 0, (live or {}).get("total_lines") or 0
        return {"file_path": self.filename(record) if record else None,
                "progress": round(min(max(progress, 0.0), 1.0), 4),
                "is_active": live is not None and not live.get("paused_at"),
                # c5xd streams lines, it reads no file: positions are in lines
                "file_position": line, "file_size": total}

    def _axes(self) -> list:
        axes = list(self.server.machine.axes)
        linear = [a for a in axes if not a.rotary]
        return [*linear[:3], None, *[a for a in axes if a.rotary]]   # None: E's place

    def _toolhead(self, status: dict) -> dict:
        position = status.get("position") or {}
        axes = self._axes()
        pos = [0.0 if a is None else float(position.get(a.letter) or 0.0) for a in axes]
        low = [0.0 if a is None or a.min is None else float(a.min) for a in axes]
        high = [0.0 if a is None or a.max is None else float(a.max) for a in axes]
        tool = status.get("tool")
        motion = self.motion()
        return {"homed_axes": self._commanded(status)["homed"].lower(), "position": pos,
                "axis_minimum": low, "axis_maximum": high,
                "axes": ["e" if a is None else a.letter.lower() for a in axes],
                "extruder": heater_object(tool or 0), "print_time": 0.0,
                "estimated_print_time": 0.0, "stalls": 0, **motion}

    def motion(self) -> dict:
        """Klipper's [printer] speeds from the machine YAML (the flavour's defaults where it is
        silent, as the time estimates take them: kinematics/motion.py); made once a model."""
        model = self.server.machine.model
        if self._motion is not None and self._motion[0] is model:
            return self._motion[1]
        out = {"max_velocity": 300.0, "max_accel": 3000.0, "minimum_cruise_ratio": 0.5,
               "square_corner_velocity": 5.0}
        if model is not None:
            from kinematics.motion import limits
            lim = limits(model)
            out = {"max_velocity": float(max(lim.max_speed[:2])), "max_accel": lim.accel,
                   "minimum_cruise_ratio": lim.minimum_cruise_ratio,
                   "square_corner_velocity": lim.square_corner_velocity}
        self._motion = (model, out)
        return out

    @staticmethod
    def _commanded(status: dict) -> dict:
        from c5xd.printer.console import Commanded
        return status.get("commanded") or Commanded().describe("")

    def _gcode_move(self, status: dict) -> dict:
        pos = self._toolhead(status)["position"]
        done = self._commanded(status)
        step = done["babystep"]
        # Klipper's homing_origin is SET_GCODE_OFFSET's; here the babysteps it became
        origin = [float(step.get(a.letter, 0.0)) if a is not None and a.role in "xyz" else 0.0
                  for a in self._axes()]
        return {"speed_factor": done["speed_factor"], "speed": float(done.get("feed", 1500.0)),
                "extrude_factor": done["extrude_factor"],
                "absolute_coordinates": not done["relative"],
                "absolute_extrude": not done["relative_e"],
                "homing_origin": origin, "position": pos, "gcode_position": pos}

    def _motion_report(self, status: dict) -> dict:
        """Klipper's motion_report: ``live_position`` as toolhead's (the rotary axes after E,
        where Klipper puts its extra axes too); ``live_velocity`` / ``live_extruder_velocity``
        the planned speed of the command under way while a job prints (c5xd's planner, the
        progress model's: c5xd/printer/progress.py ``velocity``), 0 when idle or paused, as
        Klipper's is when nothing moves. ``steppers`` the stepper sections of ``configfile``
        (Fluidd lists its steppers from it), ``trapq`` Klipper's two queues."""
        live = status.get("job")
        v = ve = 0.0
        if live is not None and not live.get("paused_at"):
            v, ve = self.server.progress.velocity(live["id"], int(live.get("line") or 0),
                                                  int(live.get("total_lines") or 0))
        sections = self._configfile(status)["settings"]
        extruders = [heater_object(h.tool) for h in self.server.machine.heaters
                     if h.tool is not None]
        steppers = [name for name in sections
                    if name.startswith(("stepper_", "manual_stepper "))] + extruders
        return {"live_position": self._toolhead(status)["position"], "live_velocity": v,
                "live_extruder_velocity": ve, "steppers": steppers,
                "trapq": ["toolhead", *extruders]}

    def _fan(self, status: dict) -> dict:
        """The part cooling fan (M106/M107 without P, or P0)."""
        return {"speed": float(self._commanded(status)["fans"].get("0", 0.0)), "rpm": None}

    def _pause_resume(self, status: dict) -> dict:
        live = status.get("job")
        return {"is_paused": bool(live and live.get("paused_at"))}

    def _display_status(self, status: dict) -> dict:
        return {"progress": self._virtual_sdcard(status)["progress"],
                "message": self._commanded(status)["message"]}

    def _idle_timeout(self, status: dict) -> dict:
        """Klipper's "Printing" while a job runs (not paused) or a console command or routine
        holds the printer; "Ready" otherwise. c5xd turns no motors off by itself: no
        timeout."""
        live = status.get("job")
        printing = bool(live and not live.get("paused_at")) or \
            self.server.printer.conn.busy is not None
        return {"state": "Printing" if printing else "Ready",
                "printing_time": float(live.get("elapsed") or 0.0) if live else 0.0,
                "idle_timeout": 0.0}

    def _gcode(self, status: dict) -> dict:
        model = self.server.machine.model
        if self._commands is None or self._commands[0] is not model:
            from .commands import help_texts
            self._commands = (model, {"commands": {
                name: {"help": text} for name, text in help_texts(self.server).items()}})
        return self._commands[1]

    def _configfile(self, status: dict) -> dict:
        model = self.server.machine.model
        if self._config is None or self._config[0] is not model:
            from .configfile import configfile
            self._config = (model, configfile(self.server, self.motion()))
        return self._config[1]

    def _heaters(self, status: dict) -> dict:
        names = [heater_object(h.tool) for h in self.server.machine.heaters]
        return {"available_heaters": names, "available_sensors": names, "available_monitors": []}

    @staticmethod
    def _heater(h: dict, status: dict) -> dict:
        out: dict[str, Any] = {"temperature": round(float(h.get("actual") or 0.0), 2),
                               "target": float(h.get("target") or 0.0), "power": 0.0}
        if h.get("tool") is not None:
            out["can_extrude"] = (h.get("actual") or 0.0) >= 170.0   # Klipper's min_extrude_temp
            out["pressure_advance"], out["smooth_time"] = 0.0, 0.04
        return out


def changed(old: dict[str, dict], new: dict[str, dict]) -> dict[str, dict]:
    """The fields of ``new`` that differ from ``old`` (notify_status_update's params)."""
    out = {}
    for name, obj in new.items():
        before = old.get(name, {})
        diff = {k: v for k, v in obj.items() if before.get(k, _MISSING) != v}
        if diff:
            out[name] = diff
    return out


_MISSING = object()


def eventtime() -> float:
    """Klipper's eventtime is its monotonic clock; front ends only compare them."""
    return round(time.monotonic(), 6)
