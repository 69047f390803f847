"""One corpus of spellings, read by the host's tokenizer and, separately, by the simulator's
own scanner: the two parsers are independent on purpose and must agree on every spelling."""
from __future__ import annotations

import pytest

from c5xd.link.protocol import targets_set_by
from c5xd.printer.gcode import ModalState, clean_line
from c5xd.sim.firmware import read_command
from kinematics import gcode_words
from tests.gcode.spellings import SPELLINGS


@pytest.mark.parametrize("line,head,words", SPELLINGS, ids=[s[0] or "blank" for s in SPELLINGS])
def test_host_and_simulator_read_every_spelling_alike(line, head, words):
    assert gcode_words.read(line) == (head, words)
    assert read_command(line) == (head, words)


MOVES = [s for s in SPELLINGS if s[1] in ("G0", "G1")]


@pytest.mark.parametrize("line,head,words", MOVES, ids=[s[0] for s in MOVES])
def test_the_pause_state_takes_every_spelling_of_a_move(line, head, words):
    state = ModalState.for_axes("XYZ" + "".join(L for L in "ABCUVW" if L in words))
    state.update(clean_line(line))
    assert state.position == {axis: words.get(axis) for axis in state.position}
    assert state.feed == words.get("F")
    # the console feed's own read of F (the status's commanded feed)
    assert gcode_words.feed(clean_line(line)) == words.get("F")


def test_homing_one_axis_forgets_that_axis_alone():
    state = ModalState.for_axes("XYZAB")
    state.update("G1X10Y20Z30A1B2")
    state.update("G28 X")
    assert state.position == {"X": None, "Y": 20.0, "Z": 30.0, "A": 1.0, "B": 2.0, "E": None}
    state.update("G28")
    assert [state.position[a] for a in "XYZAB"] == [None, None, None, 1.0, 2.0]


@pytest.mark.parametrize("line,targets", [
    ("M104 S200 T1", {"T1": 200.0}), ("M104S200T1", {"T1": 200.0}), ("m109 t1 r150", {"T1": 150.0}),
    ("M140S60", {"B": 60.0}), ("N7 M190 S55*12", {"B": 55.0}), ("M117 M104 S200", {}),
])
def test_heater_targets_are_read_from_every_spelling(line, targets):
    assert targets_set_by(line, {"T0": (20.0, 0.0), "T1": (20.0, 0.0)}) == targets
