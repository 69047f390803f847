"""Klipper's names for c5xd's parts, for every module that speaks of them (objects, commands,
configfile, stores)."""
from __future__ import annotations


def heater_object(tool: int | None) -> str:
    """Klipper's name for a heater: extruder, extruder1 ... for tools, heater_bed."""
    if tool is None:
        return "heater_bed"
    return "extruder" if tool == 0 else f"extruder{tool}"
