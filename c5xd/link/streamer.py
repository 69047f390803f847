"""Flow control: several numbered lines in flight, resends, lost ``ok``s, timeouts.

The streamer owns one open connection (a :class:`c5xd.link.transport.Source` that pushes what the
port says, and a writer) and sends three kinds of
lines, in this priority: lines the firmware asked to have again, commands (``command()``), and the
current job's lines. At most ``window`` of them are unanswered at any time — the firmware's
command buffer (Marlin BUFSIZE, RRF's queue), where OctoPrint and printcore keep one.

Exactly-once rests on the firmware's line check: it runs a numbered line only if its number is
``last + 1``, so a duplicate can never run twice, and a line the host never got an answer for is
asked for again (``Resend: N``). The host's part is to know, conservatively, how far the firmware
has got — ``frontier``, the highest number known to be accepted:

* a plain ``ok`` answers the oldest unanswered transmission (firmwares answer in order);
* ``Resend: N`` means every line before N was accepted;
* Marlin ADVANCED_OK ``ok N<n>`` names the last accepted line;
* ``ok T:...`` answers the oldest pending ``M105``: everything sent before it has been answered.

A lost ``ok`` makes the first rule lag, never lead; the streamer notices the silence after a few
round trips (``stall``) and sends a *numbered* ``M105`` (a tickle): once it is accepted, every
line before it was. A resend burst — Marlin rejects every line that was in flight behind a bad one,
each with its own ``Resend: N`` — is answered once: the transmissions in flight at the first
request are marked stale, and further requests for the same N while stale ones are outstanding
are the burst, not news.

Timeouts: silence longer than ``timeout`` (``busy:`` and temperature reports count as life) fails
the job, unless a long command (G28, G29, G30, G4, M109, M190, M400, ...) is outstanding, when
``long_timeout`` applies. No progress for ``stall_timeout`` fails it too: progress is a job line
(or a console or pause command) accepted, never a status query (``M105``/``M114``) answered, so a
firmware that answers the host's polls but takes no line is not mistaken for one that prints.
Either trip marks the firmware unresponsive (``responsive`` False, ``on_health``) whatever is
going on, a job, a held job or none, until it answers again. Emergency stop (``M112``) bypasses
the window and the numbering.
"""
from __future__ import annotations

import asyncio
import time
from collections import deque
from typing import Callable, Sequence

from c5xd.printer.gcode import ModalState
from c5xd.link.protocol import (LONG_COMMANDS, ONLY_OKS, PAUSE_COMMANDS, History, Response,
                                command_word, frame, parse_advanced_ok, parse_response)
from c5xd.link.results import LinkError, StreamResult
from kinematics.gcode_words import words

MAX_REJECTIONS = 30      # the same line rejected this many times running: the link is unusable
MAX_RESYNCS = 3          # numbered M110s in a row the firmware does not follow: the same
QUERY_COMMANDS = frozenset({"M105", "M114"})   # status polls: answered, yet nothing printed
_PLAIN_OK = parse_response("ok")      # most of what a firmware says; parsed once


class _Entry:
    """One transmission of one line."""
    __slots__ = ("number", "command", "data", "stale", "sent_at", "long", "m105", "m110", "waiter",
                 "tickle", "query", "index")

    def __init__(self, number, command, data, waiter=None, word=None):
        self.number = number
        self.command = command
        self.data = data
        self.stale = False
        self.sent_at = 0.0
        word = command_word(command) if word is None else word
        self.long = word in LONG_COMMANDS
        self.m105 = word == "M105"
        self.m110 = word == "M110"
        self.query = word in QUERY_COMMANDS   # a status poll: its answer is not progress
        self.waiter = waiter
        self.tickle = False
        self.index: int | None = None     # a job line's position in the job
    def again(self) -> "_Entry":
        e = _Entry(self.number, self.command, self.data, word="")
        e.long, e.m105, e.m110, e.query = self.long, self.m105, self.m110, self.query
        e.index = self.index
        return e


