"""The G-code tokenizer every host-side reader uses (kinematics/gcode_words.py)."""
from __future__ import annotations

import pytest

from kinematics import gcode_words as gw
from tests.gcode.spellings import SPELLINGS


@pytest.mark.parametrize("line,head,words", SPELLINGS, ids=[s[0] or "blank" for s in SPELLINGS])
def test_every_spelling_reads_as_the_corpus_says(line, head, words):
    assert gw.read(line) == (head, words)
    text = gw.clean(line)
    assert (gw.command(text), gw.words(text)) == (head, words)


@pytest.mark.parametrize("raw,text", [
    ("N12 G1 X10*45", "G1 X10"),
    ("N12G1X10*45", "G1X10"),
    ("G1 X10 ; c", "G1 X10"),
    ("G1 (a) X10 (b) Y2", "G1  X10  Y2"),
    ("M117 Hello World  ", "M117 Hello World"),   # the case of a message is kept
    ("%", ""),                                     # a tape marker: nothing to send
    ("N5", ""),
    ("NOZZLE_WIPE", "NOZZLE_WIPE"),                # a name, not a line number
])
def test_clean_leaves_the_command_text_to_send(raw, text):
    assert gw.clean(raw) == text


def test_command_words_are_canonical():
    assert [gw.command(t) for t in ("g01", "G001X1", "G38.2", "G38.20 Z1", "T-1", "T+1", "M 104",
                                    "set_pin PIN=x", "G1.0")] == \
        ["G1", "G1", "G38.2", "G38.2", "T-1", "T1", "M104", "SET_PIN", "G1"]


def test_bare_letters_and_extended_parameters():
    assert gw.letters("G28 X Y") == "XY" and gw.letters("G28") == ""
    assert gw.letters("M117 X marks") == ""
    assert gw.params('SET_FAN_SPEED fan=part SPEED=0.5 NAME="a b"') == \
        {"FAN": "part", "SPEED": "0.5", "NAME": "a b"}
    assert gw.params("SET_KINEMATIC_POSITION X=0 y=1.5") == {"X": "0", "Y": "1.5"}
    assert gw.split("M23 Big File.gcode") == ("M23", "Big File.gcode")


def test_is_command():
    assert gw.is_command("g1x1") and gw.is_command("N3 T0*7") and gw.is_command("m104 s1")
    assert not gw.is_command("; G1") and not gw.is_command("X10") and not gw.is_command("SET_PIN")


@pytest.mark.parametrize("extended", [False, True])
def test_line_patterns_agree_with_the_tokenizer(extended):
    bad, command = gw.line_patterns(extended)

    for line in [s[0] for s in SPELLINGS if s[1][:1] in "GMT" and s[1][1:2] in "-0123456789"
                 or s[1] == ""]:
        assert not bad.search(line.encode()), line
    assert command.search(b"G1X10") and command.search(b"  n5 g 1") and not command.search(b"; G1")
    assert bad.search(b"X10") and bad.search(b"!hello") and bad.search(b"=5")
    assert bool(bad.search(b"TURN_OFF_HEATERS")) is not extended
    assert bool(bad.search(b"SET_PIN PIN=x VALUE=1")) is not extended



def test_odd_spellings_cannot_grow_the_cache_without_bound():
    for k in range(6000):
        gw.command(f"G{'0' * (k % 50)}{k}")
    assert len(gw._heads) <= 4096
