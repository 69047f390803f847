"""G-code text, once (c5xd.printer.gcode): what the printer streams and counts, what the upload check
accepts; and the simulator's own tokeniser, which must read every line as the host does."""
from __future__ import annotations

import pytest

from c5xd.printer.gcode import commands, is_command, words
from c5xd.sim.firmware import parse_words

TEXT = """; a job
G21 ; millimetres

N12 G1 X2*77
(a parenthesised comment)
G1 X1.5 (inline) Y-2 E.25 F1200
M104 T1 S205
T0
"""


def test_commands_drop_comments_old_numbers_and_checksums_and_keep_file_lines():
    cmds, lines = commands(TEXT)
    assert cmds == ["G21", "G1 X2", "G1 X1.5  Y-2 E.25 F1200", "M104 T1 S205", "T0"]
    assert lines == [2, 4, 6, 7, 8]


@pytest.mark.parametrize("line, ok", [("G1 X1", True), ("N5 M105*35", True), ("T1", True),
                                      ("; G1 X1", False), ("(G1 X1)", False), ("GX", False),
                                      ("TURN_OFF_HEATERS", False)])
def test_is_command(line, ok):
    assert is_command(line) is ok


@pytest.mark.parametrize("line", [
    "G1 X12.5 Y-3 Z20 A15 B30 F6000", "G1 X.5 Y-.25 E0.01", "G0 U-30.000 V720.5 F1800",
    "G1 X1.5  Y-2 E.25 F1200", "M104 T1 S205", "M568 P1 S205 R150 A2", "G10 P0 X0 Y0 Z0.05",
    "G38.2 Z-10 F300", "G30 S-1", "M110 N498", "G1 X 1 Y 2", "G1 x1 y2 e0.5",
])
def test_the_simulator_reads_words_as_the_host_does(line):
    assert parse_words(line) == words(line)
