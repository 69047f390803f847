"""One progress model (c5xd/printer/progress.py): fraction and time left from the G-code's own time
estimate, the same figures in the printer's status, the print_progress events and the job."""
from __future__ import annotations

import json
import threading
import time

import numpy as np
import requests
import yaml

from c5xd.printer.progress import TABLE, planned_seconds
from kinematics import load_machine

from .conftest import REPO, wait_until


def machine(accel: float, jerk: float = 1e9):
    """The default E3D machine (RepRapFirmware), its accelerations and jerks set."""
    raw = yaml.safe_load((REPO / "config" / "e3d-toolchanger.yaml").read_text())
    for name, axis in raw["axes"].items():
        axis.update(max_accel=accel, jerk=jerk, max_speed=1000.0)
    raw["planner"] = {"accel": accel, "travel_accel": accel, "extrude_accel": accel,
                      "extrude_speed": 1000.0, "extrude_jerk": jerk}
    return load_machine(raw)


def test_planned_seconds_of_moves_dwells_and_modes(tmp_path):
    path = tmp_path / "t.gcode"
    path.write_text("\n".join([
        "; comment", "G90", "M83",
        "G1 X10 F600",            # 10 mm at 10 mm/s: 1 s
        "G4 P500",                # 0.5 s
        "G91", "G1 X5",           # relative 5 mm at the same feed: 0.5 s
        "G90", "G1 A90 F5400",    # rotary only: 90° at 90°/s: 1 s
        "G93", "G1 X0 A0 F30",    # inverse time: 1/30 min: 2 s
        "G94", "G1 E2 F120",      # extruder only: 2 mm at 2 mm/s: 1 s
    ]) + "\n")
    # accelerations and jerks so large the feeds are all there is
    table, marked = planned_seconds(path, machine(1e9))
    assert not marked
    steps = np.diff(np.concatenate([[0.0], table]))
    assert np.allclose(steps, [0, 0, 1, 0.5, 0, 0.5, 0, 1, 0, 2, 0, 1], atol=1e-3), steps
    assert abs(table[-1] - 6.0) < 1e-3


def test_planned_seconds_accelerate_and_stop_where_the_firmware_does(tmp_path):
    path = tmp_path / "t.gcode"
    # at 100 mm/s², 10 mm/s takes 0.1 s (0.5 mm) to reach and as long to lose: 1 s + 0.1 s;
    # straight on at the same speed, a junction costs nothing; a dwell stops the head
    path.write_text("G1 X10 F600\nG1 X20\nG4 P0\nG1 X30\nG1 X20\n")
    table, _ = planned_seconds(path, machine(100.0, jerk=0.0))
    steps = np.diff(np.concatenate([[0.0], table]))
    assert np.allclose(steps[:2], [1.05, 1.05], atol=1e-6), steps   # one 20 mm move, in two
    assert steps[2] == 0
    # the reversal at X30 stops the head (jerk 0): two moves from rest to rest
    assert np.allclose(steps[3:], [1.1, 1.1], atol=1e-6), steps


def test_m73_marks_shape_the_estimate(tmp_path):
    path = tmp_path / "m73.gcode"
    # the slicer says 10 min, then 1 min left after the first move; planned, both moves are 1 s
    path.write_text("M73 P0 R10\nG1 X10 F600\nM73 P90 R1\nG1 X20\nM73 P100 R0\n")
    table, marked = planned_seconds(path, machine(1e9))
    assert marked
    assert abs(table[-1] - 600.0) < 1e-6 and abs(table[2] - 540.0) < 1e-6


def gcode(fast: int, slow: int) -> bytes:
    """Fast lines first, slow ones last: a line-rate estimate is wrong by far near the end."""
    lines = ["G21", "G90", "M83", "G1 X0 Y0 Z52.3 F6000"]   # a first layer on the platter top
    # 1 mm at 100 mm/s, straight on (the firmware's jerk would hold 1 mm reversals to 7.5 mm/s)
    lines += [f"G1 X{abs(i % 500 - 250):.1f} Y0 E0.01 F6000" for i in range(fast)]
    lines += [f"G1 X{249 + i % 2:.1f} Y5 E0.01 F300" for i in range(slow)]     # ~1 mm at 5 mm/s
    return ("\n".join(lines + ["M400"]) + "\n").encode()   # done once the moves are


def test_live_figures_agree_and_time_left_is_right(make_daemon):
    speed = 20.0
    d = make_daemon(**{"simulator.speed": speed})
    d.wait_connected()
    # The estimate comes from a worker that the first print starts (seconds on a loaded
    # machine, its forkserver still importing: once only from line 1,334 of 1,405 on, past
    # every sample this test judges). A short print first, its table built, so the one judged
    # has its estimate from its start
    first = d.post("/api/jobs", files={"gcode": ("first.gcode", gcode(10, 0))}).json()
    d.wait_state(first["id"], "done")
    wait_until(lambda: (d.state_dir / "jobs" / first["id"] / TABLE).exists(), "the first table", 60)
    events: list[dict] = []
    subscribed = threading.Event()

    def follow():
        with requests.get(d.url + "/api/events?events=print_progress", stream=True, timeout=90) as r:
            for raw in r.iter_lines(decode_unicode=True):
                if raw == ": connected":   # the daemon's first word once it has subscribed us
                    subscribed.set()
                elif raw and raw.startswith("data:"):
                    events.append(json.loads(raw[5:])["data"])
                    if events[-1]["progress"] >= 0.999:
                        return
    threading.Thread(target=follow, daemon=True).start()
    assert subscribed.wait(30), "the event stream never said it was connected"
    job = d.post("/api/jobs", files={"gcode": ("slow-end.gcode", gcode(1000, 400))}).json()
    d.wait_state(job["id"], "printing")
    planned = None
    samples = []
    while True:
        status = d.get("/api/c5xd/printer").json()["job"]
        mine = d.get(f"/api/jobs/{job['id']}").json()
        if status is None or mine["state"] != "printing":
            break
        if status["estimate"] == "planned":
            planned = status["planned_s"]
            # the printer's status and the job say the same (read a moment apart)
            assert abs(status["progress"] - mine["progress"]["fraction"]) < 0.05, (status, mine["progress"])
            assert status["finish_at"] - time.time() - status["time_left"] < 1.0
            samples.append((time.time(), status["line"], status["progress"], status["time_left"]))
        time.sleep(0.2)   # a sample every 0.2 s of the print: the samples' spacing is the point
    done = d.get(f"/api/jobs/{job['id']}").json()
    assert done["state"] == "done"
    finished = done["finished"]    # the daemon's moment, not when this loop next looked
    # the first move 2.7 s, 1,000 lines of ~0.013 s, 400 of 0.2 s, as RRF plans them (its
    # accelerations and jerk): 97 s, 4.8 s on a simulator 20 times faster
    assert planned is not None and 3.0 < planned < 6.0, planned
    assert samples, "no sample with the planned estimate"
    for at, line, fraction, left in samples:
        actual = finished - at
        assert abs(left - actual) < 0.35 * actual + 0.6, (line, fraction, left, actual)
    # most lines are sent in the first moment, yet the fraction follows the time, not the lines
    assert any(line / 1405 - fraction > 0.3 for _, line, fraction, _ in samples), samples
    assert events and all(e["estimate"] in ("lines", "planned") for e in events)
