"""The pure line protocol: framing, cleaning, and what each firmware answer means."""
import pytest

from c5xd.link.protocol import (History, checksum, clean_line, frame, parse_advanced_ok,
                                parse_response)


def test_frame_carries_the_xor_checksum_marlin_checks():
    assert frame(1, "G28") == "N1 G28*18"
    body, cs = frame(42, "G1 X10.5 Y-3 E0.25").split("*")
    assert int(cs) == checksum(body)


def test_clean_line_drops_comments_old_numbers_and_checksums():
    assert clean_line("G1 X1 ; move") == "G1 X1"
    assert clean_line("  ; only a comment") == ""
    assert clean_line("N12 G1 X2*77") == "G1 X2"
    assert clean_line("G1 (inline) X3") == "G1  X3"
    assert clean_line("M117 Hello") == "M117 Hello"


def test_history_keeps_the_last_lines_only():
    h = History(8)
    for n in range(1, 21):
        h.add(n, f"line {n}")
    assert h.get(12) is None and h.get(13) == "line 13" and h.get(20) == "line 20"


def test_ok_variants():
    assert parse_response("ok").kind == "ok"
    adv = parse_response("ok N123 P15 B3")
    assert adv.fields == {"N": 123, "P": 15, "B": 3}
    assert parse_response("ok 77").fields == {"N": 77}          # Repetier
    temp = parse_response("ok T:210.5 /210.0 B:60.0 /60.0 @:127 B@:0")
    assert temp.kind == "ok" and temp.temperatures == {"T0": (210.5, 210.0), "B": (60.0, 60.0)}
    assert temp.fields == {}


@pytest.mark.parametrize("line", [b"ok N12 P15 B3", b"ok N0 P0 B0\r", b"ok N123456 P15 B15"])
def test_advanced_ok_read_whole_as_parse_response_reads_it(line):
    fast = parse_advanced_ok(line)
    assert fast == parse_response(line.decode())


@pytest.mark.parametrize("line", [b"ok", b"ok 12", b"ok N12 P15 B3 T:210.0 /210.0",
                                  b"ok T:20.0 /0.0 B:21.0 /0.0", b" ok N12 P15 B3",
                                  b"okN12 P15 B3", b"Resend: 12", b"ok N12 P15"])
def test_anything_else_goes_to_the_full_parser(line):
    assert parse_advanced_ok(line) is None


def test_resend_spellings():
    for text in ("Resend: 17", "Resend:17", "rs 17", "rs N17", "resend 17", "Resend:N:17",
                 "rs N17 Expected checksum 67"):       # the last two: Teacup
        r = parse_response(text)
        assert (r.kind, r.line) == ("resend", 17), text


def test_errors_are_classified():
    recoverable = ["Error:checksum mismatch, Last Line: 16",
                   "Error:Line Number is not Last Line Number+1, Last Line: 16",
                   "Error:No Checksum with line number, Last Line: 3",
                   "Error: Bad checksum, expected line 5"]
    fatal = ["Error:Printer halted. kill() called!", "Error:MINTEMP triggered, system stopped!",
             "Error:Thermal Runaway, system stopped! Heater_ID: 0", "!! Heating failed"]
    assert all(parse_response(t).recoverable for t in recoverable)
    assert not any(parse_response(t).recoverable for t in fatal)
    assert all(parse_response(t).kind == "error" for t in recoverable + fatal)


def test_other_kinds():
    assert parse_response("echo:busy: processing").kind == "busy"
    assert parse_response("busy: paused for user").kind == "busy"
    assert parse_response("wait").kind == "wait"
    assert parse_response("start").kind == "start"
    assert parse_response("RepRapFirmware for Duet 3 MB6HC version 3.5.1").kind == "start"
    act = parse_response("// action:pause filament runout")
    assert (act.kind, act.action) == ("action", "pause filament runout")


def test_reports():
    pos = parse_response("X:10.000 Y:-2.500 Z:3.000 A:15.000 B:-90.000 E:1.200 Count X:800 Y:0 Z:0")
    assert pos.position == {"X": 10.0, "Y": -2.5, "Z": 3.0, "A": 15.0, "B": -90.0, "E": 1.2}
    rrf = parse_response("X:1.000 Y:2.000 Z:3.000 E0:0.5 Count 0 0 0 Machine 1.0 2.0 3.0")
    assert rrf.position["E"] == 0.5
    assert parse_response("Bed X: 10.000 Y: 20.000 Z: 1.2345").probe_z == 1.2345
    assert parse_response("G30 S-1: Z probe stopped at height 0.512 mm").probe_z == 0.512
    heating = parse_response("T:180.2 /210.0 B:60.0 /60.0 @:127 B@:0 W:?")
    assert heating.kind == "info" and heating.temperatures["T0"] == (180.2, 210.0)


