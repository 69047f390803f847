"""G-code on the printer side: the commands of a file, and the modal state a line leaves the
firmware in. Lines are read by the one tokenizer (:mod:`kinematics.gcode_words`, its grammar in
``kinematics/README.md``), whose functions are named here as the printer, the console and the
link (framing, pause and resume) call them; the machine's axis letters come from
:mod:`c5xd.machine`. The simulator keeps a scanner of its own (:mod:`c5xd.sim.firmware`): a test
double that shared the host's parser could not catch the host's parsing bugs.

Modal state: what the firmware's state is after the lines sent so far — positions, modes, feed,
tool, heater targets. Updated with every line as it is first sent; at a pause (all sent lines
executed) it is the state to come back to. Positions are computed with the same float arithmetic
the firmware uses on the same decimal text, so a pose restored from here is the pose the file
left, bit for bit — an ``M114`` report (rounded to 2-3 decimals) could not promise that. An axis
whose position is unknown (never set, or just homed) is ``None``; the pause routine asks the
firmware for it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from kinematics import gcode_words

# the one grammar (kinematics/gcode_words.py), under the names the printer side calls it by
clean_line = gcode_words.clean          # no comment, line number or checksum: what is sent
command_word = gcode_words.command      # 'G1', 'M109', 'T0', 'G38.2', 'SET_PIN' ('' for none)
words = gcode_words.words               # {'X': 10.0, ...}: the letter words after the command
is_command = gcode_words.is_command     # a G, M or T command with its number


def commands(text: str) -> tuple[list[str], list[int]]:
    """The commands of a G-code text (comments, blank lines, old line numbers and checksums
    dropped) and each one's line number in the text. ValueError names a line with a lone
    carriage return or a control character in it."""
    out, numbers = [], []
    for number, raw in gcode_words.lines(text):
        line = clean_line(raw)
        if line:
            out.append(line)
            numbers.append(number)
    return out, numbers


AXES = "XYZABE"     # the reference machine's; a machine's own letters come from c5xd.machine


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
        head, w = gcode_words.parse(command)
        if head in ("G0", "G1", "G2", "G3"):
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
            for axis in self.position:
                if axis in w:
                    self.position[axis] = w[axis]
        elif head == "G28":
            # "G28 X" homes X alone (a bare letter names it); "G28 O" (Marlin: if not homed) all
            named = set(gcode_words.letters(command)) & set(self.axes)
            for axis in self.axes[:3]:      # the linear axes (Klipper's G28 leaves extra axes alone)
                if not named or axis in named:
                    self.position[axis] = None
        elif head[:1] == "T" and head[1:].isdigit():
            self.tool = int(head[1:])
        elif head in ("M104", "M109"):
            self.targets[f"T{int(w.get('T', self.tool))}"] = w.get("S", w.get("R", 0.0))
        elif head == "M568" or (head == "G10" and "S" in w):
            if "S" in w:            # RRF: M568 P<tool> S<active>; G10 P<tool> S<active> R<standby>
                self.targets[f"T{int(w.get('P', self.tool))}"] = w["S"]
        elif head in ("M140", "M190"):
            self.targets["B"] = w.get("S", w.get("R", 0.0))

    def fill_unknown(self, reported: dict) -> None:
        """Take the firmware's word (an M114 report) for axes we cannot know."""
        for axis in self.position:
            if self.position[axis] is None and axis in reported:
                self.position[axis] = reported[axis]
