"""G-code text, once: comments, command words, words, the commands of a file, and the modal
state a line leaves the firmware in. Used by the upload check, the printer (the commands it
streams and counts), the console and the link (framing, pause and resume); the machine's axis
letters come from :mod:`c5xd.machine`. The simulator keeps a tokeniser of its own
(:mod:`c5xd.sim.firmware`): a test double that shared the host's parser could not catch the
host's parsing bugs.

Modal state: what the firmware's state is after the lines sent so far — positions, modes, feed,
tool, heater targets. Updated with every line as it is first sent; at a pause (all sent lines
executed) it is the state to come back to. Positions are computed with the same float arithmetic
the firmware uses on the same decimal text, so a pose restored from here is the pose the file
left, bit for bit — an ``M114`` report (rounded to 2-3 decimals) could not promise that. An axis
whose position is unknown (never set, or just homed) is ``None``; the pause routine asks the
firmware for it.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

def clean_line(raw: str) -> str:
    """A G-code line without its comment and surrounding blanks ('' for nothing to send).

    ``;`` starts a comment; so does ``(`` in the RepRap dialects we talk to. A ``*`` or ``N`` that
    the file itself carries would clash with our own framing, so an existing checksum is dropped.
    """
    line = raw.split(";", 1)[0]
    if "(" in line:
        line = re.sub(r"\([^)]*\)?", "", line)
    line = line.split("*", 1)[0].strip()
    if line[:1] in ("N", "n") and len(line) > 1 and line[1].isdigit():
        line = line.split(None, 1)[1] if " " in line else ""
    return line


def command_word(line: str) -> str:
    """The command word, upper-cased: 'G1', 'M109', 'T0', 'G38.2' ('' for none)."""
    word = line.split(None, 1)[0] if line else ""
    return word.upper()


def commands(text: str) -> tuple[list[str], list[int]]:
    """The commands of a G-code text (comments, blank lines, old line numbers and checksums
    dropped) and each one's line number in the text."""
    out, numbers = [], []
    for number, raw in enumerate(text.splitlines(), 1):
        line = clean_line(raw)
        if line:
            out.append(line)
            numbers.append(number)
    return out, numbers


def is_command(line: str) -> bool:
    """A G, M or T command with its number (``G1``, ``M104``, ``T0``), after cleaning."""
    word = command_word(clean_line(line))
    return word[:1] in ("G", "M", "T") and word[1:2].isdigit()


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
