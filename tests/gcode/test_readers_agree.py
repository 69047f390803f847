"""Random moves spelt every legal way (spaces or none, either case, signs, leading and trailing
zeros, comments, line numbers and checksums) read alike by every reader of G-code: the
tokenizer, the pause/resume state, the streamer's file scan, progress's planned times, the
upload check, verify's parse, a base part's extents and the simulator's own scanner."""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

from c5xd.jobs.gcode_check import check_gcode
from c5xd.link.protocol import checksum
from c5xd.printer.gcode import ModalState, commands
from c5xd.printer.gcode_file import GcodeFile
from c5xd.printer.progress import planned_seconds
from c5xd.sim.firmware import read_command
from kinematics import gcode_words, load_machine
from kinematics.gcode_parse import parse_gcode
from kinematics.placement import NotPlanar, _extrusion

REPO = Path(__file__).resolve().parents[2]
MACHINE = load_machine(REPO / "config" / "e3d-toolchanger.yaml")
LETTERS = "XYZAB"
HEADER = ["G90", "M83"]

# a move: its words as thousandths (exact decimals), X Y Z always (so every reader has a
# position), the rotary axes now and then and mostly at zero (a base part's reader needs them
# there), E and F often
_milli = st.integers(-300_000, 300_000)
_move = st.fixed_dictionaries(
    {"X": _milli, "Y": _milli, "Z": st.integers(0, 200_000)},
    optional={"A": st.sampled_from([0, 0, 0, 5_000, -12_345]), "B": st.sampled_from([0, 90_000]),
              "E": st.integers(-2_000, 5_000), "F": st.integers(1, 9_000_000)})


@st.composite
def _number(draw, milli: int) -> str:
    """``milli`` thousandths, spelt any way a firmware reads the same: +/- sign, leading zeros,
    trailing zeros, ``5.`` and ``.5``."""
    whole, frac = divmod(abs(milli), 1000)
    digits = f"{frac:03d}".rstrip("0")
    if digits:
        frac_text = "." + digits + "0" * draw(st.integers(0, 2))
    else:
        frac_text = draw(st.sampled_from(["", ".", ".0", ".000"]))
    whole_text = "0" * draw(st.integers(0, 2)) + str(whole)
    if whole == 0 and digits and draw(st.booleans()):
        whole_text = ""                                  # .5
    sign = "-" if milli < 0 else draw(st.sampled_from(["", "", "+"]))
    return sign + whole_text + frac_text


@st.composite
def _spelt(draw, move: dict, number: int) -> str:
    gap = st.sampled_from(["", " ", "  ", "\t"])
    parts = [draw(st.sampled_from(["G1", "g1", "G01", "g001"]))]
    for letter, milli in move.items():
        word = draw(st.sampled_from([letter, letter.lower()])) + draw(st.sampled_from(["", " "]))
        parts.append(draw(gap) + word + draw(_number(milli)))
        if draw(st.integers(0, 9)) == 0:
            parts.append(draw(gap) + "(a comment)")
    line = "".join(parts)
    tail = draw(st.sampled_from(["", "", " ; a comment", ";x", " (unclosed", "  "]))
    if draw(st.booleans()):       # a line number and checksum, as a host or a file may carry
        body = f"N{number}" + draw(gap) + line
        return f"{body}*{checksum(body)}" + (tail if tail.startswith(" ;") else "")
    return draw(gap) + line + tail


def _canonical(move: dict) -> str:
    return "G1 " + " ".join(f"{k}{v / 1000:.3f}" for k, v in move.items())


def _placement(text: str):
    try:
        P, at, _, last, moves = _extrusion(text.splitlines(), MACHINE, True, part_only=False)
    except NotPlanar as exc:
        return str(exc)
    return P.tolist(), at.tolist(), last, moves


def _comparable(a: np.ndarray) -> list:
    return np.where(np.isnan(a), None, a).tolist()    # an unknown (NaN) equal to an unknown


def _readings(text: str, folder: Path, name: str) -> dict:
    path = folder / name
    path.write_text(text)
    state, states = ModalState.for_axes(LETTERS), []
    for c in commands(text)[0]:
        state.update(c)
        states.append(dict(state.position))
    moves = parse_gcode(text, tuple(LETTERS))
    return {"modal": states,
            "scan": [c for _, c in GcodeFile.scan(path)].__len__(),
            "progress": planned_seconds(path, MACHINE)[0].tolist(),
            "check": (check_gcode(str(path), name, 1 << 16),
                      check_gcode(str(path), name, 1 << 16, extended=True)),
            "verify": [_comparable(a) for a in (moves.end, moves.e, moves.feed)],
            "placement": _placement(text)}


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(_move, min_size=1, max_size=6).flatmap(
    lambda moves: st.tuples(st.just(moves),
                            st.tuples(*[_spelt(m, k + 1) for k, m in enumerate(moves)]))))
def test_every_reader_reads_every_spelling_of_a_move_alike(case):
    moves, spelt = case
    for move, line in zip(moves, spelt):
        expected = ("G1", {k: v / 1000 for k, v in move.items()})
        assert gcode_words.read(line) == expected, line
        assert read_command(line) == expected, line
    with tempfile.TemporaryDirectory() as tmp:
        plain = _readings("\n".join(HEADER + [_canonical(m) for m in moves]) + "\n",
                          Path(tmp), "plain.gcode")
        other = _readings("\n".join(HEADER + list(spelt)) + "\n", Path(tmp), "spelt.gcode")
    last = moves[-1]
    assert plain["modal"][-1]["X"] == last["X"] / 1000    # the canonical file is read right
    assert plain == other, "\n".join(spelt)