@pytest.mark.parametrize("line, expected", [
    # Marlin 2 multi-axis, with the stepper counts after "Count" (not positions)
    ("X:10.00 Y:20.00 Z:5.00 A:0.00 B:90.00 E:1.50 Count X:800 Y:1600 Z:2000 A:0 B:7200",
     {"X": 10.0, "Y": 20.0, "Z": 5.0, "A": 0.0, "B": 90.0, "E": 1.5}),
    # Marlin 1.x, no spaces between words
    ("X:1.00Y:2.00Z:3.00E:0.00 Count X: 80.00Y:160.00Z:1200.00",
     {"X": 1.0, "Y": 2.0, "Z": 3.0, "E": 0.0}),
    # OctoPrint's VirtualPrinter, on the ok line, "Count:" with A B C step counts
    ("ok X:0.0 Y:0.0 Z:0.0 E:0.0 Count: A:0 B:0 C:0", {"X": 0.0, "Y": 0.0, "Z": 0.0, "E": 0.0}),
    # RepRapFirmware with U V axes (Open5x), its "C:" prefix and Machine/Bed comp tail
    ("C: X:10.000 Y:20.000 Z:5.000 U:-30.000 V:720.500 E:51.000 E0:51.0 E1:0.0 Count 800 1600 "
     "2000 Machine 10.00 20.00 5.00 Bed comp 0.00",
     {"X": 10.0, "Y": 20.0, "Z": 5.0, "U": -30.0, "V": 720.5, "E": 51.0}),
    # Klipper: X Y Z E only
    ("X:175.000 Y:175.000 Z:42.000 E:0.000", {"X": 175.0, "Y": 175.0, "Z": 42.0, "E": 0.0}),
    # firmware that answers M114 on its ok line
    ("ok X:1.5 Y:2.5 Z:3.5 B:-10.0 C:370.0 E:0", {"X": 1.5, "Y": 2.5, "Z": 3.5, "B": -10.0,
                                                 "C": 370.0, "E": 0.0}),
])
def test_positions_in_every_firmware_form(line, expected):
    r = parse_response(line)
    found = {k: v for k, v in (r.position or {}).items() if len(k) == 1}
    assert found == expected


@pytest.mark.parametrize("line, expected", [
    ("ok T0:210.0 /210.0 T1:25.0 /205.0 B:60.0 /60.0", {"T0": (210.0, 210.0), "T1": (25.0, 205.0),
                                                         "B": (60.0, 60.0)}),       # RRF, 2 tools
    ("T:200.00 /210.00 B:60.00 /60.00 T0:200.00 /210.00 T1:30.00 /0.00 @:0 B@:0",
     {"T0": (200.0, 210.0), "T1": (30.0, 0.0), "B": (60.0, 60.0)}),                 # Marlin
    ("ok B:59.9 /60.0 T0:215.1 /215.0 T1:21.0 /0.0", {"T0": (215.1, 215.0), "T1": (21.0, 0.0),
                                                      "B": (59.9, 60.0)}),          # Klipper
    ("ok T0:21.30/ 0.00 T1:21.30/ 205.00 B:21.30/ 0.00 @:64",
     {"T0": (21.3, 0.0), "T1": (21.3, 205.0), "B": (21.3, 0.0)}),                   # VirtualPrinter
])
def test_every_heater_of_a_multi_tool_printer(line, expected):
    assert parse_response(line).temperatures == expected


def test_heater_targets_a_command_sets():
    from c5xd.link.protocol import targets_set_by
    two, one = {"T0": (20.0, 0.0), "T1": (20.0, 0.0), "B": (20.0, 0.0)}, {"T0": (20.0, 0.0)}
    assert targets_set_by("M104 T1 S0", two) == {"T1": 0.0}
    assert targets_set_by("M109 R150", one) == {"T0": 150.0}      # wait to cool: R
    assert targets_set_by("M104 S200", one) == {"T0": 200.0}      # the one extruder
    assert targets_set_by("M104 S200", two) == {}                 # which one is active: unknown
    assert targets_set_by("M140 S60", two) == {"B": 60.0}
    assert targets_set_by("M190 S60", two) == {"B": 60.0}
    assert targets_set_by("M141 S40", two) == {"C": 40.0}
    assert targets_set_by("M1040 S1", two) == targets_set_by("M104 T1", two) == {}
    assert targets_set_by("G1 X1 S5", two) == {}
