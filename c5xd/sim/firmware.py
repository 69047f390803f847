"""The simulated firmware's interpreter: line checking, commands, motion time, heaters, probing.

It knows nothing of bytes or ptys: :mod:`c5xd.sim.server` hands it whole lines and gives it a
``say(text)`` callable. Line checking follows Marlin's ``gcode_line_error`` rules (the number is
checked before the checksum, every rejected line is answered with an error, a resend request for
``last + 1`` and an ``ok``), which is what makes the host's line numbers an exactly-once guarantee:
a line is executed only when its number is ``last + 1`` and its checksum matches.

Time: a move lasts what the machine's firmware planner gives it (``MachineLimits.motion``, the
machine's speeds, accelerations and junction rules: :mod:`c5xd.sim.clock`), or without a machine
its length over its feed rate, divided by ``sim_speed`` (``inf``: no time at all). Moves are queued
in a 16-slot planner (the clock's held moves among them), so the ``ok`` of a move comes when it
is *planned*, as on a real board, never more than 16 moves ahead of the one running; ``M400``, probing, homing and dwell wait for the planner to empty.
"""
from __future__ import annotations

import asyncio
import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from c5xd.sim.clock import MotionClock
from c5xd.sim.geometry import MachineTruth

# commands a board runs without emptying its move queue first (moves, queries, progress, set
# temperatures): any other makes the held moves end at rest
_NO_STOP = frozenset({"G0", "G1", "G2", "G3", "M105", "M114", "M115", "M27", "M73", "M117", "M118",
                      "M104", "M140", "M106", "M107", "M110", "G90", "G91", "M82", "M83", "G93",
                      "G94", ""})
# commands whose argument is text (a message, a file name), as the boards keep them
_TEXT_COMMANDS = ("M16", "M23", "M28", "M30", "M32", "M33", "M117", "M118", "M928")


def _number_end(text: str, i: int) -> int:
    """Where a number starting at ``i`` ends: a sign, digits and one point, as a board's
    scanner takes them (an ``E`` after the digits is the next word, not an exponent: Marlin's
    value_float stops there). ``i`` itself where no digit is there."""
    n, j, point, digits = len(text), i, False, False
    if j < n and text[j] in "+-":
        j += 1
    while j < n:
        c = text[j]
        if "0" <= c <= "9":
            digits = True
        elif c != "." or point:
            break
        else:
            point = True
        j += 1
    return j if digits else i


_HEADS: dict[str, str] = {}     # a command word as spelt -> as the board names it: "G01" -> "G1"


def _head(text: str, i: int, j: int) -> tuple[str | None, int]:
    """The command word whose letter is at ``i`` and number at ``j`` (None: no number there,
    a name), and where it ends."""
    end = _number_end(text, j)
    if end == j:
        return None, end
    number = text[j:end].lstrip("+")
    whole, _, frac = number.lstrip("-").partition(".")
    frac = frac.rstrip("0")
    word = text[i] + ("-" if number[0] == "-" else "") + str(int(whole or "0")) + \
        ("." + frac if frac else "")
    if len(_HEADS) < 4096:
        _HEADS[text[i:end]] = word
    return word, end


def read_command(command: str) -> tuple[str, dict[str, float]]:
    """The firmware's own reading of a command: its command word (``G1``; ``G01`` is ``G1``) and
    its words (a letter, then a number; spaces between words optional, either case), scanned a
    character at a time as a board does: not the host's parser, so it checks the host's. ``;``
    ends the line, ``( … )`` is skipped, a leading ``N`` number and a ``*`` checksum are no
    words."""
    text = command.upper()
    if ";" in text or "*" in text:
        text = text.split(";", 1)[0].split("*", 1)[0]
    while "(" in text:
        a = text.index("(")
        b = text.find(")", a)
        text = text[:a] + ("" if b < 0 else text[b + 1:])
    text = text.strip()
    i, n = 0, len(text)
    if text[:1] == "N" and text[1:2].isdigit():     # a line number the host left on
        i = _number_end(text, 1)
        while i < n and text[i] in " \t":
            i += 1
    if i >= n or not "A" <= text[i] <= "Z":
        return "", {}
    j = i + 1
    while j < n and text[j] in " \t":
        j += 1
    end = j
    while end < n and text[end] in "0123456789.+-":
        end += 1
    word = _HEADS.get(text[i:end]) if end > j else None
    if word is None:
        word, end = _head(text, i, j)
    if word is None:    # a name: Klipper's extended commands (TURN_OFF_HEATERS, SET_PIN PIN=x)
        j = i
        while j < n and (text[j].isalnum() or text[j] == "_"):
            j += 1
        return text[i:j], {}
    out: dict[str, float] = {}
    if word in _TEXT_COMMANDS:
        return word, out
    i = end
    while i < n:        # the words: the hot loop of a simulated print, kept to plain steps
        letter = text[i]
        i += 1
        if not "A" <= letter <= "Z":
            continue
        while i < n and text[i] in " \t":
            i += 1
        start = i
        while i < n and text[i] in "0123456789.+-":
            i += 1
        if i > start:
            try:
                out[letter] = float(text[start:i])
            except ValueError:      # "-", "1.2.3": no number, as a board would skip it
                pass
    return word, out


