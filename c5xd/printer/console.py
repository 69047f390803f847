"""The console feed: every line to and from the firmware, published once, tagged with whose it is.

Five kinds of traffic share the link, and each ``console`` event says which it is (``source``):

- ``user``: what someone typed in a console (``POST /api/printer/gcode``, OctoPrint's command
  endpoint) and the firmware's answers to it. A typed command is published once, as typed; the
  link's numbered copy of it (``N12 M115*39``) is not repeated.
- ``job``: the lines of the print (thousands a second) and the firmware's answers to them.
- ``poll``: the daemon's own look at the printer (M105 and M114 every two seconds, the link's
  M105 keep-alive) and the reports they bring back. Clients hide these unless asked for.
- ``daemon``: commands the daemon sends by itself outside a print (a cancel's heaters off and
  lift, calibration probing) and their answers.
- ``firmware``: what the firmware says unasked (start-up banner, ``echo:`` lines).

Each line is a ``console`` event ``{direction, line, source}``; the same lines also go out
gathered, up to 50 ms of them in one ``console_lines`` event ``{lines: [[direction, source,
line], ...]}``, which is what the dashboard follows (thousands of events a second cost the
daemon and the browser more than the lines themselves). Neither is built unless someone
subscribes to it.

The feed also keeps what the lines sent so far have set and no report of the firmware tells
(``commanded``: the axes homed, the fans, the babystep offsets, the display message, the modes,
the feed, the speed and flow factors), since it is the one place every line to the firmware passes, a
job's, a console's or the daemon's own. It is forgotten when the firmware starts afresh (a
reconnect, an emergency stop: ``forget``), as the firmware forgets it.
"""
from __future__ import annotations

import asyncio
import re
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

from c5xd.printer.gcode import clean_line, command_word
from kinematics import gcode_words

if TYPE_CHECKING:
    from c5xd.http.events import EventBus

# console_lines: the same lines gathered for up to 50 ms (or 1,000 lines) into one event, each
# [direction, source, line]: at print speed one event per line costs more than the lines.
BATCH_S, BATCH_LINES = 0.05, 1000
SOURCES = ("user", "job", "poll", "daemon", "firmware")
POLL_COMMANDS = frozenset({"M105", "M114"})
# A temperature or position report, as Marlin, RRF, Klipper and OctoPrint's VirtualPrinter word
# them: "ok T:20.0 /0.0 B:...", " T0:21.30/ 0.00", "ok B:...", "X:0.00 Y:... Count ...", "C: X:..."
_REPORT = re.compile(r"^\s*(?:ok\s+)?(?:C:\s*)?(?:T\d*|B|X)\s*:")
# the commands whose effect ``Commanded`` keeps (a set lookup per line sent, nothing more)
TRACKED = frozenset({"G0", "G1", "G2", "G3", "G28", "M84", "M18", "M106", "M107", "M290",
                     "M117", "G90", "G91", "M82", "M83", "M220", "M221"})
MOVES = frozenset({"G0", "G1", "G2", "G3"})


@dataclass
class Commanded:
    """What the lines sent since the firmware started have set, where no report says it."""
    homed: set = field(default_factory=set)        # linear axis letters homed by G28
    fans: dict = field(default_factory=dict)       # fan index -> speed 0..1 (M106/M107)
    babystep: dict = field(default_factory=dict)   # axis letter -> mm (M290, relative)
    message: str | None = None                     # the last M117's text (None: cleared)
    relative: bool = False                         # G91
    relative_e: bool = False                       # M83
    speed_factor: float = 1.0                      # M220 S / 100
    extrude_factor: float = 1.0                    # M221 S / 100
    feed: float = 1500.0                           # mm/min, the last F (Klipper's start: 25 mm/s)

    def describe(self, linear: str) -> dict:
        return {"homed": "".join(a for a in linear if a in self.homed),
                "fans": {str(k): v for k, v in sorted(self.fans.items())},
                "babystep": dict(self.babystep), "message": self.message,
                "relative": self.relative, "relative_e": self.relative_e,
                "speed_factor": self.speed_factor, "extrude_factor": self.extrude_factor,
                "feed": self.feed}

    def update(self, word: str, raw: str, linear: str, fraction_fans: bool) -> None:
        """One sent line (``raw``: cleaned, its case kept) whose command ``word`` is TRACKED;
        ``fraction_fans``: the firmware reads an M106 S of 1 or less as a fraction (RRF)."""
        if word in MOVES:     # most lines of a job: only an F is read, and only if there is one
            feed = gcode_words.feed(raw)
            if feed is not None and feed > 0:
                self.feed = feed
            return
        if word == "M117":
            self.message = gcode_words.split(raw)[1] or None
            return
        words = gcode_words.words(raw)
        if word == "G28":
            named = set(gcode_words.letters(raw)) & set(linear)
            self.homed |= named or set(linear)     # "G28 O" (Marlin: if not homed) homes all
        elif word in ("M84", "M18"):
            named = set(gcode_words.letters(raw)) & set(linear)
            if named:
                self.homed -= named
            elif "S" not in words:                 # "M84 S60" only sets the idle timeout
                self.homed.clear()
        elif word in ("M106", "M107"):
            s = 0.0 if word == "M107" else words.get("S", 255.0)
            speed = s if fraction_fans and s <= 1.0 else s / 255.0
            self.fans[int(words.get("P", 0))] = round(min(max(speed, 0.0), 1.0), 4)
        elif word == "M290":
            absolute = words.get("R") == 0.0       # RRF's R0; Marlin's babysteps are relative
            for letter in "XYZ":
                value = words.get(letter, words.get("S") if letter == "Z" else None)
                if value is not None:
                    base = 0.0 if absolute else self.babystep.get(letter, 0.0)
                    self.babystep[letter] = round(base + value, 6)
        elif word in ("G90", "G91"):
            self.relative = word == "G91"
        elif word in ("M82", "M83"):
            self.relative_e = word == "M83"
        elif word in ("M220", "M221") and "S" in words:
            setattr(self, "speed_factor" if word == "M220" else "extrude_factor",
                    round(words["S"] / 100.0, 4))


