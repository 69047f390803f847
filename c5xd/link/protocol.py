"""The host side of the RepRap serial line protocol, with no I/O: pure functions and small records.

Outgoing: ``N<n> <command>*<checksum>`` framing (:func:`frame`) and a bounded resend history
(:class:`History`); comments and command words are :mod:`kinematics.gcode_words`'s.

Incoming: :func:`parse_response` turns one line the firmware sent into a :class:`Response` whose
``kind`` says what it means for flow control:

============  ==================================================================================
``ok``        one command answered; ``fields`` may hold Marlin ADVANCED_OK ``N``/``P``/``B``
              (or Repetier's ``ok <line>`` as ``N``)
``resend``    ``Resend: N`` / ``rs N`` — the firmware accepted everything before ``line``
``busy``      ``busy: processing`` (Marlin host keepalive): alive, still working
``wait``      Marlin's idle marker: its queue is empty
``error``     ``Error:...``; ``recoverable`` is True for line-number and checksum errors
              (a resend follows), False for everything else (the job must stop)
``start``     the firmware (re)booted: line numbers reset, any job is lost
``action``    ``// action:NAME args`` host action requests (pause, resume, cancel, ...)
``info``      anything else (echo:, temperature auto-reports, M114 output, probe results)
============  ==================================================================================

Temperature (``T:210.0 /210.0 B:60.1 /60.0``), position (``X:1.0 Y:2.0 ... Count ...``) and probe
(``Bed X: Y: Z:`` / ``Stopped at height``) reports are parsed wherever they appear, including in
an ``ok`` line (``ok T:20.0 /0.0``).
"""
from __future__ import annotations

import re
from collections import OrderedDict
from dataclasses import dataclass, field

from kinematics import gcode_words
from kinematics.gcode_words import clean as clean_line, command as command_word  # noqa: F401

#: Commands that may legitimately keep the firmware silent (or only ``busy:``) for a long time:
#: the streamer suspends its response timeout while one is outstanding.
LONG_COMMANDS = frozenset({"G28", "G29", "G30", "G32", "G38.2", "G38.3", "G38.4", "G38.5", "G4",
                           "M109", "M190", "M191", "M116", "M400", "M303", "M600", "M48"})

#: Commands the host handles itself: they pause the job instead of being sent (a firmware
#: would otherwise block on an LCD click).
PAUSE_COMMANDS = frozenset({"M0", "M1", "M25", "M226", "M601"})

_RECOVERABLE = re.compile(r"checksum|line ?number|expected line|no line number|last line|"
                          r"format error|wrong line", re.I)
_RESEND = re.compile(r"^(?:resend|rs)[:\s]\s*N?:?\s*(\d+)", re.I)
_TEMP = re.compile(r"(?<![A-Za-z@])(T\d*|B|C):\s*(-?\d+(?:\.\d+)?)"
                   r"(?:\s*/\s*(-?\d+(?:\.\d+)?))?")
_HAS_TEMP = re.compile(r"(?<![A-Za-z@])T\d*:\s*-?\d")
# an axis word of a position report: any letter (a machine names its own), E0/E1 for extruders;
# written with or without spaces between the words (Marlin 1.x: "X:0.00Y:0.00Z:0.00")
_AXIS = re.compile(r"(?<![A-Za-z])([A-Z]\d?):\s*(-?\d+(?:\.\d+)?)")
_PROBE_MARLIN = re.compile(r"Bed\s+X:\s*(-?[\d.]+)\s+Y:\s*(-?[\d.]+)\s+Z:\s*(-?[\d.]+)", re.I)
_PROBE_RRF = re.compile(r"stopped at height\s+(-?[\d.]+)", re.I)
_OK_FIELD = re.compile(r"\b([NPB])(\d+)\b")
# Marlin ADVANCED_OK as Marlin writes it, the answer to nearly every line of a job: matched whole
# on the port's bytes, it needs none of parse_response's tests (see parse_advanced_ok)
_ADVANCED_OK = re.compile(rb"ok N(\d+) P(\d+) B(\d+)\r?")
# a chunk of nothing but whole plain or ADVANCED_OK oks: each frees one slot of the window
ONLY_OKS = re.compile(rb"(?:ok(?: N\d+ P\d+ B\d+)?\r?\n)+")


def checksum(text: str) -> int:
    """XOR of the bytes of ``text`` — the RepRap line checksum."""
    c = 0
    for b in text.encode("ascii", "replace"):
        c ^= b
    return c


def frame(number: int, command: str) -> str:
    """``N<number> <command>*<checksum>`` (without the newline). Never a line break inside:
    the firmware would take the rest as a line of its own and the checksum as the wrong one's."""
    if "\r" in command or "\n" in command:
        raise ValueError(f"{command[:60]!r} holds a line break: it is not one line")
    body = f"N{number} {command}"
    return f"{body}*{checksum(body)}"


