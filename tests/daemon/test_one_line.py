"""One line is one line: a lone carriage return inside a line ends it for Marlin and
RepRapFirmware, so the text after it would reach the firmware unchecked (and a checksum computed
over both would land on the wrong line). Every door refuses it, naming the line; a CRLF line end
is a line end."""
from __future__ import annotations

import pytest

from c5xd.link.protocol import frame

from .conftest import gcode_bytes

SMUGGLED = "G1 X10 Y10 F3000\rHELLO_NOT_GCODE"


def test_the_console_doors_refuse_a_lone_carriage_return(daemon):
    daemon.wait_connected()
    for path, body, line in (
            ("/api/printer/command", {"command": SMUGGLED}, "line 1"),
            ("/api/printer/command", {"commands": ["G28", SMUGGLED]}, "line 2"),
            ("/api/printer/gcode", {"command": "G28\n" + SMUGGLED}, "line 2"),
            ("/api/printer/gcode", {"command": "M117 a\x00b"}, "line 1")):
        resp = daemon.post(path, json=body)
        assert resp.status_code == 400, (path, body, resp.status_code, resp.text)
        assert line in resp.text, resp.text
    resp = daemon.post("/api/printer/gcode", json={"command": "G28\r\nG1 X10 Y10 F3000\r\n"})
    assert resp.status_code == 200, resp.text
    assert resp.json()["command"] == ["G28", "G1 X10 Y10 F3000"]
    assert daemon.post("/api/printer/command",
                       json={"commands": ["G28\r", "M400"]}).status_code == 204


def test_an_uploaded_file_with_a_lone_carriage_return_is_refused(daemon):
    text = gcode_bytes().replace(b"M400\n", b"M400\n" + SMUGGLED.encode() + b"\n")
    where = text.count(b"\n", 0, text.index(b"HELLO")) + 1
    for resp in (daemon.post("/api/jobs", files={"gcode": ("cr.gcode", text)}),
                 daemon.post("/api/files/local", files={"file": ("cr.gcode", text)})):
        assert resp.status_code == 400, resp.text
        assert f"line {where}" in resp.text and "carriage return" in resp.text, resp.text
    crlf = gcode_bytes().replace(b"\n", b"\r\n")   # a file saved on Windows
    assert daemon.post("/api/jobs", files={"gcode": ("crlf.gcode", crlf)}).status_code == 201


def test_a_numbered_line_never_holds_a_line_break():
    assert frame(7, "G1 X1") == "N7 G1 X1*" + frame(7, "G1 X1").split("*")[1]
    for bad in (SMUGGLED, "G1 X1\nG1 X2"):
        with pytest.raises(ValueError):
            frame(77, bad)
