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
"""
from __future__ import annotations

import asyncio
import re
from collections import deque
from typing import TYPE_CHECKING, Callable

from c5xd.printer.gcode import clean_line, command_word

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


class ConsoleFeed:
    def __init__(self, events: "EventBus", printing: Callable[[], bool]):
        self.events = events
        self.printing = printing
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

    def user(self) -> "_UserWindow":
        """Around console commands (``async with``, beside the console lock): everything on
        the link meanwhile is their traffic."""
        return _UserWindow(self)

    def typed(self, line: str) -> None:
        """A console command, as typed, before it goes to the link."""
        self.publish("send", line, "user")
        self._echo = clean_line(line).upper()

    def line(self, direction: str, text: str) -> None:
        """A line the link sent or received.

        The firmware answers commands in the order they were sent, each answer ending with its
        ``ok``: so a received line belongs to the oldest command not yet acknowledged, whoever
        sent it (the daemon's poll and a typed command can be on the link together)."""
        if direction == "send":
            command = clean_line(text).upper()
            word = command_word(command)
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
