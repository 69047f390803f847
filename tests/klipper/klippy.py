"""Mainline Klipper's host (klippy) run on our G-code, and what its MCU was told, decoded.

klippy comes from ``../shared/klipper`` (an unmodified extract; KLIPPER_DIR overrides), copied to
a temporary folder because it compiles its C helper next to itself: once for the whole run, for
every worker (``build_once``). The MCU is Klipper's linux-process target (its data dictionary
``out/klipper.dict``): in batch mode (``-i``) G-code goes in and the MCU's command stream comes
out (``-o``), which ``klippy/parsedump.py`` decodes into every stepper's step counts and
directions.
"""
from __future__ import annotations

import configparser
import json
import os
import re
import shutil
import socket
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from tests.waiting import wait_until

REPO = Path(__file__).resolve().parents[2]
SOURCE = Path(os.environ.get("KLIPPER_DIR", REPO.parent / "shared" / "klipper"))
PRINTER_CFG = REPO / "config" / "klipper" / "printer.cfg"
# which config section drives which G-code axis (the shipped printer.cfg's names)
SECTIONS = {"X": "stepper_x", "Y": "stepper_y", "Z": "stepper_z", "E": "extruder",
            "B": "manual_stepper b", "C": "manual_stepper c"}


@dataclass
class Batch:
    returncode: int
    log: str
    serial: Path

    @property
    def unknown(self) -> list[str]:
        return re.findall(r'Unknown command:"([^"]*)"', self.log)


class Klippy:
    """A private copy of Klipper, its C helper built once."""

    def __init__(self, root: Path):
        self.root = root
        self.dict = root / "out" / "klipper.dict"

    @classmethod
    def copy_to(cls, folder: Path) -> "Klippy":
        """A copy of its own (benchmarks/bench_motion.py; the tests' is ``build_once``'s)."""
        shutil.copytree(SOURCE, folder / "klipper")
        return cls(folder / "klipper")

    def batch(self, gcode: Path, cfg: Path = PRINTER_CFG, timeout: float = 300,
              serial: Path | None = None) -> Batch:
        """klippy run on ``gcode``; the MCU's stream to ``serial`` (by default beside it)."""
        serial = serial or gcode.with_suffix(".serial")
        proc = subprocess.run([sys.executable, str(self.root / "klippy" / "klippy.py"), str(cfg),
                               "-i", str(gcode), "-o", str(serial), "-d", str(self.dict)],
                              capture_output=True, text=True, timeout=timeout)
        return Batch(proc.returncode, proc.stdout + proc.stderr, serial)

    def live(self, pty: Path, serial: Path, log: Path, sock: Path,
             cfg: Path = PRINTER_CFG) -> subprocess.Popen:
        """klippy reading G-code from the pseudo-terminal ``pty`` (-I), the MCU to a file, its
        API socket at ``sock`` (-a)."""
        return subprocess.Popen([sys.executable, str(self.root / "klippy" / "klippy.py"), str(cfg),
                                 "-I", str(pty), "-o", str(serial), "-d", str(self.dict),
                                 "-l", str(log), "-a", str(sock)], stdout=subprocess.DEVNULL,
                                stderr=subprocess.STDOUT, start_new_session=True)

    def decode(self, serial: Path) -> str:
        proc = subprocess.run([sys.executable, str(self.root / "klippy" / "parsedump.py"),
                               str(self.dict), str(serial)], capture_output=True, text=True,
                              check=True, timeout=120)
        return proc.stdout