class _SentNumbers:
    """The line number each job command went out with, by command index, kept only from the
    oldest one not yet acknowledged: a long job's millions of numbers are not held."""

    def __init__(self):
        self._numbers: deque[int] = deque()
        self._base = 0          # index of the first number kept

    def append(self, number: int) -> None:
        self._numbers.append(number)

    def __len__(self) -> int:
        return self._base + len(self._numbers)

    def __getitem__(self, index: int) -> int:
        return self._numbers[index - self._base]

    def forget_upto(self, number: int) -> int:
        """Drop the leading numbers up to ``number`` (accepted); the index of the first one kept,
        which is how many commands are acknowledged (numbers only grow within a job)."""
        numbers = self._numbers
        while numbers and numbers[0] <= number:
            numbers.popleft()
            self._base += 1
        return self._base


class _Job:
    def __init__(self, commands: Sequence[tuple[int, str]], on_progress, clock=None):
        self.commands = commands          # a list, or a GcodeFile read from disk as it goes
        # the planned motion time sent ahead of the machine (c5xd/link/motion.py), or None:
        # the window alone bounds what is in flight
        self.clock = clock
        self.clock_held = False           # a line waits for the machine to catch up
        self.numbers = _SentNumbers()     # line number of each command sent so far
        self.pos = 0                      # next command to send
        self.acked = 0                    # commands acknowledged
        self.held = False
        self.on_progress = on_progress
        self.started = time.monotonic()
        self.resends_at_start = 0
        self.tickles_at_start = 0
        self.bytes_at_start = 0
        self.done: asyncio.Future = asyncio.get_running_loop().create_future()