def parse_words(command: str) -> dict[str, float]:
    """A command's words as the firmware reads them (:func:`read_command`)."""
    return read_command(command)[1]


def checksum(text: str) -> int:
    """The line checksum as the board computes it: XOR of its bytes."""
    c = 0
    for byte in text.encode("ascii", "replace"):
        c ^= byte
    return c


AXES = "XYZAB"          # the reference machine's letters; any machine's are given to Firmware
PLANNER_SLOTS = 16


@dataclass
class LogEntry:
    """One executed command: its line number (None if unnumbered), text, time, tool pose."""
    n: int | None
    cmd: str
    t: float
    before: tuple
    after: tuple
    tool: int


@dataclass
class MachineLimits:
    """The simulated machine's travel (machine frame, mm / degrees); ``a`` is the tilt axis."""
    x: tuple = (-300.0, 300.0)
    y: tuple = (-300.0, 300.0)
    z: tuple = (0.0, 250.0)
    a: tuple = (-95.0, 95.0)
    # the machine firmware's motion planner (kinematics.motion.Limits); None: length over F
    motion: object = None
    # where G28 leaves X, Y and Z: a configured machine's (each axis's ``home``, else its
    # minimum, as the host's planner takes it); None: the bare board's X 0, Y 0, Z at the top
    home: tuple | None = None

    def check(self, pos: dict, letters: str = AXES) -> str | None:
        for axis, (lo, hi) in zip(letters[:4], (self.x, self.y, self.z, self.a)):
            if not lo - 1e-9 <= pos[axis] <= hi + 1e-9:
                return f"{axis}{pos[axis]:.3f} outside {lo}..{hi}"
        return None