def build_once(tmp_path_factory) -> Path:
    """A copy of the Klipper extract with its C helper compiled, made once for the whole run
    and used by every worker's klippy and Moonraker stack: gcc's LTO build of ``c_helper.so``
    is 5 s of CPU, and was a minute and more of each fixture's time on a loaded machine, once
    per fixture (three) and per worker. Nothing writes into it afterwards but Python's caches."""
    from tests.once import once

    def build(folder: Path) -> None:
        shutil.copytree(SOURCE, folder, dirs_exist_ok=True)
        # what klippy itself does on its first start (klippy/chelper/__init__.py)
        proc = subprocess.run([sys.executable, "-c", "import chelper; chelper.get_ffi()"],
                              cwd=folder / "klippy", capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return once(tmp_path_factory, "klipper-built", build)


def step_sizes(cfg: Path = PRINTER_CFG) -> dict[str, float]:
    """Each axis's distance (mm or degrees) per microstep, from the config Klipper ran."""
    parser = configparser.ConfigParser(inline_comment_prefixes=("#", ";"))
    parser.read(cfg)
    out = {}
    for axis, section in SECTIONS.items():
        s = parser[section]
        steps = int(s.get("full_steps_per_rotation", "200")) * int(s["microsteps"])
        out[axis] = float(s["rotation_distance"]) / steps
    return out


def step_pins(cfg: Path = PRINTER_CFG) -> dict[str, str]:
    parser = configparser.ConfigParser(inline_comment_prefixes=("#", ";"))
    parser.read(cfg)
    return {axis: parser[section]["step_pin"] for axis, section in SECTIONS.items()}


@dataclass
class Travel:
    final: float
    low: float
    high: float


def stepper_travel(dump: str, cfg: Path = PRINTER_CFG) -> dict[str, Travel]:
    """Every stepper's final, lowest and highest position in steps, from the decoded MCU
    stream (``config_stepper`` names the pin, ``set_next_step_dir`` the sense of the next
    ``queue_step`` counts)."""
    oid_axis = {}
    by_pin = {pin: axis for axis, pin in step_pins(cfg).items()}
    for oid, pin in re.findall(r"config_stepper oid=(\d+) step_pin=\S*?/?(gpio\d+)", dump):
        oid_axis[oid] = by_pin[pin]
    pos = {a: 0 for a in oid_axis.values()}
    low, high = dict(pos), dict(pos)
    sense = {oid: 1 for oid in oid_axis}
    for m in re.finditer(r"^(set_next_step_dir|queue_step) oid=(\d+) (?:dir=(\d)|interval=\S+ count=(\d+))",
                         dump, re.M):
        kind, oid = m.group(1), m.group(2)
        if oid not in oid_axis:
            continue
        if kind == "set_next_step_dir":
            sense[oid] = 1 if m.group(3) == "1" else -1
        else:
            axis = oid_axis[oid]
            pos[axis] += sense[oid] * int(m.group(4))
            low[axis] = min(low[axis], pos[axis])
            high[axis] = max(high[axis], pos[axis])
    return {a: Travel(pos[a], low[a], high[a]) for a in pos}


_WORD = re.compile(r"([A-Z])([-+]?[0-9.]+)")


def gcode_travel(text: str, axes: str = "XYZBCE") -> dict[str, Travel]:
    """Each axis's last, lowest and highest position as the file commands it (G90 positions,
    M83 relative extrusion, G28 homing X/Y/Z to 0; every axis starts at 0)."""
    pos = {a: 0.0 for a in axes}
    low, high = dict(pos), dict(pos)
    for raw in text.splitlines():
        line = raw.split(";", 1)[0].strip().upper()
        if not line.startswith(("G0 ", "G1 ")):
            continue
        for letter, value in _WORD.findall(line[3:]):
            if letter in pos:
                pos[letter] = pos[letter] + float(value) if letter == "E" else float(value)
                low[letter] = min(low[letter], pos[letter])
                high[letter] = max(high[letter], pos[letter])
    return {a: Travel(pos[a], low[a], high[a]) for a in axes}


def documented_commands(doc: Path) -> set[str]:
    """Every command Klipper's docs/G-Codes.md names: the G/M codes its lists give ("- Move (G0
    or G1): ...", "- Set build percentage: `M73 P<percent>`"; not the paragraph naming codes one
    could write a macro for), the extended commands of its #### headings, and those its text
    names in backquotes (`SET_DISPLAY_TEXT MSG=<message>`)."""
    text = doc.read_text()
    items = "\n".join(line for line in text.splitlines() if line.lstrip().startswith("- "))
    names = set(re.findall(r"\b([GM]\d+)\b", items))
    names |= set(re.findall(r"^####\s+`?([A-Z][A-Z0-9_]+)`?", text, re.M))
    names |= set(re.findall(r"`([A-Z][A-Z0-9]*_[A-Z0-9_]+)\b", text))
    return names


def position_errors(moved: dict[str, Travel], homing: dict[str, Travel], gcode: str,
                    cfg: Path = PRINTER_CFG) -> list[str]:
    """Where the steppers did not go where the file sends them, one line per axis: the final
    position more than a step off the file's last, and for B and C (which no G28 moves) also
    the lowest and highest. ``homing``: the steps a bare G28 makes (batch mode runs homing
    moves their full length), taken off X/Y/Z."""
    size, want, errors = step_sizes(cfg), gcode_travel(gcode), []
    for axis in "XYZEBC":
        home = homing[axis].final if axis in homing else 0
        got = {"final": (moved[axis].final - home) * size[axis]}
        if axis in "BC":
            got.update(lowest=moved[axis].low * size[axis], highest=moved[axis].high * size[axis])
        for what, value in got.items():
            target = {"final": want[axis].final, "lowest": want[axis].low,
                      "highest": want[axis].high}[what]
            if abs(value - target) > size[axis] * (1 + 1e-9):
                errors.append(f"{axis} {what}: stepper at {value:.4f}, the G-code {target:.4f} "
                              f"(a step is {size[axis]:.4g})")
    return errors


# klippy's own clock: its toolhead's print_time once every move before is done. The macro's
# template is rendered before its lines run, so the M400 that flushes the look-ahead queue is
# the file's line before the mark (planned_after_homing writes it), not the macro's own.
MEASURE_CFG = """[include {printer_cfg}]

[gcode_macro PLANNED_TIME]
gcode:
  M400
  {{action_respond_info("PLANNED_TIME %.6f" % printer.toolhead.print_time)}}
"""


def planned_after_homing(klippy: Klippy, gcode: Path, work: Path, cfg: Path = PRINTER_CFG) -> float:
    """The seconds klippy planned for a file after its G28 (homing, which batch mode runs at
    its full length, left out): its clock read right after G28 and at the end of the file."""
    measure = work / "measure.cfg"
    if not measure.exists():
        measure.write_text(MEASURE_CFG.format(printer_cfg=cfg))
    marked = work / gcode.name
    lines = gcode.read_text().splitlines()
    home = lines.index("G28")
    marked.write_text("\n".join(lines[:home + 1] + ["M400", "PLANNED_TIME"] + lines[home + 1:] +
                                ["M400", "PLANNED_TIME"]) + "\n")
    run = klippy.batch(marked, measure, timeout=1800)
    times = [float(t) for t in re.findall(r"PLANNED_TIME ([0-9.]+)", run.log)]
    if run.returncode != 0 or len(times) != 2:
        raise AssertionError(f"klippy on {gcode.name}: exit {run.returncode}, marks {times}\n"
                             f"{run.log[-2000:]}")
    return times[1] - times[0]


def until(poll, what: str, timeout: float = 60.0):
    """``wait_until`` with a minute by default: klippy's start and a print's steps are slower
    than the daemon's own answers."""
    return wait_until(poll, what, timeout)


def api(socket_path: Path, method: str, params: dict | None = None) -> dict:
    """One request to klippy's API socket (-a; what Moonraker talks to): its result."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(10)
        s.connect(str(socket_path))
        s.sendall(json.dumps({"id": 1, "method": method, "params": params or {}}).encode() + b"\x03")
        data = b""
        while not data.endswith(b"\x03"):
            chunk = s.recv(65536)
            if not chunk:
                break
            data += chunk
    reply = json.loads(data.rstrip(b"\x03"))
    if "error" in reply:
        raise AssertionError(f"klippy {method}: {reply['error']}")
    return reply["result"]
