"""The check an uploaded G-code file passes before it becomes a job: text, every line a G, M or T
command (optionally after an N line number; for Klipper, an extended command such as
TURN_OFF_HEATERS too) or a comment or blank, no line longer than
``limits.max_gcode_line_kb``. The first bad line's number is in the error.

Files run to hundreds of MB. The check reads them in chunks and lets compiled regular
expressions find the first offending line of a chunk (no per-line Python loop), and the daemon
runs it in a worker process (``Slicer.run_check``): a thread would hold the GIL the event loop
and the print stream need while a regex scans megabytes.
"""
from __future__ import annotations

import re

from kinematics import gcode_words
from kinematics.gcode_words import CONTROL, LONE_CR, line_patterns

CHUNK = 4 * 1024 * 1024
_CONTROL = re.compile(CONTROL.encode())
_LONE_CR = re.compile(LONE_CR.encode())   # a chunk ends after a \n (or at the file's end)
# a line start not followed by: blanks, an optional N number, then a G, M or T command (T-1: no
# tool, as RepRapFirmware and our own end scripts write it), a comment (';', '('), the '%' tape
# marker, or the end of the line; where the machine's flavour is klipper, an extended command
# (TURN_OFF_HEATERS, SET_VELOCITY_LIMIT VELOCITY=...) too. The tokenizer's grammar, as patterns.
_BAD_LINE, _COMMAND = line_patterns(extended=False)
_BAD_LINE_KLIPPER, _ = line_patterns(extended=True)


class GcodeError(ValueError):
    """A message naming the file and the line, for the client."""


def _line_error(name: str, line: int, text: bytes, why: str) -> GcodeError:
    shown = text[:60].split(b"\n", 1)[0].decode("utf-8", "replace")
    return GcodeError(f"G-code {name!r} line {line}: {why} (it reads {shown!r})")


def check_gcode(path: str, name: str, max_line: int, extended: bool = False) -> int:
    """Raise GcodeError naming the first bad line; return the number of lines. ``extended``:
    Klipper's extended commands count as commands too."""
    bad_line = _BAD_LINE_KLIPPER if extended else _BAD_LINE
    limit = (f"more than the {max_line // 1024} kB a line may have (limits.max_gcode_line_kb)")
    lines, carry, has_command = 0, b"", False
    with open(path, "rb") as fh:
        while True:
            chunk = fh.read(CHUNK)
            data = carry + chunk
            if not data:
                break
            if lines == 0 and b"\x00" in data[:4096]:
                raise GcodeError(f"G-code {name!r} is a binary file, not text G-code")
            cut = len(data) if not chunk else data.rfind(b"\n") + 1   # whole lines only
            block, carry = data[:cut], data[cut:]
            if len(carry) > max_line:
                raise _line_error(name, lines + block.count(b"\n") + 1, carry, f"a line {limit}")
            found = [(m.start(), why) for m, why in (
                (_CONTROL.search(block), "a control character: this is not text G-code"),
                (_LONE_CR.search(block), "a carriage return inside the line: Marlin and "
                 "RepRapFirmware end a line there, so the rest would reach the firmware "
                 "unchecked"),
                (bad_line.search(block), "not a G, M or T command, nor a comment")) if m]
            lengths = list(map(len, block.split(b"\n")))
            if max(lengths) > max_line:
                k = next(i for i, n in enumerate(lengths) if n > max_line)
                found.append((sum(lengths[:k]) + k, f"{lengths[k]} bytes long, {limit}"))
            if found:
                at, why = min(found)
                start = block.rfind(b"\n", 0, at) + 1
                raise _line_error(name, lines + block.count(b"\n", 0, at) + 1, block[start:], why)
            has_command = has_command or _COMMAND.search(block) is not None
            lines += block.count(b"\n") + (0 if block.endswith(b"\n") or not block else 1)
            if not chunk:
                break
    if not has_command:
        with open(path, "rb") as fh:
            empty = not fh.read(1 << 16).strip()
        raise GcodeError(f"G-code {name!r} is empty" if empty else
                         f"G-code {name!r} has no G, M or T command (only comments)")
    return lines


# a heater's target: M104/M109 (a tool), M140/M190 (the bed), after blanks and a line number
_HEATING = re.compile(rb"^[ \t]*(?:[Nn][0-9]+[ \t]*)?[Mm][ \t]*0*(?:104|109|140|190)(?![0-9.])[^\n]*",
                      re.M)


def heater_error(path: str, name: str, tools: dict[int, float], bed: float) -> str | None:
    """The first line setting a heater above its limit (the machine config's
    ``tools[].max_temperature``, ``platter.max_temperature``), or None. An ``M104`` without
    ``T`` heats the tool in use, which only the firmware knows for sure: the highest tool
    limit is the one it must stay under."""
    lines = 0
    with open(path, "rb") as fh:
        carry = b""
        while True:
            chunk = fh.read(CHUNK)
            data = carry + chunk
            cut = len(data) if not chunk else data.rfind(b"\n") + 1
            block, carry = data[:cut], data[cut:]
            for m in _HEATING.finditer(block):
                head, words = gcode_words.read(m.group(0).decode("utf-8", "replace"))
                if head in ("M140", "M190"):
                    limit, heater = bed, "the bed"
                elif "T" in words:
                    limit, heater = tools.get(int(words["T"]), max(tools.values(), default=bed)), \
                        f"tool T{int(words['T'])}"
                else:
                    limit, heater = max(tools.values(), default=bed), "the tool"
                target = max(words.get("S", 0.0), words.get("R", 0.0))
                if target > limit:
                    line = lines + block.count(b"\n", 0, m.start()) + 1
                    return (f"G-code {name!r} line {line}: sets {heater} to {target:g} °C, over "
                            f"its limit of {limit:g} °C in the machine config (it reads "
                            f"{m.group(0)[:60].decode('utf-8', 'replace')!r})")
            lines += block.count(b"\n")
            if not chunk:
                return None
