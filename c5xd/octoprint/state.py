"""c5xd's printer state in OctoPrint's words: the state text, its flags and the heaters.

OctoPrint clients decide what a printer does from ``state.flags`` (Cura, Home Assistant) or
the state text (``/api/job``). The printer component says ``offline``, ``halted`` or the link's
state; this module is the one place that translates.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from c5xd.printer.printer import Printer

# c5xd's state -> OctoPrint's state text and the flags that are set in it
_STATES = {
    "offline": ("Offline", {"closedOrError"}),
    "disconnected": ("Offline", {"closedOrError"}),
    "halted": ("Error", {"closedOrError", "error"}),
    "unresponsive": ("Error", {"closedOrError", "error"}),
    "idle": ("Operational", {"operational", "ready"}),
    "starting": ("Starting", {"operational", "printing"}),
    "printing": ("Printing", {"operational", "printing"}),
    "pausing": ("Pausing", {"operational", "pausing"}),
    "paused": ("Paused", {"operational", "paused"}),
    "resuming": ("Resuming", {"operational", "resuming"}),
    "cancelling": ("Cancelling", {"operational", "cancelling"}),
}
FLAGS = ("operational", "printing", "cancelling", "pausing", "resuming", "finishing",
         "closedOrError", "error", "paused", "ready", "sdReady")


def c5xd_state(printer: "Printer") -> str:
    state = printer.status()["state"]
    if state == "idle" and printer.run is not None:
        return "starting"  # a job is taken but its G-code is still being read
    return state if state in _STATES else "offline"


def printer_state(printer: "Printer") -> dict:
    """``{"text", "flags", "error"}`` as in OctoPrint's ``/api/printer`` ``state``."""
    status = printer.status()
    state = c5xd_state(printer)
    text, on = _STATES[state]
    error = status.get("error") or None
    if state in ("halted", "unresponsive") and error:
        text = f"Error: {error}"
    elif state == "offline" and error:
        text = f"Offline after error: {error}"
    return {"text": text, "flags": {f: f in on for f in FLAGS}, "error": error}


def operational(printer: "Printer") -> bool:
    return _STATES[c5xd_state(printer)][1] >= {"operational"}


def heater_name(name: str) -> str | None:
    """The firmware's heater name (T0, B, C as the link reports them) as OctoPrint's key."""
    if name == "B":
        return "bed"
    if name == "C":
        return "chamber"
    if name[:1] == "T" and name[1:].isdigit():
        return f"tool{int(name[1:])}"
    return None


def temperatures(printer: "Printer") -> dict:
    """``{"tool0": {"actual", "target", "offset"}, "bed": ...}``: every heater of the machine
    config (tool N is OctoPrint's ``toolN``, as OctoPrint maps ``toolN`` to ``TN``; a heater not
    reported yet has None), then any other the firmware reports (a chamber)."""
    status = printer.status()
    out = {}
    for h in (status.get("heaters") or {}).values():
        key = "bed" if h.get("tool") is None else f"tool{h['tool']}"
        out[key] = {"actual": h.get("actual"), "target": h.get("target"), "offset": 0}
    for name, t in sorted((status.get("temperatures") or {}).items()):
        key = heater_name(name)
        if key is not None and key not in out:
            out[key] = {"actual": t.get("actual"), "target": t.get("target"), "offset": 0}
    return dict(sorted(out.items()))
