"""The spellings of G-code every reader must read alike: the host's tokenizer
(``kinematics.gcode_words``) and the simulator's own scanner (``c5xd.sim.firmware``), which is
kept separate on purpose. Each entry: a line as a file or a user may write it, the command word
it names (canonical: upper case, no leading zeros) and the words it carries.

The grammar (``kinematics/README.md``): spaces between words are optional, letters either
case, numbers ``5 -5 +5 5. .5`` with no exponent (``X1e3`` is ``X1 E3``, as Marlin and Klipper
read it), ``;`` and ``( … )`` comments, an ``N`` line number and a ``*`` checksum dropped;
string commands (``M117``, ``M23`` …) and Klipper's extended commands have no letter words.
"""
from __future__ import annotations

MOVE = {"X": 10.0, "Y": 20.0}

SPELLINGS: list[tuple[str, str, dict[str, float]]] = [
    ("G1 X10 Y20", "G1", MOVE),
    ("G1X10Y20", "G1", MOVE),
    ("g1 x10 y20", "G1", MOVE),
    ("G01 X10.0 Y20.000", "G1", MOVE),
    ("G1 X010 Y020.", "G1", MOVE),
    ("G1 X+10 Y+20", "G1", MOVE),
    ("G1X+10Y+20", "G1", MOVE),
    ("G1 X 10 Y 20", "G1", MOVE),
    ("G1\tX10\tY20", "G1", MOVE),
    ("  G1 X10 Y20  ", "G1", MOVE),
    ("G1 X10 Y20 ; to the corner", "G1", MOVE),
    ("G1 X10 Y20;to the corner", "G1", MOVE),
    ("G1 (to the corner) X10 Y20", "G1", MOVE),
    ("G1 X10 Y20 (to the corner", "G1", MOVE),
    ("N12 G1 X10 Y20*45", "G1", MOVE),
    ("N12G1X10Y20*45", "G1", MOVE),
    ("n12 g1 x10 y20 *45", "G1", MOVE),
    ("G1 X.5 Y-.5 Z-0.25", "G1", {"X": 0.5, "Y": -0.5, "Z": -0.25}),
    ("G1 X5. Y-5.", "G1", {"X": 5.0, "Y": -5.0}),
    ("G1 X1e3", "G1", {"X": 1.0, "E": 3.0}),
    ("G1X1E3", "G1", {"X": 1.0, "E": 3.0}),
    ("G1 E-1.5 F2400", "G1", {"E": -1.5, "F": 2400.0}),
    ("G1 X10 X20", "G1", {"X": 20.0}),
    ("G0 Z5 A-48.365 B88.009 F7200.0", "G0", {"Z": 5.0, "A": -48.365, "B": 88.009, "F": 7200.0}),
    ("G1 X12.5 Y-3 Z20 A15 B30 F6000", "G1",
     {"X": 12.5, "Y": -3.0, "Z": 20.0, "A": 15.0, "B": 30.0, "F": 6000.0}),
    ("G0 U-30.000 V720.5 F1800", "G0", {"U": -30.0, "V": 720.5, "F": 1800.0}),
    ("G1 X1.5 (inline) Y-2 E.25 F1200", "G1", {"X": 1.5, "Y": -2.0, "E": 0.25, "F": 1200.0}),
    ("G1 x1 y2 e0.5", "G1", {"X": 1.0, "Y": 2.0, "E": 0.5}),
    ("M568 P1 S205 R150 A2", "M568", {"P": 1.0, "S": 205.0, "R": 150.0, "A": 2.0}),
    ("G10 P0 X0 Y0 Z0.05", "G10", {"P": 0.0, "X": 0.0, "Y": 0.0, "Z": 0.05}),
    ("G30 S-1", "G30", {"S": -1.0}),
    ("M110 N498", "M110", {"N": 498.0}),
    ("G38.2 Z-10 F100", "G38.2", {"Z": -10.0, "F": 100.0}),
    ("G28", "G28", {}),
    ("G28 X Y", "G28", {}),
    ("G28 X0 Y0", "G28", {"X": 0.0, "Y": 0.0}),
    ("G92 E0", "G92", {"E": 0.0}),
    ("M104 S205 T1", "M104", {"S": 205.0, "T": 1.0}),
    ("M104S205T1", "M104", {"S": 205.0, "T": 1.0}),
    ("m140 s60", "M140", {"S": 60.0}),
    ("M83", "M83", {}),
    ("T1", "T1", {}),
    ("T-1", "T-1", {}),
    ("M117 Hello X10 Y20", "M117", {}),
    ("M117 moving; a comment", "M117", {}),
    ("M23 x10.gcode", "M23", {}),
    ("SET_VELOCITY_LIMIT VELOCITY=100 ACCEL=2000", "SET_VELOCITY_LIMIT", {}),
    ("set_fan_speed FAN=part SPEED=0.5", "SET_FAN_SPEED", {}),
    ("TURN_OFF_HEATERS", "TURN_OFF_HEATERS", {}),
    ("; only a comment", "", {}),
    ("(only a comment)", "", {}),
    ("", "", {}),
    ("   ", "", {}),
]
