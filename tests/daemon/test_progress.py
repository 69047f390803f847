"""One progress model (c5xd/printer/progress.py): fraction and time left from the G-code's own time
estimate, the same figures in the printer's status, the print_progress events and the job."""
from __future__ import annotations

import json
import threading
import time

import numpy as np
import requests

from c5xd.printer.progress import TABLE, planned_seconds

from .conftest import wait_until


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
    table, marked = planned_seconds(path, "XYZ", "AB")
    assert not marked
    steps = np.diff(np.concatenate([[0.0], table]))
    assert np.allclose(steps, [0, 0, 1, 0.5, 0, 0.5, 0, 1, 0, 2, 0, 1]), steps
    assert abs(table[-1] - 6.0) < 1e-9


def test_m73_marks_shape_the_estimate(tmp_path):
    path = tmp_path / "m73.gcode"
    # the slicer says 10 min, then 1 min left after the first move; planned, both moves are 1 s
    path.write_text("M73 P0 R10\nG1 X10 F600\nM73 P90 R1\nG1 X20\nM73 P100 R0\n")
    table, marked = planned_seconds(path, "XYZ")
    assert marked
    assert abs(table[-1] - 600.0) < 1e-6 and abs(table[2] - 540.0) < 1e-6


def gcode(fast: int, slow: int) -> bytes:
    """Fast lines first, slow ones last: a line-rate estimate is wrong by far near the end."""
    lines = ["G21", "G90", "M83", "G1 X0 Y0 Z52.3 F6000"]   # a first layer on the platter top
    lines += [f"G1 X{(i % 2):.1f} Y0 E0.01 F6000" for i in range(fast)]        # 1 mm at 100 mm/s
    lines += [f"G1 X{(i % 2):.1f} Y5 E0.01 F300" for i in range(slow)]     # ~1 mm at 5 mm/s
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

    def follow():
        with requests.get(d.url + "/api/events?events=print_progress", stream=True, timeout=90) as r:
            for raw in r.iter_lines(decode_unicode=True):
                if raw and raw.startswith("data:"):
                    events.append(json.loads(raw[5:])["data"])
                    if events[-1]["progress"] >= 0.999:
                        return
    threading.Thread(target=follow, daemon=True).start()
    time.sleep(0.3)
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
        time.sleep(0.2)
    done = d.get(f"/api/jobs/{job['id']}").json()
    assert done["state"] == "done"
    finished = done["finished"]    # the daemon's moment, not when this loop next looked
    # 1,000 lines of 0.01 s and 400 of 0.2 s planned: 90 s, 4.5 s on a simulator 20 times faster
    assert planned is not None and 3.0 < planned < 6.0, planned
    assert samples, "no sample with the planned estimate"
    for at, line, fraction, left in samples:
        actual = finished - at
        assert abs(left - actual) < 0.35 * actual + 0.6, (line, fraction, left, actual)
    # most lines are sent in the first moment, yet the fraction follows the time, not the lines
    assert any(line / 1405 - fraction > 0.3 for _, line, fraction, _ in samples), samples
    assert events and all(e["estimate"] in ("lines", "planned") for e in events)
