"""What a G-code file says about itself: the slicer's time and filament estimates.

OctoPrint reports these as a file's ``gcodeAnalysis`` and the job's ``estimatedPrintTime``.
Rather than simulate the file, the slicers' own figures are read from its comments: Cura puts
``;TIME:`` and ``;Filament used:`` in the header, PrusaSlicer (and c5xd's own G-code) writes
``; estimated printing time (normal mode) = 1h 2m 3s`` and ``; filament used [mm] = ...``,
PrusaSlicer at the end of the file. So the first and last 64 kB are read, once per job.
"""
from __future__ import annotations

import math
import re
from pathlib import Path

_SPAN = 64 * 1024
_CURA_TIME = re.compile(r"^;TIME:\s*(\d+(?:\.\d+)?)", re.M)
_PRUSA_TIME = re.compile(r"^;\s*estimated printing time(?: \(normal mode\))?\s*=\s*(.+)$", re.M)
_PRUSA_MM = re.compile(r"^;\s*filament used \[mm\]\s*=\s*(.+)$", re.M)
_CURA_M = re.compile(r"^;Filament used:\s*(.+)$", re.M)
_UNITS = {"d": 86400, "h": 3600, "m": 60, "s": 1}


def _duration(text: str) -> float | None:
    parts = re.findall(r"(\d+(?:\.\d+)?)\s*([dhms])", text)
    return sum(float(v) * _UNITS[u] for v, u in parts) if parts else None


def _numbers(text: str) -> list[float]:
    return [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", text)]


def analyse(path: Path, filament_diameter: float = 1.75) -> dict:
    """OctoPrint's ``gcodeAnalysis`` shape: ``estimatedPrintTime`` (s) and ``filament`` per
    tool (length mm, volume cm³), each only when the file states it."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(_SPAN)
        if size > 2 * _SPAN:
            fh.seek(size - _SPAN)
        tail = fh.read(_SPAN) if size > _SPAN else b""
    text = (head + b"\n" + tail).decode("utf-8", "replace")
    out: dict = {}
    m = _CURA_TIME.search(text)
    seconds = float(m.group(1)) if m else None
    if seconds is None and (m := _PRUSA_TIME.search(text)):
        seconds = _duration(m.group(1))
    # ';TIME:' and 400 nines is a float of infinity: no estimate rather than one JSON cannot say
    if seconds is not None and math.isfinite(seconds):
        out["estimatedPrintTime"] = seconds
    lengths = []
    if m := _PRUSA_MM.search(text):
        lengths = _numbers(m.group(1))
    elif m := _CURA_M.search(text):
        lengths = [v * 1000.0 for v in _numbers(m.group(1))]
    if lengths and all(map(math.isfinite, lengths)):
        area_cm2 = math.pi * (filament_diameter / 20.0) ** 2  # mm -> cm radius
        out["filament"] = {f"tool{i}": {"length": length,
                                        "volume": round(length / 10.0 * area_cm2, 3)}
                           for i, length in enumerate(lengths)}
    return out