class ConsoleFeed:
    def __init__(self, events: "EventBus", printing: Callable[[], bool],
                 linear: Callable[[], str] = lambda: "XYZ",
                 fraction_fans: Callable[[], bool] = lambda: False):
        self.events = events
        self.printing = printing
        self.linear = linear
        self.fraction_fans = fraction_fans
        self.commanded = Commanded()
        self._user = 0             # console commands under way (the printer's console lock: one)
        self._echo: str | None = None
        # who sent each line not yet acknowledged, oldest first (bounded: a lost "ok" must not
        # grow it for ever)
        self._owners: deque[str] = deque(maxlen=256)
        self._batch: list[list[str]] = []
        self.tool: int | None = None   # the last tool selected (T<n>) on the link: the one in use
        self._flush_at: asyncio.TimerHandle | None = None

    def publish(self, direction: str, line: str, source: str) -> None:
        if self.events.wants("console"):
            self.events.publish("console", {"direction": direction, "line": line, "source": source})
        if self.events.wants("console_lines"):
            self._batch.append([direction, source, line])
            if len(self._batch) >= BATCH_LINES:
                self.flush()
            elif self._flush_at is None:
                self._flush_at = asyncio.get_running_loop().call_later(BATCH_S, self.flush)

    def flush(self) -> None:
        """The lines gathered so far, as one console_lines event."""
        if self._flush_at is not None:
            self._flush_at.cancel()
            self._flush_at = None
        if self._batch:
            lines, self._batch = self._batch, []
            self.events.publish("console_lines", {"lines": lines})

    def forget(self) -> None:
        """The firmware started afresh (reconnected, halted): what the lines set is gone."""
        self.commanded = Commanded()

    def user(self) -> "_UserWindow":
        """Around console commands (``async with``, beside the console lock): everything on
        the link meanwhile is their traffic."""
        return _UserWindow(self)

    def typed(self, line: str) -> None:
        """A console command, as typed, before it goes to the link."""
        self.publish("send", line, "user")
        self._echo = clean_line(line).upper()

    def said(self, line: str) -> None:
        """A line c5xd itself answers a console command with (a refusal: ``!! why``)."""
        self.publish("recv", line, "user")

    def line(self, direction: str, text: str) -> None:
        """A line the link sent or received.

        The firmware answers commands in the order they were sent, each answer ending with its
        ``ok``: so a received line belongs to the oldest command not yet acknowledged, whoever
        sent it (the daemon's poll and a typed command can be on the link together)."""
        if direction == "send":
            raw = clean_line(text)
            command = raw.upper()
            word = command_word(command)
            if word in TRACKED:
                self.commanded.update(word, raw, self.linear(), self.fraction_fans())
            if word[:1] == "T" and word[1:].isdigit():   # a tool change: the tool in use (not T-1)
                self.tool = int(word[1:])
            if self._user and self._echo is not None and command == self._echo:
                self._echo = None   # the typed command, numbered for the wire: shown already
                self._owners.append("user")
                return
            if word in POLL_COMMANDS:   # not typed: the daemon's or the link's own
                source = "poll"
            elif self._user:
                source = "user"
            else:
                source = "job" if self.printing() else "daemon"
            self._owners.append(source)
        else:
            source = self._owners[0] if self._owners else "firmware"
            if source != "user" and _REPORT.match(text):
                source = "poll"
            if text.startswith("ok") and self._owners:
                self._owners.popleft()
        self.publish(direction, text, source)


class _UserWindow:
    def __init__(self, feed: ConsoleFeed):
        self.feed = feed

    async def __aenter__(self) -> None:
        self.feed._user += 1

    async def __aexit__(self, *exc) -> None:
        self.feed._user -= 1
        self.feed._echo = None
