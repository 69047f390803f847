"""Which layer of how many a print is on, from the G-code's own marks: what Klipper's
``print_stats.info`` (``current_layer``, ``total_layer``) says, so Mainsail and Fluidd show
"Layer 3 of 40" rather than a guess from Z (which, for a conformal job, is no layer at all).

The marks, by command index (as ``GcodeFile`` numbers a job's commands; a comment marks the
command after it):

- ``SET_PRINT_STATS_INFO TOTAL_LAYER=<n> CURRENT_LAYER=<k>``: Klipper's own command, which
  OrcaSlicer and the Klipper guides put in the layer-change G-code. Where a file has one, only
  these count, as Klipper counts only these;
- otherwise the comments: c5xd's conformal G-code's ``; layer k of N: surface offset ...``
  (kinematics/gcode.py), Cura's ``;LAYER_COUNT:N`` and ``;LAYER:k`` (0-based; a raft's
  negative layers are not counted), PrusaSlicer's and SuperSlicer's ``;LAYER_CHANGE`` and
  OrcaSlicer's ``; CHANGE_LAYER`` (each one the next layer), with the total where the slicer
  writes one (``; total layers count = N``, ``; total layer number: N``: the lines Moonraker's
  metadata reads its ``layer_count`` from).
"""
from __future__ import annotations

import re

import numpy as np

from kinematics import gcode_words

_C5XD = re.compile(rb"^\s*;\s*layer (\d+) of (\d+):")
_CURA_LAYER = re.compile(rb"^\s*;LAYER:(-?\d+)\s*$")
_CURA_COUNT = re.compile(rb"^\s*;LAYER_COUNT:(\d+)")
_CHANGE = re.compile(rb"^\s*;\s*(?:LAYER_CHANGE|CHANGE_LAYER)\s*$")
_TOTAL = re.compile(rb"^\s*;\s*(?:total layers count = |total layer number: )(\d+)")
UNSET = -1


class LayerMarks:
    """Fed every line of a file in order (``feed``), then ``table()``."""

    def __init__(self):
        self.comments: list[tuple[int, int, int]] = []   # (command index, current, total)
        self.commands: list[tuple[int, int, int]] = []   # SET_PRINT_STATS_INFO's
        self.changes = 0

    def feed(self, index: int, raw: bytes, cmd: str) -> None:
        """``raw`` the line, ``cmd`` its cleaned command ("" for a comment), ``index`` the
        command's index (a comment's: the next command's)."""
        if cmd:
            if cmd[:20].upper().startswith("SET_PRINT_STATS_INFO"):
                words = gcode_words.params(cmd)
                self.commands.append((index, _int(words.get("CURRENT_LAYER")),
                                      _int(words.get("TOTAL_LAYER"))))
            return
        if b";" not in raw or not any(k in raw for k in (b"ayer", b"AYER")):
            return
        if (m := _C5XD.match(raw)) is not None:
            self.comments.append((index, int(m[1]), int(m[2])))
        elif (m := _CURA_LAYER.match(raw)) is not None:
            if int(m[1]) >= 0:
                self.comments.append((index, int(m[1]) + 1, UNSET))
        elif _CHANGE.match(raw):
            self.changes += 1
            self.comments.append((index, self.changes, UNSET))
        elif (m := _CURA_COUNT.match(raw) or _TOTAL.match(raw)) is not None:
            self.comments.append((index, UNSET, int(m[1])))

    def table(self) -> np.ndarray:
        """(marks, 3) int64: command index, then the current and the total layer from there
        on (each carried forward from the mark before; UNSET until one says)."""
        marks = np.array(self.commands or self.comments, dtype=np.int64).reshape(-1, 3)
        for col in (1, 2):
            values = marks[:, col]
            known = np.where(values != UNSET, np.arange(len(values)), -1)
            np.maximum.accumulate(known, out=known)
            marks[:, col] = np.where(known >= 0, values[np.maximum(known, 0)], UNSET)
        return marks


def layer_at(table: np.ndarray, commands_done: int) -> tuple[int | None, int | None]:
    """(current, total) once ``commands_done`` commands have run: the last mark before the
    command under way (None where no mark has said)."""
    at = int(np.searchsorted(table[:, 0], commands_done, side="left")) if len(table) else 0
    if at == 0:
        return None, None
    current, total = (int(v) for v in table[at - 1, 1:])
    return (None if current == UNSET else current), (None if total == UNSET else total)


def _int(value) -> int:
    try:
        return int(float(value)) if value is not None else UNSET
    except ValueError:
        return UNSET