class History:
    """The last ``size`` framed lines by number, for answering resend requests."""

    def __init__(self, size: int = 512):
        if size < 8:
            raise ValueError(f"resend history size must be at least 8, got {size}")
        self.size = size
        self._lines: OrderedDict[int, str] = OrderedDict()

    def add(self, number: int, framed: str) -> None:
        self._lines[number] = framed
        if len(self._lines) > self.size:      # one in, one out: never more than one over
            self._lines.popitem(last=False)

    def get(self, number: int) -> str | None:
        return self._lines.get(number)

    def clear(self) -> None:
        self._lines.clear()


@dataclass
class Response:
    kind: str
    text: str
    line: int | None = None          # resend target
    recoverable: bool = True         # for errors
    fields: dict = field(default_factory=dict)   # ADVANCED_OK N/P/B
    temperatures: dict | None = None  # {"T0": (actual, target|None), "B": ...}
    position: dict | None = None      # {"X": .., "Y": .., ...}
    probe_z: float | None = None
    action: str | None = None         # for ``// action:``


def parse_temperatures(text: str) -> dict | None:
    found = {}
    for name, actual, target in _TEMP.findall(text):
        found[name] = (float(actual), float(target) if target else None)
    if not found:
        return None
    if "T" in found and "T0" not in found:
        found["T0"] = found["T"]
    found.pop("T", None)
    return found


_SETS_TEMP = frozenset({"M104", "M109", "M140", "M190", "M141", "M191"})
_HEATER_OF = {"M140": "B", "M190": "B", "M141": "C", "M191": "C"}


def targets_set_by(line: str, known) -> dict:
    """The heater targets an acknowledged command has set, by the firmware's names ({"T1": 0.0}):
    M104/M109 (T<n>, or the one extruder when only one is ``known``), M140/M190 the bed, M141/M191
    the chamber; S or (M109/M190's wait-to-cool) R. Known at once, where an M105 poll would
    say it up to two seconds later: a cancel's heaters off shows as off when the cancel is done."""
    head, words = gcode_words.read(line)
    if head not in _SETS_TEMP:
        return {}
    target = words.get("S", words.get("R"))
    if target is None:
        return {}
    name = _HEATER_OF.get(head)
    if name is None:
        if "T" in words:
            name = f"T{int(words['T'])}"
        else:
            tools = [k for k in known if k[:1] == "T"]
            if len(tools) != 1:
                return {}   # which extruder is active the link does not know: the poll says
            name = tools[0]
    return {name: target}


def parse_position(text: str) -> dict | None:
    head = re.split(r"\bCount\b", text, maxsplit=1)[0]
    found = {k: float(v) for k, v in _AXIS.findall(head)}
    if not {"X", "Y", "Z"} <= found.keys():
        return None
    if "E0" in found and "E" not in found:
        found["E"] = found["E0"]
    return found


def parse_probe(text: str) -> float | None:
    m = _PROBE_MARLIN.search(text) or _PROBE_RRF.search(text)
    return float(m.groups()[-1]) if m else None


def parse_advanced_ok(raw: bytes) -> Response | None:
    """``ok N<n> P<p> B<b>`` exactly (what ``parse_response`` would make of it), else None."""
    m = _ADVANCED_OK.fullmatch(raw)
    if m is None:
        return None
    return Response("ok", raw.decode("ascii").rstrip(),
                    fields={"N": int(m[1]), "P": int(m[2]), "B": int(m[3])})


def parse_response(raw: str) -> Response:
    text = raw.strip()
    low = text.lower()
    if low.startswith("ok"):
        rest = text[2:].strip()
        if rest.isdigit():       # Repetier: ``ok 123`` names the line it acknowledges
            fields = {"N": int(rest)}
        else:
            fields = {k: int(v) for k, v in _OK_FIELD.findall(rest)} if rest[:1] in "NPB" else {}
        # some firmware answers M105 and M114 on the ok line itself (``ok T0:.. T1:..``,
        # ``ok X:.. Y:..``, ``ok C: X:..``)
        return Response("ok", text, fields=fields,
                        temperatures=parse_temperatures(rest) if _HAS_TEMP.search(rest) else None,
                        position=parse_position(rest) if "X:" in rest else None)
    m = _RESEND.match(text)
    if m:
        return Response("resend", text, line=int(m.group(1)))
    if low.startswith(("error", "!!")):
        message = text.split(":", 1)[1].strip() if ":" in text else text
        return Response("error", text, recoverable=bool(_RECOVERABLE.search(message)))
    if "busy:" in low:
        return Response("busy", text)
    if low == "wait":
        return Response("wait", text)
    if low == "start" or low.startswith("reprapfirmware for"):
        return Response("start", text)
    if low.startswith("//") and "action:" in low:
        action = text.split("action:", 1)[1].strip()
        return Response("action", text, action=action)
    r = Response("info", text)
    if _HAS_TEMP.search(text):
        r.temperatures = parse_temperatures(text)
    if "X:" in text:
        r.position = parse_position(text)
    r.probe_z = parse_probe(text)
    return r
