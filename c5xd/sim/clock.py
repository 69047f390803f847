"""The simulated board's motion clock: how long each move takes, by the machine firmware's
planner (kinematics/motion.py), so a simulated print lasts what the real one would (divided by
``sim_speed``).

A board plans a move only once it knows some of the moves after it (its look-ahead), so the
clock holds back the last ``LOOK`` moves it was given and times the ones before them, in one
planner pass over a window: ``CONTEXT`` moves already timed (whose direction and speed the next
junction depends on), then the held ones. A dwell, M400, homing or anything the firmware waits
for empties it, and so does a lull in the lines (``Firmware.idle``: a starved board runs what it
holds): the held moves are timed ending at rest, and the next move starts from rest.
The held moves are moves the board has answered, so they sit in its planner slots
(``c5xd.sim.firmware.PLANNER_SLOTS``, 16): at most ``2 * LOOK - 1`` are held, so the board never
answers more moves ahead than a real one, and a move's look-ahead is the 8 to 15 moves after it,
as a 16-block planner's is (on a job of very short moves that is slower than planning the whole
file: a real board's small buffer is too). Timing ``LOOK`` at a time costs ~0.2 ms a move (one
planner pass is ~2.5 ms whatever its length, on this shared machine; with ``LOOK`` 32 it was
~0.06 ms, but the board then answered up to 79 moves ahead).
"""
from __future__ import annotations

import numpy as np

from kinematics.motion import Limits, plan

LOOK = 8      # 2 * LOOK - 1 moves held at most: within the board's 16 planner slots
CONTEXT = 8


class MotionClock:
    def __init__(self, limits: Limits, letters: str):
        self.limits = limits
        # the board's position keys (its letters, then E) as the planner's columns
        order = {L: j for j, L in enumerate(letters + "E")}
        self._columns = [order[L] for L in limits.letters]
        self.reset()

    def reset(self) -> None:
        self._rows: list[list[float]] = []
        self._speed: list[float] = []
        self._inverse: list[float] = []
        self._timed = 0              # of the rows, how many lead (the context, already timed)

    @property
    def held(self) -> int:
        """Moves given and not yet timed (each fills one of the board's planner slots)."""
        return len(self._rows) - self._timed

    def add(self, old: tuple, new: tuple, feed_per_s: float, inverse_s: float | None) -> list[float]:
        """A move from pose ``old`` to ``new`` (the board's letters then E); the durations of
        the moves this makes final, oldest first."""
        delta = [new[j] - old[j] for j in self._columns]
        self._rows.append(delta)
        self._speed.append(feed_per_s)
        self._inverse.append(np.nan if inverse_s is None else inverse_s)
        if len(self._rows) - self._timed < 2 * LOOK:
            return []
        return self._time(len(self._rows) - LOOK, stop=False)

    def flush(self) -> list[float]:
        """The firmware empties its queue: every held move timed, ending at rest."""
        out = self._time(len(self._rows), stop=True) if len(self._rows) > self._timed else []
        self.reset()
        return out

    def _time(self, upto: int, stop: bool) -> list[float]:
        n = len(self._rows)
        starts = np.zeros(n, bool)
        starts[0] = True
        t = plan(np.asarray(self._rows, float), np.asarray(self._speed, float), starts,
                 self.limits, np.asarray(self._inverse, float))
        out = t[self._timed:upto].tolist()
        # keep CONTEXT timed moves before the ones still held
        keep = max(upto - CONTEXT, 0)
        self._rows, self._speed, self._inverse = self._rows[keep:], self._speed[keep:], self._inverse[keep:]
        self._timed = upto - keep
        return out
