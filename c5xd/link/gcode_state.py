"""What the firmware's modal state is after the lines sent so far: positions, modes, feed, tool,
heater targets. Updated with every line as it is first sent; at a pause (all sent lines executed)
it is the state to come back to.

Positions are computed with the same float arithmetic the firmware uses on the same decimal text,
so a pose restored from here is the pose the file left, bit for bit — an ``M114`` report (rounded
to 2-3 decimals) could not promise that. An axis whose position is unknown (never set, or just
homed) is ``None``; the pause routine asks the firmware for it.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

AXES = "XYZABE"     # the reference machine's; a machine's own letters come from c5xd.machine
_WORD = re.compile(r"([A-Z])\s*(-?\d*\.?\d+(?:[eE][-+]?\d+)?)")


def words(command: str) -> dict[str, float]:
    parts = command.split(None, 1)
    return {k: float(v) for k, v in _WORD.findall(parts[1].upper())} if len(parts) > 1 else {}


@dataclass
class ModalState:
    position: dict = field(default_factory=lambda: dict.fromkeys(AXES))  # every axis and E
    relative_axes: bool = False      # G91
    relative_e: bool = False         # M83
    feed: float | None = None        # mm/min, last F
    tool: int = 0
    targets: dict = field(default_factory=dict)   # heater -> target temperature, "T0", "B", ...

    @classmethod
    def for_axes(cls, letters: str) -> "ModalState":
        """A state over the machine's axis letters (linear first, then rotary) and E."""
        return cls(position=dict.fromkeys(letters.upper() + "E"))

    @property
    def axes(self) -> str:
        return "".join(self.position)

    def copy(self) -> "ModalState":
        return ModalState(dict(self.position), self.relative_axes, self.relative_e, self.feed,
                          self.tool, dict(self.targets))

    def update(self, command: str) -> None:
        head = command.split(None, 1)[0].upper() if command else ""
        if head in ("G0", "G1", "G2", "G3"):
            w = words(command)
            if "F" in w:
                self.feed = w["F"]
            for axis in self.position:
                if axis in w:
                    relative = self.relative_axes or (axis == "E" and self.relative_e)
                    old = self.position[axis]
                    self.position[axis] = (None if old is None else old + w[axis]) if relative else w[axis]
        elif head == "G90":
            self.relative_axes = False
        elif head == "G91":
            self.relative_axes = True
        elif head == "M82":
            self.relative_e = False
        elif head == "M83":
            self.relative_e = True
        elif head == "G92":
            w = words(command)
            for axis in self.position:
                if axis in w:
                    self.position[axis] = w[axis]
        elif head == "G28":
            w = words(command)      # the linear axes (Klipper's G28 leaves extra axes alone)
            for axis in self.axes[:3]:
                if not w or axis in w:
                    self.position[axis] = None
        elif head[:1] == "T" and head[1:].isdigit():
            self.tool = int(head[1:])
        elif head in ("M104", "M109"):
            w = words(command)
            self.targets[f"T{int(w.get('T', self.tool))}"] = w.get("S", w.get("R", 0.0))
        elif head == "M568" or (head == "G10" and "S" in command.upper()):
            w = words(command)      # RRF: M568 P<tool> S<active>; G10 P<tool> S<active> R<standby>
            if "S" in w:
                self.targets[f"T{int(w.get('P', self.tool))}"] = w["S"]
        elif head in ("M140", "M190"):
            self.targets["B"] = words(command).get("S", words(command).get("R", 0.0))

    def fill_unknown(self, reported: dict) -> None:
        """Take the firmware's word (an M114 report) for axes we cannot know."""
        for axis in self.position:
            if self.position[axis] is None and axis in reported:
                self.position[axis] = reported[axis]
