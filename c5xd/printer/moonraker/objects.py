"""Klipper's printer objects, as Moonraker's subscription delivers them, read as c5xd's printer
state: one merged copy of every object's fields (``update`` takes the subscription's first
answer and each ``notify_status_update`` diff), and what c5xd shows from it.

- state: ``print_stats.state`` (``standby``, ``printing``, ``paused``, ``complete``,
  ``cancelled``, ``error``) and Klipper's own (``webhooks.state``: ``startup``, ``ready``,
  ``shutdown``, ``error``, with its ``state_message``);
- position: ``gcode_move.gcode_position`` (what ``M114`` reports) by ``gcode_move.axis_map``,
  which names the extra axes a job registered (``MANUAL_STEPPER ... GCODE_AXIS=B``);
- heaters: ``extruder``, ``extruder1``, ... as tools T0, T1, ... and ``heater_bed`` as B, the
  firmware names the machine model's heaters go by;
- progress: ``virtual_sdcard.file_position`` (the byte after the last line Klipper ran).
"""
from __future__ import annotations

# what c5xd subscribes to (None: every field)
OBJECTS: dict[str, list[str] | None] = {
    "webhooks": None, "print_stats": None, "virtual_sdcard": None,
    "toolhead": ["position", "homed_axes", "print_time"],
    "gcode_move": ["gcode_position", "axis_map"],
    "extruder": ["temperature", "target"], "heater_bed": ["temperature", "target"],
    "pause_resume": ["is_paused"], "probe": ["last_z_result", "last_query"],
}
ACTIVE = ("printing", "paused")
FINAL = ("complete", "cancelled", "error")


def heater_object(firmware: str) -> str | None:
    """Klipper's object for a heater by its firmware name (T0, T1, B)."""
    if firmware == "B":
        return "heater_bed"
    if firmware[:1] == "T" and firmware[1:].isdigit():
        n = int(firmware[1:])
        return "extruder" if n == 0 else f"extruder{n}"
    return None


class KlipperState:
    def __init__(self, heaters: list[str] = ("T0", "B")):
        self.objects: dict[str, dict] = {}
        self.heaters = [h for h in heaters if heater_object(h)]

    def subscription(self) -> dict:
        objects = dict(OBJECTS)
        for h in self.heaters:
            objects.setdefault(heater_object(h), ["temperature", "target"])
        return objects

    def reset(self, status: dict | None = None) -> None:
        self.objects = {}
        if status:
            self.update(status)

    def update(self, diff: dict) -> None:
        for name, fields in diff.items():
            if isinstance(fields, dict):
                self.objects.setdefault(name, {}).update(fields)

    def get(self, obj: str, field: str, default=None):
        return self.objects.get(obj, {}).get(field, default)

    # -- what c5xd shows --------------------------------------------------------------------
    @property
    def klippy(self) -> str:
        return self.get("webhooks", "state") or "disconnected"

    @property
    def klippy_message(self) -> str:
        return (self.get("webhooks", "state_message") or "").strip()

    @property
    def print_state(self) -> str:
        return self.get("print_stats", "state") or "standby"

    @property
    def filename(self) -> str:
        return self.get("print_stats", "filename") or ""

    def print_snapshot(self) -> tuple:
        """What tells one print of a file from the next: a new print resets its durations."""
        ps = self.objects.get("print_stats", {})
        return (ps.get("filename"), ps.get("state"), ps.get("total_duration"),
                ps.get("print_duration"))

    def file_position(self, remote: str) -> int | None:
        """How far Klipper has read ``remote`` (bytes), None while it reads another file."""
        path = self.get("virtual_sdcard", "file_path") or ""
        if path and path.replace("\\", "/").endswith("/" + remote):
            return int(self.get("virtual_sdcard", "file_position") or 0)
        return None

    def position(self) -> dict:
        """{letter: value} for X Y Z E and every registered extra axis."""
        pos = self.get("gcode_move", "gcode_position")
        axes = self.get("gcode_move", "axis_map") or {"X": 0, "Y": 1, "Z": 2, "E": 3}
        if not pos:
            return {}
        return {letter: round(float(pos[i]), 4) for letter, i in axes.items() if i < len(pos)}

    def temperatures(self) -> dict:
        """{firmware name: (actual, target)} for every heater Klipper reports."""
        out = {}
        for h in self.heaters:
            obj = self.objects.get(heater_object(h))
            if obj and "temperature" in obj:
                out[h] = (round(float(obj["temperature"]), 2), float(obj.get("target") or 0.0))
        return out

    def machine_state(self) -> str:
        """c5xd's word for what the printer does: idle, printing or paused."""
        state = self.print_state
        return state if state in ACTIVE else "idle"

    def describe(self) -> dict:
        """What the printer's status shows of Klipper itself."""
        ps = self.objects.get("print_stats", {})
        return {"state": self.klippy, "message": self.klippy_message or None,
                "print_state": self.print_state, "filename": self.filename or None,
                "print_message": ps.get("message") or None,
                "print_duration": ps.get("print_duration"),
                "progress": self.get("virtual_sdcard", "progress"),
                "homed_axes": self.get("toolhead", "homed_axes"),
                "probe": self.objects.get("probe") or None}
