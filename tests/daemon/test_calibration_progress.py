"""A probe routine under way shows its progress (GET /api/calibration's running, the
calibration_progress event) and can be stopped: no command after the current one, the probe
lifted clear, nothing stored; no job starts while it runs."""
from __future__ import annotations

import json
import threading
import time

import requests

from .conftest import gcode_bytes, wait_until


def test_a_running_calibration_shows_progress_and_stops(make_daemon):
    d = make_daemon(**{"simulator.speed": 5.0, "queue.autostart": False})
    d.wait_connected()
    answer, console = {}, []

    def follow():
        with requests.get(d.url + "/api/events?events=console", stream=True, timeout=90) as r:
            for raw in r.iter_lines(decode_unicode=True):
                if raw and raw.startswith("data:"):
                    console.append({**json.loads(raw[5:])["data"], "at": time.monotonic()})
    threading.Thread(target=follow, daemon=True).start()
    time.sleep(0.3)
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
    probing_z = d.get("/api/c5xd/printer").json()["position"]["Z"]
    stopped = time.monotonic()
    stop = d.post("/api/calibration/stop")
    assert stop.status_code == 200 and stop.json()["running"]["stopping"] is True
    t.join(60)
    r = answer["r"]
    assert r.status_code == 409 and "stopped by request" in r.json()["error"]["message"], r.text
    listing = d.get("/api/calibration").json()
    assert listing["running"] is None and listing["history"] == []    # nothing stored
    # the probe was lifted clear (straight up) before anything else
    # the probe was lifted clear, straight up, before anything else moved (the console feed
    # shows the daemon's commands after the stop, the print's only after them)
    sent = [e for e in console if e["direction"] == "send"]
    after = [e["line"] for e in sent if e["at"] > stopped]
    lifts = [float(w[1:].split("*")[0]) for line in after for w in line.split()
             if line.split()[1:2] == ["G0"] and w.startswith("Z")]
    assert lifts and lifts[0] >= probing_z + 4.99, (probing_z, after[:6])
    assert d.wait_state(job["id"], "done", timeout=60)["state"] == "done"  # then it printed
    assert d.post("/api/calibration/stop").status_code == 409            # nothing to stop