class Firmware:
    def __init__(self, dialect, *, sim_speed: float = math.inf, truth: MachineTruth | None = None,
                 limits: MachineLimits | None = None, say=None, heat_rate: float = 8.0,
                 axes: str = AXES, tools=(0,)):
        if not sim_speed > 0:
            raise ValueError(f"sim_speed must be positive (inf for no motion time), got {sim_speed}")
        self.dialect = dialect
        self.sim_speed = sim_speed
        self.truth = truth or MachineTruth()
        self.limits = limits or MachineLimits()
        self.say = say or (lambda text: None)
        self.heat_rate = heat_rate
        # the machine's letters: X Y Z, then the tilt and the rotation axis if it has them
        self.letters = axes.upper()
        self.lin = self.letters[:3]
        self.rot = self.letters[3:]
        self.tools = tuple(sorted(int(t) for t in tools)) or (0,)
        self.log: list[LogEntry] = []
        self.resend_requests = 0
        self.rng = np.random.default_rng(0)
        motion = getattr(self.limits, "motion", None)
        # a planner for other letters than the board's cannot time its moves: length over F
        usable = motion is not None and set(motion.letters) <= set(self.letters + "E")
        self.clock = MotionClock(motion, self.letters) if usable else None
        self.reboot()

    # ---- state -----------------------------------------------------------------------------
    def reboot(self) -> None:
        self.boots = getattr(self, "boots", 0) + 1     # a wait under way ends with its boot
        self.last_n = 0
        self.pos = dict.fromkeys(self.letters + "E", 0.0)
        self.pos[self.lin[2]] = self.limits.z[1] * 0.5
        self.relative_axes = False     # G91
        self.relative_e = False        # M83 (E is also relative under G91, as in Marlin 2)
        self.inverse_time = False      # G93
        self.feed = 3000.0
        self.tool = 0
        self.halted = False
        # actual, target, since: one heater per tool, and the bed
        self.heaters = {**{f"T{t}": [20.0, 0.0, 0.0] for t in self.tools}, "B": [20.0, 0.0, 0.0]}
        self.tool_temps = {}      # RRF tool temperatures: tool -> [active, standby, state 0/1/2]
        self.fans: dict[int, float] = {}      # fan index -> S as sent (M106/M107)
        self.babystep = dict.fromkeys(self.lin, 0.0)   # M290: steps, not a coordinate change
        self.planner: deque[float] = deque()
        if getattr(self, "clock", None) is not None:
            self.clock.reset()
        self.executed = 0
        self.waited = False     # the last command waited real time (set by _wait)

    def pose(self) -> tuple:
        return tuple(self.pos.values())     # X Y Z, rotary axes, E: the dict keeps that order

    def angles(self) -> tuple[float, float]:
        """(tilt, rotation) in degrees; 0 for an axis the machine does not have."""
        rot = [self.pos[a] for a in self.rot] + [0.0, 0.0]
        return rot[0], rot[1]

    def temperatures(self) -> dict:
        now = time.monotonic()
        out = {}
        for name, (start, target, since) in self.heaters.items():
            span = (now - since) * self.heat_rate * self.sim_speed if math.isfinite(self.sim_speed) else math.inf
            delta = target - start if target > 0 else 20.0 - start
            step = math.copysign(min(abs(delta), span), delta)
            out[name] = (start + step, target)
        return out

    # ---- line checking -------------------------------------------------------------------------
    def check_line(self, line: str) -> str | None:
        """The command to execute, or None after answering a rejected line."""
        if not line.startswith("N"):
            if "*" in line:
                return self._reject(self.dialect.line_error(self.last_n))
            return line
        star = line.rfind("*")
        head = line if star < 0 else line[:star]
        end = _number_end(head, 1)      # "N12 G1 X1" and "N12G1X1" alike
        try:
            number = int(head[1:end])
        except ValueError:
            return self._reject(self.dialect.line_error(self.last_n))
        command = head[end:].strip()
        is_m110 = command.upper().startswith("M110")
        if number != self.last_n + 1 and not is_m110:
            return self._reject(self.dialect.line_error(self.last_n))
        if star < 0:
            return self._reject(self.dialect.missing_checksum(self.last_n))
        try:
            given = int(line[star + 1:].strip())
        except ValueError:
            given = -1
        if given != checksum(head):
            return self._reject(self.dialect.checksum_error(self.last_n))
        self.last_n = number
        return command

    def _reject(self, message: str) -> None:
        self.resend_requests += 1
        self.say(message)
        self.say(self.dialect.resend(self.last_n + 1))
        self.say("ok")
        return None

    # ---- execution -----------------------------------------------------------------------------
    async def execute(self, command: str, number: int | None) -> str:
        """Run one accepted command; returns the text of its ``ok`` line (the caller sends it)."""
        self.waited = False
        before = self.pose()
        word, words = read_command(command)
        reply_extra = ""
        handler = getattr(self, "_" + word.replace(".", "_"), None)
        if self.halted and word != "M999":
            return ""
        if self.clock is not None and word not in _NO_STOP and math.isfinite(self.sim_speed):
            for seconds in self.clock.flush():     # the board plans what it holds, to rest
                await self._plan(seconds)
        if handler is None:
            if word.startswith("T") and word[1:].lstrip("-").isdigit():
                await self._drain()
                self.select_tool(int(word[1:]))
            elif word:
                self.say(self.dialect.unknown(word))
        else:
            try:
                reply_extra = await handler(words) or ""
            except (ArithmeticError, ValueError, KeyError) as exc:   # a bad word, not a dead board
                self.say(f"Error: {word}: {exc}")
        self.executed += 1
        self.log.append(LogEntry(number, command, time.monotonic(), before, self.pose(), self.tool))
        if word == "M110" and "N" in words:
            self.last_n = int(words["N"])
        if self.halted:
            return ""
        free = max(0, 8 - len(self.planner))
        ok = self.dialect.ok(self.last_n, free)
        return f"{ok} {reply_extra}".strip() if reply_extra else ok

    async def _wait(self, seconds: float) -> None:
        """Every real-time wait of a command goes through here: a command that waited (motion,
        dwell, heating) answers when the wait ends, one that did not after the wire's ``work``
        alone, whatever this process's own CPU took (a board's is the ``work``)."""
        self.waited = True
        await asyncio.sleep(seconds)

    async def _sleep(self, seconds: float) -> None:
        if seconds > 0 and math.isfinite(self.sim_speed):
            await self._wait(seconds / self.sim_speed)

    async def _drain(self) -> None:
        """Wait for the planner to run out (M400 semantics)."""
        if self.clock is not None and math.isfinite(self.sim_speed):
            for seconds in self.clock.flush():
                await self._plan(seconds)
        if self.planner:
            wait = self.planner[-1] - time.monotonic()
            self.planner.clear()
            if wait > 0:
                await self._keepalive(wait)

    async def idle(self) -> None:
        """No line came for a while: a starved board plans what it holds to rest and runs it
        (Marlin starts a lone block after a short delay), rather than holding moves it answered
        until the host sends more."""
        if self.clock is not None and math.isfinite(self.sim_speed) and not self.halted:
            for seconds in self.clock.flush():
                await self._plan(seconds)

    async def _keepalive(self, wall_seconds: float) -> None:
        """Wait real seconds, saying ``busy:`` every 2 s like Marlin's host keepalive."""
        end = time.monotonic() + wall_seconds
        while (left := end - time.monotonic()) > 0:
            await self._wait(min(left, 2.0))
            if end - time.monotonic() > 0:
                self.say(self.dialect.busy())

    async def _plan(self, duration: float) -> None:
        if not math.isfinite(self.sim_speed) or duration <= 0:
            return
        now = time.monotonic()
        start = max(now, self.planner[-1]) if self.planner else now
        self.planner.append(start + duration / self.sim_speed)
        await self._room()

    async def _room(self) -> None:
        """Hold the ``ok`` until the queue has room: the timed moves and the ones the clock still
        holds (its look-ahead is the board's planner, not more) fill ``PLANNER_SLOTS``, so the
        board answers no more moves ahead of the one running than a real one does."""
        held = self.clock.held if self.clock is not None else 0
        while self.planner:
            now = time.monotonic()
            while self.planner and self.planner[0] <= now:
                self.planner.popleft()
            if not self.planner or len(self.planner) + held <= PLANNER_SLOTS:
                return
            await self._wait(self.planner[0] - now)
            # an emergency stop or a reboot may have emptied the queue meanwhile
            held = self.clock.held if self.clock is not None else 0

    # ---- motion ----------------------------------------------------------------------------
    def _target(self, words: dict) -> dict:
        target = dict(self.pos)
        for axis in self.letters:
            if axis in words:
                target[axis] = self.pos[axis] + words[axis] if self.relative_axes else words[axis]
        if "E" in words:
            relative = self.relative_axes or self.relative_e
            target["E"] = self.pos["E"] + words["E"] if relative else words["E"]
        return target

    async def _G1(self, words: dict):
        if "F" in words:
            if words["F"] > 0:
                self.feed = words["F"]
            else:       # what boards do: keep moving at the last feed, say so, do not stop
                self.say(f"echo: F{words['F']:g} ignored, feed stays {self.feed:g}")
        target = self._target(words)
        problem = self.limits.check(target, self.letters)
        if problem:
            self.say(f"echo:move refused, {problem}")
            return None
        old = self.pos
        self.pos = target
        if math.isinf(self.sim_speed):
            return None                      # no motion time: the length does not matter
        if self.clock is not None:
            inverse = 60.0 / self.feed if self.inverse_time else None
            for seconds in self.clock.add(tuple(old.values()), tuple(target.values()),
                                          self.feed / 60.0, inverse):
                await self._plan(seconds)
            await self._room()      # the move just held takes a slot too
            return None
        linear = math.dist([old[a] for a in self.lin], [target[a] for a in self.lin])
        rest = self.rot + "E"
        length = linear or math.dist([old[a] for a in rest], [target[a] for a in rest])
        if self.inverse_time:          # G93: F is moves per minute
            await self._plan(60.0 / self.feed)
        else:
            await self._plan(length / (self.feed / 60.0))
        return None

    # an arc ends where its words say; the board's path between is not simulated (its length
    # is taken as the chord's), only where it leaves the head and how much it extruded
    _G0 = _G2 = _G3 = _G1

    async def _G4(self, words: dict):
        await self._drain()
        await self._keepalive((words.get("P", 0.0) / 1000.0 + words.get("S", 0.0)) /
                              (self.sim_speed if math.isfinite(self.sim_speed) else math.inf))

    async def _G28(self, words: dict):
        await self._drain()
        await self._keepalive(3.0 / self.sim_speed if math.isfinite(self.sim_speed) else 0.0)
        home = self.limits.home or (0.0, 0.0, self.limits.z[1])
        for axis, at in zip(self.lin, home):
            if not words or axis in words:
                self.pos[axis] = float(at)

    async def _G93(self, words):
        self.inverse_time = True

    async def _G94(self, words):
        self.inverse_time = False

    async def _G90(self, words):
        self.relative_axes = False

    async def _G91(self, words):
        self.relative_axes = True

    async def _M82(self, words):
        self.relative_e = False

    async def _M83(self, words):
        self.relative_e = True

    async def _G92(self, words):
        for axis in self.pos:
            if axis in words:
                self.pos[axis] = words[axis]

    async def _M400(self, words):
        await self._drain()

    async def _M114(self, words):
        self.say(self.dialect.position(self.pos))

    async def _M105(self, words):
        return self.dialect.temperatures(self.temperatures(), self.tool)

    async def _M110(self, words):
        return None

    async def _M115(self, words):
        self.say(f"FIRMWARE_NAME:c5xd-sim-{self.dialect.name} PROTOCOL_VERSION:1.0 "
                 "EXTRUDER_COUNT:2 AXIS_COUNT:6")

    async def _M999(self, words):
        self.halted = False

    async def _M112(self, words):
        self.emergency_stop()

    async def _M117(self, words):
        return None     # the display message: nothing to show it on

    async def _M106(self, words):
        self.fans[int(words.get("P", 0))] = words.get("S", 255.0)

    async def _M107(self, words):
        self.fans[int(words.get("P", 0))] = 0.0

    async def _M290(self, words):
        # a babystep moves the motors, not the coordinates (M114 reports the same position),
        # on Marlin and RRF alike; relative unless RRF's R0
        for i, axis in enumerate(self.lin):
            value = words.get(axis, words.get("S") if i == 2 else None)
            if value is not None:
                base = 0.0 if words.get("R") == 0.0 else self.babystep[axis]
                self.babystep[axis] = base + value

    def emergency_stop(self) -> None:
        self.halted = True
        self.planner.clear()
        if self.clock is not None:
            self.clock.reset()
        for heater in self.heaters.values():
            heater[:] = [20.0, 0.0, time.monotonic()]
        self.say(self.dialect.halted())

    # ---- heaters ---------------------------------------------------------------------------
    def _set_heater(self, name: str, target: float) -> None:
        if name not in self.heaters:
            raise ValueError(f"no heater {name} (this machine has {', '.join(self.heaters)})")
        actual = self.temperatures()[name][0]
        self.heaters[name] = [actual, target, time.monotonic()]

    def _heater_name(self, words: dict) -> str:
        return f"T{int(words.get('T', self.tool))}"

    def _tool_temps(self, words: dict, key: str) -> None:
        """RRF tool temperatures (M568 P S R A, G10 P S R): the heater follows the tool's state."""
        tool = int(words.get(key, self.tool))
        name = f"T{tool}"
        if name not in self.heaters:
            raise ValueError(f"no heater for tool {tool}")
        active, standby, state = self.tool_temps.get(tool, [0.0, 0.0, 2 if tool == self.tool else 0])
        active = words.get("S", active)
        standby = words.get("R", standby)
        if "A" in words:
            state = int(words["A"])
        self.tool_temps[tool] = [active, standby, state]
        self._set_heater(name, (0.0, standby, active)[max(0, min(2, state))])

    def select_tool(self, tool: int) -> None:
        """RRF: the tool put down goes to its standby temperature, the tool taken to its active
        one (for tools whose temperatures were set); T-1 puts the tool down. Marlin: no change."""
        if self.dialect.name == "rrf" and tool != self.tool:
            left, taken = self.tool_temps.get(self.tool), self.tool_temps.get(tool)
            if left is not None:
                left[2] = 1
                self._set_heater(f"T{self.tool}", left[1])
            if taken is not None:
                taken[2] = 2
                self._set_heater(f"T{tool}", taken[0])
        self.tool = tool

    async def _M104(self, words):
        self._set_heater(self._heater_name(words), words.get("S", 0.0))

    async def _M568(self, words):
        self._tool_temps(words, "P")

    async def _G10(self, words):
        if "S" in words or "R" in words:       # temperatures; G10 P X Y Z (offsets) is accepted
            self._tool_temps(words, "P")

    async def _M140(self, words):
        self._set_heater("B", words.get("S", 0.0))

    async def _M109(self, words, name=None):
        name = name or self._heater_name(words)
        self._set_heater(name, words.get("S", words.get("R", 0.0)))
        boots = self.boots
        await self._drain()
        while self._heating(name, boots):
            left = abs(self.temperatures()[name][0] - self.heaters[name][1]) / (self.heat_rate * self.sim_speed)
            await self._wait(min(1.0, left + 0.001))
            self.say(self.dialect.temperatures(self.temperatures(), self.tool))

    async def _M190(self, words):
        await self._M109(words, name="B")

    async def _M116(self, words):
        """Wait for heaters to reach their targets (RRF): P the tool's, else all."""
        names = [f"T{int(words['P'])}"] if "P" in words else list(self.heaters)
        boots = self.boots
        await self._drain()
        for name in names:
            while self._heating(name, boots):
                await self._wait(0.05)
        return None

    def _heating(self, name: str, boots: int) -> bool:
        """Still short of a target: a heater switched off (an emergency stop), or a reboot,
        ends the wait, as on a real board."""
        actual, target = self.temperatures()[name]
        return (not self.halted and target > 0 and self.boots == boots
                and abs(actual - target) > 0.5)

    def heaters_off(self) -> None:
        for name in self.heaters:
            self._set_heater(name, 0.0)

    async def _TURN_OFF_HEATERS(self, words):     # Klipper
        self.heaters_off()

    # ---- probing ---------------------------------------------------------------------------
    def _probe_noise(self, on_part: bool = False) -> float:
        sigma = self.truth.part_noise if on_part else self.truth.probe_noise
        return float(self.rng.normal(0.0, sigma)) if sigma > 0 else 0.0

    def _touch(self, start, end):
        return self.truth.touch(start, end, *self.angles(),
                                self.truth.tool_z_error.get(self.tool, 0.0))

    async def _G30(self, words: dict):
        """Probe straight down at the current (or given) X Y; report the trigger height."""
        await self._drain()
        x, y, z = self.lin
        start = [words.get(x, self.pos[x]), words.get(y, self.pos[y]), self.pos[z]]
        end = [start[0], start[1], self.limits.z[0]]
        hit, on_part = self._touch(start, end)
        self.pos[x], self.pos[y] = start[0], start[1]
        if hit is None:
            self.say(self.dialect.probe_failed())
            return None
        self.say(self.dialect.probe(start[0], start[1], float(hit[2]) + self._probe_noise(on_part)))
        return None

    async def _G38_2(self, words: dict):
        """Move towards the target until the tip touches something; stop there."""
        await self._drain()
        target = self._target(words)
        start = [self.pos[a] for a in self.lin]
        end = [target[a] for a in self.lin]
        hit, on_part = self._touch(start, end)
        if hit is None:
            self.say(self.dialect.probe_failed())
            return None
        noisy = hit + self._probe_noise(on_part) * (np.asarray(end) - start) / max(1e-9, math.dist(start, end))
        self.pos.update(zip(self.lin, (float(v) for v in noisy)))
        return None

