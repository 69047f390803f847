"""Where each command of a G-code file ends, so Klipper's read position in the file
(``virtual_sdcard.file_position``: the byte after the last line it ran) says how many of the
job's commands have run, counted as c5xd counts them everywhere else (``GcodeFile``: the
progress model's table, the job's ``last_line``, the OctoPrint API's figures)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from c5xd.printer.gcode_file import _command, _lines


class CommandIndex:
    def __init__(self, ends: np.ndarray, lines: np.ndarray):
        self.ends, self.lines = ends, lines

    @classmethod
    def scan(cls, path: Path) -> "CommandIndex":
        """One pass over the file (in a thread: a large job is seconds of it)."""
        ends, lines = [], []
        with open(path, "rb") as fh:
            for number, (offset, raw) in enumerate(_lines(fh, 0), 1):
                if _command(raw):
                    ends.append(offset + len(raw) + 1)
                    lines.append(number)
        return cls(np.asarray(ends, dtype=np.int64), np.asarray(lines, dtype=np.int64))

    def __len__(self) -> int:
        return len(self.ends)

    def done_at(self, file_position: int) -> int:
        """Commands whose line Klipper has run, by its read position."""
        return int(np.searchsorted(self.ends, file_position, side="right"))

    def file_line(self, index: int) -> int:
        return int(self.lines[index]) if 0 <= index < len(self.lines) else index + 1
