"""A probe routine under way shows its progress (GET /api/calibration's running, the
calibration_progress event) and can be stopped: no command after the current one, the probe
lifted clear, nothing stored; no job starts while it runs."""
from __future__ import annotations

import threading
import time

from .conftest import gcode_bytes, wait_until


def test_a_running_calibration_shows_progress_and_stops(make_daemon):
    d = make_daemon(**{"simulator.speed": 5.0, "queue.autostart": False})
    d.wait_connected()
    answer = {}
    t = threading.Thread(target=lambda: answer.setdefault(
        "r", d.post("/api/calibration/run", json={"routine": "b_axis"})), daemon=True)
    t.start()
    running = wait_until(lambda: (d.get("/api/calibration").json()["running"] or {}).get("probes", 0) >= 1 and
                         d.get("/api/calibration").json()["running"], "a probe done", 60)
    assert running["routine"] == "b_axis" and running["commands"] > running["probes"] >= 1
    assert d.post("/api/calibration/run", json={"routine": "b_axis"}).status_code == 409
    # a job asked for meanwhile waits for the routine
    job = d.post("/api/jobs", files={"gcode": ("j.gcode", gcode_bytes()), "print": (None, "true")}).json()
    assert job["state"] == "ready"
    stopped = time.monotonic()
    stop = d.post("/api/calibration/stop")
    assert stop.status_code == 200 and stop.json()["running"]["stopping"] is True
    t.join(60)
    r = answer["r"]
    assert r.status_code == 409 and "stopped by request" in r.json()["error"]["message"], r.text
    listing = d.get("/api/calibration").json()
    assert listing["running"] is None and listing["history"] == []    # nothing stored
    # the probe was lifted clear, straight up, before anything else moved: judged by what
    # the simulated board executed after the stop (its log holds each command's pose before
    # and after, on this process's clock), not by a status poll, which may be older than the
    # probe's last move. The routine's current command when the stop came (the stop's answer
    # names it) still runs to its end; nothing of the routine's after it
    last = stop.json()["running"]["command"]
    after = [e for e in d.server.printer.sim.firmware.log if e.t > stopped]
    ran = [i for i, e in enumerate(after) if e.cmd.strip() == (last or "").strip()]
    after = after[ran[-1] + 1:] if ran else after
    moved = [e for e in after if e.before[:3] != e.after[:3]]
    assert moved, "nothing moved after the stop"
    lift = moved[0]
    assert lift.after[:2] == lift.before[:2] and lift.after[2] >= lift.before[2] + 4.99, \
        (lift.cmd, lift.before[:3], lift.after[:3])
    assert d.wait_state(job["id"], "done", timeout=60)["state"] == "done"  # then it printed
    assert d.post("/api/calibration/stop").status_code == 409            # nothing to stop
