"""One corpus of spellings, read by the host's tokenizer and, separately, by the simulator's
own scanner: the two parsers are independent on purpose and must agree on every spelling."""
from __future__ import annotations

import pytest

from c5xd.sim.firmware import read_command
from kinematics import gcode_words
from tests.gcode.spellings import SPELLINGS


@pytest.mark.parametrize("line,head,words", SPELLINGS, ids=[s[0] or "blank" for s in SPELLINGS])
def test_host_and_simulator_read_every_spelling_alike(line, head, words):
    assert gcode_words.read(line) == (head, words)
    assert read_command(line) == (head, words)
