"""G28 leaves the head where the machine file says (each axis's ``home``, else its minimum), on
the simulated board as in the host's planner. When the two disagreed (the board homed Z to its
top, the planner took it to the bottom), the first move after homing ran three times longer on
the board than planned: the host sent the moves behind it as if it were over, the board's
planner filled, and its silence failed a real-time print ("no answer from the printer")."""
from __future__ import annotations

import re

from .conftest import REPO


def _homed_z(d) -> float:
    """Z as the board reports it (M114) once G28 is done."""
    d.wait_connected()
    r = d.post("/api/printer/gcode", json={"command": "G28\nM114"})
    assert r.status_code == 200, r.text
    found = re.search(r"Z:(-?[\d.]+)", " ".join(r.json()["response"]))
    assert found, r.json()
    return float(found.group(1))


def test_the_first_move_after_homing_takes_the_time_planned_for_it(make_daemon):
    # the default machine (E3D) states no home: G28 leaves Z at its minimum, 0
    d = make_daemon(**{"simulator.speed": 1.0, "printer.timeout": 4.0})
    assert _homed_z(d) == 0.0
    # a job at the machine's own speed: down from home to the platter (3 s at 20 mm/s), then
    # 120 short moves the host sends while that one runs
    lines = ["G28", "G90", "M83", "G1 Z60 F1200"]
    lines += [f"G1 X{150 + (i % 2) * 10} Y{100 + i * 0.1:.1f} E0.05 F6000" for i in range(120)]
    job = d.post("/api/jobs", files={"gcode": ("home.gcode", "\n".join(lines) + "\n")}).json()
    done = d.wait_state(job["id"], ("done", "failed"), timeout=90)
    assert done["state"] == "done", done.get("error")


def test_g28_leaves_z_where_the_machine_file_homes_it(make_daemon, tmp_path):
    machine = tmp_path / "machine.yaml"
    text = (REPO / "config" / "e3d-toolchanger.yaml").read_text()
    z = "  z: {letter: Z, min: 0, max: 250, max_speed: 20}"
    assert z in text
    machine.write_text(text.replace(z, "  z: {letter: Z, min: 0, max: 250, max_speed: 20, home: 250}"))
    d = make_daemon(**{"machine": str(machine), "queue.autostart": False})
    assert _homed_z(d) == 250.0
