"""The pure line protocol: framing, cleaning, and what each firmware answer means."""
from c5xd.link.protocol import History, checksum, clean_line, frame, parse_response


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
