"""G-code text (c5xd.printer.gcode, read by kinematics.gcode_words): what the printer streams and
counts, what the upload check accepts; and the simulator, whose own reader moves a compact file
as it moves a spaced one."""
from __future__ import annotations

import asyncio
import time

import pytest

from c5xd.link import PrinterLink
from c5xd.printer.gcode import commands, is_command
from c5xd.sim import start_simulator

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


def test_the_simulator_moves_a_compact_file_as_it_moves_the_spaced_one():
    """The same moves spelt both ways take the simulated machine to the same poses in the same
    time (its own reader is held to the host's spellings in tests/gcode/spellings.py)."""
    spaced = ["G90", "M83"] + [f"G1 X{10 * (i % 2)} Y{i % 3} Z5 A{i % 4} E0.01 F3000"
                               for i in range(60)]     # 10 mm at 50 mm/s: 12 s, 0.6 s at 20x

    async def run(lines):
        sim = await start_simulator("rrf", sim_speed=20.0)
        link = PrinterLink(sim.port)
        await link.connect()
        t = time.monotonic()
        result = await link.stream(lines)
        took = time.monotonic() - t
        await link.close()
        await sim.close()
        return result, took, [e.after for e in sim.log if e.n is not None and e.cmd in lines]

    plain, t_plain, poses = asyncio.run(run(spaced))
    squeezed, t_squeezed, squeezed_poses = asyncio.run(run([c.replace(" ", "") for c in spaced]))
    assert plain.state == squeezed.state == "done"
    assert squeezed_poses == poses and len(poses) == len(spaced)
    assert t_plain > 0.5 and t_squeezed > 0.7 * t_plain, (t_plain, t_squeezed)