class Streamer:
    def __init__(self, source, writer, *,
                 window: int = 4, timeout: float = 10.0, long_timeout: float = 900.0,
                 history: int = 512, on_response: Callable[[Response], None] | None = None,
                 on_line: Callable[[str, str], None] | None = None,
                 on_pause_request: Callable[[str], None] | None = None, axes: str = "XYZAB",
                 stall_timeout: float = 120.0,
                 on_health: Callable[[bool, str | None], None] | None = None):
        if window < 1:
            raise ValueError(f"in_flight must be at least 1, got {window}")
        if timeout <= 0:
            raise ValueError(f"timeout must be positive, got {timeout}")
        self._source, self._writer = source, writer
        self._rx_pending = b""
        self._pump_wanted = False
        self.window = window
        self.timeout = timeout
        self.long_timeout = long_timeout
        self.stall_timeout = max(stall_timeout, timeout)
        self._on_response = on_response or (lambda r: None)
        self._on_line = on_line
        self._on_pause_request = on_pause_request or (lambda why: None)
        self._on_health = on_health or (lambda responsive, reason: None)
        # False once the firmware let a line go unanswered past a timeout, until it answers again
        self.responsive = True
        self.unresponsive_reason: str | None = None
        self._history = History(history)
        self._outstanding: deque[_Entry] = deque()
        self._resend: deque[int] = deque()
        self._commands: deque[tuple[str, asyncio.Future | None, bool]] = deque()
        self._waiters: dict[int, asyncio.Future] = {}
        self._collected: list[str] = []
        self.next_number = 1
        self.frontier = 0
        self._floor = 0                  # lines at or below this number are never sent again
        self._rewind_target: int | None = None
        self._rejections = 0
        self._job: _Job | None = None
        self.state = ModalState.for_axes(axes)   # the machine's letters, linear then rotary
        self._unapplied: list[str] = []           # new lines made, not yet in ``state``
        self._in_rx = False                       # in _on_data: progress is reported after it
        self._progress_due: _Job | None = None
        self.resends = 0
        self.tickles = 0
        self.bytes_sent = 0
        self._rtt = 0.005
        self._last_rx = time.monotonic()
        self._last_progress = time.monotonic()   # a line accepted: busy/wait lines and polls are not
        self._resyncs = 0                        # numbered M110s since the last accepted line
        self._tickle_at: float | None = None
        self._tickles_out = 0
        self._renumber_pending = False
        self._untrusted_oks = 0
        # the job's next lines framed ahead (numbered as they will be, not yet sent): a chunk of
        # plain oks has them written before it is read (_send_ahead)
        self._ahead: list[_Entry] = []
        self._ahead_job: _Job | None = None      # ... of which job, from which of its lines
        self._ahead_pos = 0
        self.closed: asyncio.Future = asyncio.get_running_loop().create_future()
        self._tasks: list[asyncio.Task] = []

    # ---- lifecycle -------------------------------------------------------------------------
    def start(self) -> None:
        self._tasks = [asyncio.create_task(self._watchdog(), name="c5xd-link-watchdog")]
        self._source.listen(self._on_data, self._lost)

    async def close(self, reason: str = "link closed") -> None:
        self._lost(reason)
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            try:
                await task
            except (asyncio.CancelledError, Exception):
                pass
        try:
            self._writer.close()
        except Exception:   # the port may already be gone
            pass

    @property
    def alive(self) -> bool:
        return not self.closed.done()

    # ---- numbering -------------------------------------------------------------------------
    def _renumber(self, last: int) -> None:
        """An ``M110 N<last>`` is going out: from here the firmware's next line is ``last + 1``.

        Numbering changes only here, in wire order, so a number is never given to a new line
        while an older line with that number may still reach the firmware.
        """
        self._resend.clear()
        self._mark_stale()
        if last < self.next_number - 1:
            self._history.clear()
        self.next_number = last + 1
        self.frontier = self._floor = last
        self._rewind_target = None
        self._renumber_pending = False
        # ADVANCED_OK line numbers in answers to what is already in flight belong to the old
        # numbering: do not read them until everything up to this M110 is answered
        self._untrusted_oks = len(self._outstanding) + 1

    def _mark_stale(self) -> None:
        for e in self._outstanding:
            if e.number is not None:
                e.stale = True

    def resync(self) -> str:
        """The unnumbered M110 that makes the firmware expect our next number; drops pending resends."""
        self._resend.clear()
        self._floor = self.next_number - 1
        self._mark_stale()
        return f"M110 N{self.next_number - 1}"

    # ---- sending ---------------------------------------------------------------------------
    def _window_used(self) -> int:
        return len(self._outstanding) - self._tickles_out

    @property
    def unsettled(self) -> bool:
        """Something sent is not yet known to be accepted (or answered)."""
        return (bool(self._resend) or max(self.frontier, self._floor) < self.next_number - 1
                or any(not e.stale for e in self._outstanding))

    def _new_entry(self, command: str, numbered: bool = True, waiter=None, word=None) -> _Entry:
        if not numbered:
            if command[:4].upper() == "M110":     # entries are made in wire order: renumber here
                self._renumber(_m110_number(command))
            return _Entry(None, command, (command + "\n").encode("ascii", "replace"), waiter)
        n = self.next_number
        self.next_number += 1
        e = _Entry(n, command, (frame(n, command) + "\n").encode("ascii", "replace"), waiter, word)
        self._history.add(n, e)
        self._unapplied.append(command)      # the modal state: once the line is on its way
        return e

    def _pump(self) -> None:
        if not self.alive:
            return
        used = self._window_used()
        out: list[_Entry] = []
        job = self._job
        clock = job.clock if job is not None else None
        now = time.monotonic() if clock is not None else 0.0
        while used < self.window:
            if self._resend:
                n = self._resend.popleft()
                if n <= self._floor:
                    continue
                original = self._history.get(n)
                if original is None:
                    self._resend.clear()
                    self._fail_job(f"firmware asked again for line {n}, older than the "
                                   f"{self._history.size}-line resend history")
                    return
                e = original.again()
            elif self._commands:
                command, waiter, numbered = self._commands.popleft()
                e = self._new_entry(command, numbered, None if numbered else waiter)
                if numbered and waiter is not None:
                    self._waiters[e.number] = waiter
            elif job is not None and not job.held and job.pos < len(job.commands) \
                    and not job.done.done():      # an ended job sends nothing more
                if clock is not None and not clock.room(now):
                    job.clock_held = True         # the watchdog sends it once there is room
                    break
                command = job.commands[job.pos][1]
                word = command_word(command)
                if word in PAUSE_COMMANDS:
                    job.numbers.append(self.next_number - 1)
                    job.pos += 1
                    job.held = True
                    self._on_pause_request(f"{word} in the job")
                    break
                e = self._new_entry(command, word=word)
                e.index = job.pos
                job.numbers.append(e.number)
                job.pos += 1
                if clock is not None:
                    clock.sent(job.pos - 1, job.pos, now)
            else:
                break
            out.append(e)
            used += 1
        if out:
            self._transmit(out)

    def _transmit(self, entries: list[_Entry]) -> None:
        # the lines go first, in one write; the book-keeping (modal state, the recorder's
        # lines) after, off the time between an ``ok`` and the next line
        self._sent(entries, self._write(entries))

    def _write(self, entries: list[_Entry]) -> int:
        data = entries[0].data if len(entries) == 1 else b"".join([e.data for e in entries])
        try:
            self._writer.write(data)
        except Exception as exc:          # the port went away under us
            self._lost(f"port write failed: {exc}")
        return len(data)

    def _sent(self, entries: list[_Entry], size: int) -> None:
        now = time.monotonic()
        if not self._outstanding:       # the clocks run from the first line nobody has answered
            self._last_rx = max(self._last_rx, now - self.stall_after())
            self._last_progress = now
        self.bytes_sent += size
        self._outstanding.extend(entries)
        for e in entries:
            e.sent_at = now
        if self._unapplied:
            update = self.state.update
            for command in self._unapplied:
                update(command)
            self._unapplied.clear()
        if self._on_line:
            for e in entries:
                self._on_line("send", e.data.decode("ascii", "replace").rstrip())

    def _tickle(self) -> None:
        """Send an M105 to learn where the firmware is (numbered when nothing awaits a resend)."""
        e = self._new_entry("M105", numbered=not (self._resend or self._renumber_pending))
        e.tickle = True
        self._tickle_at = time.monotonic()
        self._tickles_out += 1
        self.tickles += 1
        self._transmit([e])

    def send_now(self, command: str) -> None:
        """Write an unnumbered line at once, outside the window (M112)."""
        data = (command + "\n").encode("ascii", "replace")
        self.bytes_sent += len(data)
        if self._on_line:
            self._on_line("send", command)
        self._writer.write(data)

    async def command(self, command: str, *, numbered: bool = True) -> list[str]:
        """Send one command; its response lines (the ``ok`` line last) once it is acknowledged."""
        if not self.alive:
            raise LinkError(f"printer not connected ({self.closed.result()})")
        waiter = asyncio.get_running_loop().create_future()
        self._commands.append((command, waiter, numbered))
        self._pump()
        return await waiter

    # ---- jobs ------------------------------------------------------------------------------
    async def run_job(self, commands: list[tuple[int, str]], on_progress=None, *,
                      clock=None) -> StreamResult:
        """Stream a job to its end; ``clock`` (a :class:`c5xd.link.motion.MotionClock`) also
        bounds the planned motion time sent ahead of the machine."""
        if self._job is not None:
            raise LinkError("a job is already streaming")
        if not self.alive:
            raise LinkError(f"printer not connected ({self.closed.result()})")
        job = self._job = _Job(commands, on_progress, clock)
        job.resends_at_start, job.tickles_at_start = self.resends, self.tickles
        job.bytes_at_start = self.bytes_sent
        if not commands:
            self._finish_job("done", None)
        self._pump()
        try:
            return await job.done
        finally:
            self._job = None

    def hold(self, held: bool) -> None:
        if self._job is not None:
            self._job.held = held
            if not held:
                self._pump()

    @property
    def job_active(self) -> bool:
        return self._job is not None and not self._job.done.done()

    async def settle(self) -> None:
        """Wait until everything sent so far is acknowledged (a line boundary)."""
        while self.alive and self.unsettled:
            await asyncio.sleep(0.002)
        if not self.alive:
            raise LinkError(f"printer connection lost ({self.closed.result()})")

    def _finish_job(self, state: str, reason: str | None) -> None:
        job = self._job
        if job is None or job.done.done():
            return
        last = job.commands[job.acked - 1][0] if job.acked else None
        job.done.set_result(StreamResult(
            state=state, reason=reason, lines=len(job.commands), acked=job.acked,
            last_acked_line=last, resends=self.resends - job.resends_at_start,
            seconds=round(time.monotonic() - job.started, 3),
            tickles=self.tickles - job.tickles_at_start,
            bytes_sent=self.bytes_sent - job.bytes_at_start))

    def end_job(self, state: str, reason: str | None) -> None:
        """Stop the job: no more of its lines; lines not yet accepted are dropped."""
        job = self._job
        if job is None or job.done.done():
            return
        job.pos = len(job.commands)
        if self.alive:
            resync = self.resync()
            self._commands.appendleft((resync, None, False))
            self._pump()
        self._finish_job(state, reason)

    def _fail_job(self, reason: str) -> None:
        self.end_job("failed", reason)

    # ---- receiving -------------------------------------------------------------------------
    def _on_data(self, chunk: bytes) -> None:
        """A chunk from the port (often several lines: one wake-up for many); the window is
        refilled once, after all of them, so several lines go out in one write."""
        self._in_rx = True
        try:
            ahead = self._send_ahead(chunk) if self._ahead else None
            *complete, self._rx_pending = (self._rx_pending + chunk).split(b"\n")
            self._last_rx = time.monotonic()
            for raw in complete:
                r = parse_advanced_ok(raw)
                if r is not None:
                    text = r.text
                else:
                    text = raw.decode("ascii", "replace").strip()
                    if not text:
                        continue
                    r = _PLAIN_OK if text == "ok" else parse_response(text)
                if self._on_line:
                    self._on_line("recv", text)
                self._dispatch(r)
                if not self.alive:
                    return
            if ahead:
                self._commit_ahead(ahead)
            if self._pump_wanted:
                self._pump_wanted = False
                self._pump()
            self._frame_ahead()          # the next chunk's lines, after this one's went out
        except Exception as exc:     # never the transport's problem: the link is unusable
            self._lost(f"link error ({type(exc).__name__}: {exc})")
        finally:
            self._in_rx = False
            if self._progress_due is not None:
                self._report_progress()

    # ---- sending ahead ---------------------------------------------------------------------
    # On a fast link the time from an ``ok`` to the next line is what keeps the window short of
    # full. While nothing but a job streams, each ``ok`` frees one slot that ``_pump`` would
    # fill with the job's next line; those lines are framed beforehand, and a chunk that is
    # nothing but plain ``ok``s has them written before it is even parsed. Whatever else is
    # going on (a resend, a command, a tickle, a pause, a renumbering, a window not full) the
    # chunk takes the ordinary way. The lines are numbered only once they are sent
    # (_commit_ahead, after the chunk's ``ok``s, as ``_pump`` would), so a framed line that
    # did not go is simply framed again.
    def _frame_ahead(self) -> None:
        job = self._job
        if job is None or job.held or job.done.done():
            self._ahead.clear()
            return
        ahead = self._ahead
        if self._ahead_job is not job or self._ahead_pos != job.pos or (
                ahead and ahead[0].number != self.next_number):
            ahead.clear()
            self._ahead_job, self._ahead_pos = job, job.pos
        pos = job.pos + len(ahead)
        n = self.next_number + len(ahead)
        end = min(len(job.commands), job.pos + self.window)
        while pos < end:
            command = job.commands[pos][1]
            word = command_word(command)
            if word in PAUSE_COMMANDS:      # the ordinary way holds the job there
                break
            e = _Entry(n, command, (frame(n, command) + "\n").encode("ascii", "replace"), None, word)
            e.index = pos
            ahead.append(e)
            pos += 1
            n += 1

    def _send_ahead(self, chunk: bytes) -> tuple[list[_Entry], int] | None:
        """Write the lines a chunk of plain ``ok``s makes room for, before it is parsed."""
        job, ahead = self._job, self._ahead
        if (job is None or self._rx_pending or self._resend or self._commands or self._tickles_out
                or self._renumber_pending or self._untrusted_oks > 0
                or len(self._outstanding) != self.window or job is not self._ahead_job
                or job.held or job.pos != self._ahead_pos or ahead[0].number != self.next_number
                or job.done.done() or ONLY_OKS.fullmatch(chunk) is None):
            return None
        k = chunk.count(b"\n")         # a full window: every ``ok`` frees one slot
        if job.clock is not None and not job.clock.fits(job.pos, job.pos + min(k, len(ahead)),
                                                        time.monotonic()):
            return None                 # the ordinary way sends what the motion time allows
        sent = ahead[:k]
        del ahead[:k]
        return sent, self._write(sent)

    def _commit_ahead(self, ahead: tuple[list[_Entry], int]) -> None:
        """The lines written ahead become what ``_pump`` would have sent: numbered, kept for
        resends, the job's, in flight."""
        sent, size = ahead
        job = self._job
        first = job.pos
        for e in sent:
            self.next_number += 1
            self._history.add(e.number, e)
            self._unapplied.append(e.command)
            job.numbers.append(e.number)
            job.pos += 1
        self._ahead_pos = job.pos
        if job.clock is not None:
            job.clock.sent(first, job.pos, time.monotonic())
        self._sent(sent, size)

    def _report_progress(self) -> None:
        """The job's progress callback (the daemon's recorder writes its file there): once the
        lines the chunk made room for are written, not between an ``ok`` and the next line."""
        job, self._progress_due = self._progress_due, None
        try:
            job.on_progress(job.commands[job.acked - 1][0], len(job.commands))
        except Exception as exc:
            self._lost(f"link error ({type(exc).__name__}: {exc})")

    def _dispatch(self, r: Response) -> None:
        kind = r.kind
        if kind == "ok":
            self._on_ok(r)
        elif kind == "resend":
            self._on_resend(r.line)
        elif kind == "error" and not r.recoverable:
            self._collected.append(r.text)
            self._fail_job(f"firmware error: {r.text}")
        elif kind == "start":
            self._on_reset(r.text)
        elif kind == "wait":
            if self._outstanding and self._tickle_at is None:
                self._tickle()
        elif kind in ("info", "action", "error"):
            self._collected.append(r.text)
        self._on_response(r)

    def _on_ok(self, r: Response) -> None:
        out = self._outstanding
        popped = 0
        if r.temperatures is not None:
            popped = next((i + 1 for i, e in enumerate(out) if e.m105 and not e.stale), 0)
        # an ADVANCED_OK N beyond anything sent is another numbering than ours (a firmware
        # that kept its counter from an earlier host): it says nothing about our lines
        n = r.fields.get("N")
        trust_n = n is not None and self._untrusted_oks <= 0 and n < self.next_number
        self._untrusted_oks -= 1
        if not popped and trust_n:
            i = len(out)       # the newest live transmission of line n (a resend's, if any)
            for e in reversed(out):
                if e.number == n and not e.stale:
                    popped = i
                    break
                i -= 1
        if not popped and out:
            popped = 1
        if self._collected:
            lines = self._collected + [r.text]
            self._collected = []
        else:
            lines = [r.text]
        now = time.monotonic()
        if popped and not self.responsive:
            self._healthy()
        for i in range(popped):
            e = out.popleft()
            if not e.stale and not e.query:
                self._last_progress = now
            if e.tickle:
                self._tickles_out -= 1
                if not self._tickles_out:
                    self._tickle_at = None
            if e.stale:
                continue
            if i == popped - 1:
                self._rtt += 0.1 * ((now - e.sent_at) - self._rtt)
                self._accept(e, lines)
            else:
                self._accept(e, [])
        if trust_n and n > self.frontier:
            self._advance(n)
        self._pump_wanted = True       # once the chunk's lines are all read (_on_data)

    def _accept(self, e: _Entry, lines: list[str]) -> None:
        if e.number is None:
            waiter = e.waiter
        else:       # a job's line has no waiter: no dict look-up for it
            waiter = self._waiters.pop(e.number, None) if self._waiters else None
        if waiter is not None and not waiter.done():
            waiter.set_result(lines)
        if e.number is not None:
            if e.long and e.index is not None:
                job = self._job
                if job is not None and job.clock is not None:
                    job.clock.synced(e.index + 1, job.pos, time.monotonic())
            self._advance(e.number)

    def _advance(self, n: int) -> None:
        if n <= self.frontier:
            return
        self.frontier = n
        self._rejections = 0
        self._resyncs = 0
        if self._waiters:
            for number in [k for k in self._waiters if k <= n]:
                waiter = self._waiters.pop(number)
                if not waiter.done():
                    waiter.set_result([])
        job = self._job
        if job is not None and not job.done.done():
            before = job.acked
            job.acked = job.numbers.forget_upto(n)
            if job.acked != before:
                self._last_progress = time.monotonic()    # progress: job lines, nothing else
                if job.clock is not None:
                    job.clock.acked(job.acked, job.pos, self._last_progress)
                if job.on_progress is not None:
                    self._progress_due = job
                    if not self._in_rx:      # else once the chunk's lines are answered
                        self._report_progress()
            if job.acked == len(job.commands):
                self._finish_job("done", None)

    def _on_resend(self, n: int) -> None:
        if self._renumber_pending:
            return      # the firmware restarted; its numbers mean nothing until our M110 N0
        m110_out = any(e.m110 for e in self._outstanding)
        if n > self.next_number or (n <= self._floor and self.next_number - 1 > self._floor):
            # a line never sent, or one from before our last M110: the firmware counts lines
            # its own way (it kept its counter from an earlier host, or missed our M110).
            # Requests from lines that were on the way before an M110 still in flight are old news.
            if not m110_out:
                self._numbering_mismatch(n)
            return
        self._advance(n - 1)
        if n >= self.next_number or n <= self._floor:
            return      # nothing after n - 1 is in flight, or it belongs to a stopped job
        if n == self._rewind_target and any(e.stale for e in self._outstanding):
            return      # the burst behind the first bad line
        self._rejections = self._rejections + 1 if n == self._rewind_target else 1
        if self._rejections > MAX_REJECTIONS:
            self._fail_job(f"line {n} rejected {MAX_REJECTIONS} times running; the link is unusable")
            return
        for e in self._outstanding:
            if e.number is not None and e.number >= n:
                e.stale = True
        self._resend = deque(range(n, self.next_number))
        self._rewind_target = n
        self.resends += 1
        self._pump()

    def _numbering_mismatch(self, n: int) -> None:
        """The firmware asked for line ``n``, which does not follow anything we sent.

        Before a job has had a line accepted this is a firmware that kept its line counter
        (Marlin does, across host connections): a *numbered* ``N<f> M110 N<f>``, which every
        firmware takes whatever it expected, puts it back on our numbering and the lines after
        ``f`` go again. Once a job is under way nobody can say which of its lines ran: the job
        fails, saying so; the numbering is put right for what comes next.
        """
        job = self._job
        sent = self.next_number - 1
        if job is not None and not job.done.done() and job.acked > 0:
            self._fail_job(f"the firmware asked for line {n}, but the host's lines run "
                           f"{self._floor + 1}..{sent}: its line numbering no longer matches "
                           f"(was it reset, or is another host talking to it?); the job was stopped "
                           f"after {job.acked} accepted lines")
        self._resyncs += 1
        if self._resyncs > MAX_RESYNCS:
            self._fail_job(f"the firmware keeps asking for lines never sent (line {n}) after "
                           f"{MAX_RESYNCS} numbered M110 resyncs; the link is unusable")
            self._fail_waiters(f"printer line numbering does not follow M110 (asked for line {n})")
            return
        f = max(self.frontier, self._floor)
        self._mark_stale()
        self._resend = deque(range(f + 1, self.next_number))
        self._rewind_target = f + 1
        self._untrusted_oks = len(self._outstanding) + 1
        command = f"M110 N{f}"
        e = _Entry(None, command, (frame(f, command) + "\n").encode("ascii", "replace"))
        self.resends += 1
        self._transmit([e])
        self._pump()

    def _on_reset(self, text: str) -> None:
        self._finish_job("failed", f"printer reset (firmware said {text!r}); the job was stopped")
        # What was in flight may or may not be answered by the rebooted firmware: numbered lines
        # become stale (their answers count for nothing), no old line is ever sent again, and
        # nothing numbered goes out before the M110 N0 that restarts the numbering.
        self._resend.clear()
        self._mark_stale()
        self._history.clear()
        self._renumber_pending = True
        for waiter in self._waiters.values():
            if not waiter.done():
                waiter.set_exception(LinkError("printer reset"))
        self._waiters.clear()
        self._commands.appendleft(("M110 N0", None, False))
        self._pump()

    def _fail_waiters(self, reason: str) -> None:
        for waiter in list(self._waiters.values()) + [c[1] for c in self._commands] + [
                e.waiter for e in self._outstanding if e.waiter is not None]:
            if waiter is not None and not waiter.done():
                waiter.set_exception(LinkError(reason))
        self._waiters.clear()
        self._commands.clear()

    def _lost(self, reason: str) -> None:
        if self.closed.done():
            return
        self.closed.set_result(reason)
        self._finish_job("failed", reason)
        self._fail_waiters(reason)

    # ---- health ----------------------------------------------------------------------------
    def _unhealthy(self, reason: str) -> None:
        if self.responsive:
            self.responsive, self.unresponsive_reason = False, reason
            self._on_health(False, reason)

    def _probe(self) -> None:
        """After a timeout: forget what went unanswered (a hung board dropped it, or will answer
        it late, which the resync makes harmless) and ask again with an ``M110``, every
        ``timeout`` until it is answered: the window never stays full of lines nobody answers."""
        self._outstanding.clear()
        self._tickles_out, self._tickle_at = 0, None
        self._commands.appendleft((self.resync(), None, False))
        self._pump()

    def _healthy(self) -> None:
        self.responsive, self.unresponsive_reason = True, None
        self._on_health(True, None)

    # ---- watchdog --------------------------------------------------------------------------
    def stall_after(self) -> float:
        return min(self.timeout / 2, max(0.02, 6 * self._rtt))

    async def _watchdog(self) -> None:
        while self.alive:
            await asyncio.sleep(0.005)
            job = self._job
            if job is not None and job.clock_held and job.clock.room(time.monotonic()):
                job.clock_held = False
                self._pump()
            if not (self._outstanding or self.unsettled):
                continue
            now = time.monotonic()
            quiet = now - self._last_rx
            long_busy = any(e.long and not e.stale for e in self._outstanding)
            stall = self.stall_after()
            limit = self.long_timeout if long_busy else self.timeout
            stuck = now - self._last_progress
            if quiet > limit or stuck > max(limit, self.stall_timeout):
                reason = (f"no answer from the printer for {quiet:.1f} s" if quiet > limit else
                          f"no line accepted for {stuck:.1f} s (the printer only said "
                          f"busy/wait, asked for lines again or answered status polls)")
                self._fail_job(reason)
                self._fail_waiters(reason)
                self._unhealthy(reason)
                self._probe()
                self._last_rx = self._last_progress = now
                continue
            retickle = self._tickle_at is None or (now - self._tickle_at > 4 * stall
                                                   and self._tickles_out < 2)
            if quiet > stall and retickle and (not long_busy or quiet > stall * 50):
                self._tickle()


def _m110_number(command: str) -> int:
    return int(words(command).get("N", 0))
