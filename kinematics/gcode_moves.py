"""A G-code file as the motion planner's input: every command's axis changes, asked-for speed,
dwell, and where the firmware empties its move queue first; and the seconds each command takes
(:func:`command_seconds`: :mod:`kinematics.motion` over those arrays).

One loop over the commands collects the words (``gcode_words``, the one grammar); everything
after is arrays. Modal state as the firmware keeps it: G90/G91, M82/M83 (E; absolute until M83, and relative
under G91), G92, G93/G94, F;
G28 puts the homed axes at their home (``axes.*.home``, else the minimum) and so the travel from
home to the part is planned like any move. A dwell (G4), M400, G28, G92, a heat-and-wait
(M109/M190), a tool change and any command the firmware runs between moves (Klipper's extended
commands, MANUAL_STEPPER registering an axis among them) empty the queue: the move after starts
from rest.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinematics import gcode_words
from kinematics.motion import Limits, limits, plan

MOVES = frozenset({"G0", "G1"})
# commands the firmware runs without waiting for the moves before them to finish
NO_STOP = frozenset({"G90", "G91", "M82", "M83", "G93", "G94", "G20", "G21", "M73", "M117",
                     "M118", "M104", "M140", "M106", "M107", "M220", "M221", "M204", "M205",
                     "TURN_OFF_HEATERS", "SET_DISPLAY_TEXT", "M486", "EXCLUDE_OBJECT_DEFINE",
                     "EXCLUDE_OBJECT_START", "EXCLUDE_OBJECT_END", ""})


@dataclass
class Moves:
    commands: int               # how many commands were read
    command: np.ndarray         # (n,) the command index of each move
    delta: np.ndarray           # (n, columns) axis changes, in Limits.letters order
    speed: np.ndarray           # (n,) F / 60
    inverse: np.ndarray         # (n,) G93 moves' asked-for seconds (NaN elsewhere)
    stop_before: np.ndarray     # (n,) the queue empties before this move
    dwell: np.ndarray           # (commands,) seconds a command waits by itself (G4)


def read_moves(commands, letters: tuple[str, ...], home: dict[str, float]) -> Moves:
    """``commands``: the cleaned command texts, one per command index (what ``GcodeFile``
    numbers). ``letters``: the planner's columns (X, Y, Z, the rotary axes, E last)."""
    col = {L: j for j, L in enumerate(letters)}
    k = len(letters)
    pos = [0.0] * k
    e = col["E"]
    absolute, absolute_e, inverse, feed = True, True, False, 3000.0 / 60.0
    cmd_of, rows, speeds, inv, stops = [], [], [], [], []
    dwell: list[tuple[int, float]] = []
    stop = True
    count = 0
    for text in commands:
        i = count
        count += 1
        word, words = gcode_words.parse(text)
        if word in MOVES:
            if "F" in words and words["F"] > 0:
                feed = words["F"] / 60.0
            row = [0.0] * k
            moved = False
            for L, v in words.items():
                j = col.get(L)
                if j is None:
                    continue
                moved = True
                # E: M82/M83, and relative under G91 whatever M82 said (Klipper, RRF, Marlin)
                target = v if (absolute and (absolute_e or j != e)) else pos[j] + v
                row[j] = target - pos[j]
                pos[j] = target
            if not moved:
                continue
            cmd_of.append(i)
            rows.append(row)
            speeds.append(feed)
            inv.append(1.0 / feed if inverse else np.nan)     # G93: F is 1/minutes
            stops.append(stop)
            stop = False
            continue
        if word in NO_STOP:
            if word in ("G90", "G91"):
                absolute = word == "G90"
            elif word == "M82":
                absolute_e = True
            elif word == "M83":
                absolute_e = False
            elif word in ("G93", "G94"):
                inverse = word == "G93"
            continue
        stop = True
        if word == "G4":
            dwell.append((i, words.get("S", 0.0) + words.get("P", 0.0) / 1000.0))
        elif word == "G28":
            named = [L for L in "XYZ" if L in gcode_words.letters(text)]
            for L in named or "XYZ":
                pos[col[L]] = home.get(L, 0.0)
        elif word == "G92":
            for L, v in words.items():
                if L in col:
                    pos[col[L]] = v
    waits = np.zeros(count)
    for i, s in dwell:
        waits[i] += s
    return Moves(commands=count, command=np.asarray(cmd_of, np.int64),
                 delta=np.asarray(rows, float).reshape(-1, k), speed=np.asarray(speeds, float),
                 inverse=np.asarray(inv, float), stop_before=np.asarray(stops, bool), dwell=waits)


def command_seconds(moves: Moves, lim: Limits) -> tuple[np.ndarray, np.ndarray]:
    """(seconds per command: its moves as the firmware plans them, plus its dwell; seconds per
    move)."""
    t = plan(moves.delta, moves.speed, moves.stop_before, lim, moves.inverse)
    out = moves.dwell.copy()
    np.add.at(out, moves.command, t)
    return out, t


def home_position(machine) -> dict[str, float]:
    """Where G28 leaves X, Y and Z: each axis's ``home``, else its minimum."""
    out = {}
    for name, a in (("X", machine.config.axes.x), ("Y", machine.config.axes.y), ("Z", machine.config.axes.z)):
        out[name] = a.home if a.home is not None else a.min
    return out


def gcode_seconds(commands, machine) -> tuple[np.ndarray, Moves, np.ndarray]:
    """(seconds per command, the moves, seconds per move) of cleaned G-code commands (one per
    index) on ``machine``: what its firmware's planner makes of them."""
    lim = limits(machine)
    moves = read_moves(commands, lim.letters, home_position(machine))
    per, t = command_seconds(moves, lim)
    return per, moves, t
