"""How far ahead of the machine a job's sent moves reach, in planned motion time.

A firmware answers ``ok`` to a move once it is *planned*, not done: behind the host's window of
unanswered lines sits the firmware's planner (Marlin's 16 blocks, RepRapFirmware's queue), and a
pause can only stop after all of it. Counting lines bounds that by count alone: 20 moves of 6 s
each made a pause wait 113.6 s. So the streamer also keeps the planned time of what it sent
ahead of the machine under ``ahead`` seconds (the idea of Klipper's ``buffer_time_high``):

* each job line sent moves ``until`` (when the sent moves end, by the clock) to
  ``max(until, now) + its planned seconds``; no job line goes out while ``until - now`` is
  ``ahead`` or more, so what a pause waits for is at most ``ahead`` plus the longest move;
* the answer to a blocking command (G28, M400, G4, M109, ...: the firmware answers it once it
  is done) means nothing after it has started yet: ``until`` is at least ``now`` plus the
  planned time of what was sent after it (homing, heating and probing take time the plan
  cannot know);
* an ``ok`` for command ``k`` means the firmware planned it, and a planner of ``planner``
  moves holds none from before ``k - planner``: ``until`` is never later than ``now`` plus the
  planned time of the commands after that, so an estimate that runs long cannot starve the
  machine for ever (an estimate that runs short lets more out: then the count bounds it, as
  before).

``cumulative`` is the job's planned machine seconds at the end of each command, indexed as the
streamer numbers the job's commands (``c5xd.printer.progress.planned_timetable``). The print
starts with its first commands' times (read in a thread, a fraction of a second) and the whole
job's replaces them once a worker has built it (``load``); past what is loaded, commands count
no time and the window alone bounds what is in flight.
"""
from __future__ import annotations

import numpy as np


class MotionClock:
    def __init__(self, cumulative: np.ndarray | None, ahead: float, planner: int):
        self.cum: np.ndarray | None = None
        self.ahead = float(ahead)
        self.planner = int(planner)
        self.until = 0.0            # time.monotonic() at which the moves sent so far end
        if cumulative is not None:
            self.load(cumulative)

    def load(self, cumulative: np.ndarray) -> None:
        """The planned times, once built (one attribute set: the link thread reads it)."""
        self.cum = np.asarray(cumulative, dtype=np.float64)

    def _span(self, first: int, end: int) -> float:
        """Planned seconds of commands ``first .. end - 1``."""
        cum = self.cum
        if cum is None:
            return 0.0
        end = min(end, len(cum))    # only the head of the job is planned yet: the rest counts 0
        if end <= first:
            return 0.0
        return float(cum[end - 1] - (cum[first - 1] if first > 0 else 0.0))

    def room(self, now: float) -> bool:
        return self.cum is None or self.until - now < self.ahead

    def fits(self, first: int, end: int, now: float) -> bool:
        """Commands ``first .. end - 1`` may all go now: the last of them still finds room."""
        return max(self.until, now) + self._span(first, end - 1) - now < self.ahead

    def sent(self, first: int, end: int, now: float) -> None:
        self.until = max(self.until, now) + self._span(first, end)

    def synced(self, after: int, sent: int, now: float) -> None:
        """A blocking command (G28, M400, G4, M109, ...) before command ``after`` was answered
        now: nothing after it started earlier, so the moves sent end no sooner than
        ``now`` plus their planned time (homing and heating have no planned time here)."""
        bound = now + self._span(after, sent)
        if bound > self.until:
            self.until = bound

    def acked(self, acked: int, sent: int, now: float) -> None:
        """``acked`` commands answered, ``sent`` sent: the planner holds none before
        ``acked - planner``."""
        done = acked - self.planner
        if done > 0:
            bound = now + self._span(done, sent)
            if bound < self.until:
                self.until = bound
