"""Heaters by their configured names: set and off (c5xd/printer/heaters.py), refused while printing,
and the tool in use in the printer's status."""
from __future__ import annotations

from .conftest import gcode_bytes, wait_until


def test_set_and_turn_off_every_heater_by_name(daemon):
    status = daemon.wait_connected()
    names = list(status["heaters"])
    tools = [n for n in names if status["heaters"][n]["tool"] is not None]
    assert "bed" in names and tools, names
    for name, target in ((tools[0], 205), ("bed", 60)):
        r = daemon.post(f"/api/printer/heaters/{name}", json={"target": target})
        assert r.status_code == 200, r.text
        assert r.json()["command"] in (f"M104 T{status['heaters'][name]['tool']} S{target}", f"M140 S{target}")
        wait_until(lambda: daemon.get("/api/c5xd/printer").json()["heaters"][name]["target"] == target,
                 f"{name}'s target to be {target}")
        wait_until(lambda: daemon.get("/api/c5xd/printer").json()["heaters"][name]["actual"] > 25,
                 f"{name} to heat")
        assert daemon.post(f"/api/printer/heaters/{name}", json={"target": 0}).status_code == 200
        wait_until(lambda: daemon.get("/api/c5xd/printer").json()["heaters"][name]["target"] == 0,
                 f"{name} off")


def test_bad_heater_requests_say_what(daemon):
    daemon.wait_connected()
    r = daemon.post("/api/printer/heaters/nozzle9", json={"target": 200})
    assert r.status_code == 404 and "no heater 'nozzle9'" in r.json()["error"]["message"]
    for body in ({"target": -5}, {"target": 900}, {"target": "200"}, {"target": True}, {"temp": 1}):
        r = daemon.post("/api/printer/heaters/bed", json=body)
        assert r.status_code == 400, (body, r.text)
        assert "target" in r.json()["error"]["message"]


def test_refused_while_printing_and_the_tool_in_use_is_shown(daemon):
    daemon.wait_connected()
    r = daemon.post("/api/printer/gcode", json={"command": "T1"})
    assert r.status_code == 200, r.text
    wait_until(lambda: daemon.get("/api/c5xd/printer").json()["tool"] == 1, "tool 1 in use")
    job = daemon.post("/api/jobs", files={"gcode": ("t0.gcode", b"T0\n" + gcode_bytes(20000))}).json()
    daemon.wait_state(job["id"], "printing")
    wait_until(lambda: daemon.get("/api/c5xd/printer").json()["tool"] == 0, "tool 0 in use")
    r = daemon.post("/api/printer/heaters/bed", json={"target": 0})
    assert r.status_code == 409 and "printing" in r.json()["error"]["message"]
    daemon.post(f"/api/jobs/{job['id']}/cancel")
