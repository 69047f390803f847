"""What the dashboard asks the daemon for beyond the job API: the heaters' last 10 minutes, kept
by the daemon; when the printer's connection last changed, by the daemon's clock; the machine's
tools, materials and platter; and where a job's part sits on that platter."""
from __future__ import annotations

import time

import numpy as np
import pytest
import requests

from c5xd.printer.heaters import HeaterHistory

from .conftest import FAST_SETTINGS, conformal_files, gcode_bytes, holds_for, wait_until


def test_heater_history_is_the_daemons_own_samples(daemon):
    daemon.wait_connected()
    assert daemon.post("/api/printer/heaters/bed", json={"target": 60}).status_code == 200
    hist = wait_until(lambda: (lambda h: h if len(h["time"]) >= 4 and 60 in h["heaters"]["bed"]["target"]
                               else None)(daemon.get("/api/printer/heaters/history").json()),
                      "four samples, the bed's target 60 among them", 20)
    assert hist["window_s"] == 600 and hist["period_s"] == 2
    steps = np.diff(hist["time"])
    assert (steps > 1.5).all() and (steps < 3.5).all(), steps   # a sample every 2 s
    bed = hist["heaters"]["bed"]
    assert len(bed["actual"]) == len(bed["target"]) == len(hist["time"])
    heated = [a for a, t in zip(bed["actual"], bed["target"]) if t == 60]
    assert abs(heated[-1] - 60) < 3, bed      # the simulator heats fast: at its target
    status = daemon.get("/api/c5xd/printer").json()["heaters"]
    assert set(hist["heaters"]) == set(status)
    # the samples are the status's own numbers (read without the rest of the status)
    assert {n: h["target"][-1] for n, h in hist["heaters"].items()} == \
        {n: h["target"] for n, h in status.items()}
    daemon.post("/api/printer/heaters/bed", json={"target": 0})


def test_heater_history_is_bounded_to_its_window():
    h = HeaterHistory(window=600, period=2)
    for k in range(5000):   # nearly three hours of samples
        h.add(1000.0 + 2 * k, {"T0": {"actual": 20.0 + k, "target": 200.0}})
    out = h.describe(now=1000.0 + 2 * 4999)
    assert len(h.samples) == 301 and len(out["time"]) == 301
    assert out["time"][0] == 1000.0 + 2 * 4699 and out["heaters"]["T0"]["actual"][-1] == 20.0 + 4999


def test_connection_since_is_when_the_link_changed(daemon):
    status = daemon.wait_connected()
    connected_since = status["connection_since"]
    assert connected_since <= time.time()
    # a status poll or two (every 2 s) later: still the same moment
    holds_for(lambda: daemon.get("/api/c5xd/printer").json()["connection_since"] == connected_since,
              "the moment it connected", 2.5)
    before = time.time()
    r = requests.post(daemon.url + "/api/connection", json={"command": "disconnect"}, timeout=10)
    assert r.status_code == 204, r.text
    lost = daemon.get("/api/c5xd/printer").json()
    assert lost["connection"] != "connected" and before - 0.01 <= lost["connection_since"] <= time.time()
    holds_for(lambda: daemon.get("/api/c5xd/printer").json()["connection_since"]
              == lost["connection_since"], "the moment it was lost", 1.0)


def test_machine_tools_materials_and_platter(daemon):
    m = daemon.get("/api/c5xd/machine").json()
    assert [t["name"] for t in m["tools"]][:2] == ["T0", "T1"] and m["conformal_tool"] in [t["name"] for t in m["tools"]]
    assert {"pla-white", "pla-red"} <= set(m["materials"])
    assert m["platter"]["diameter"] == 45.0 and m["platter"]["thickness"] == 6.0


@pytest.mark.slow
def test_placement_of_a_job_on_the_platter(daemon):
    turned = [[0.0, -1.0, 0.0, 3.0], [1.0, 0.0, 0.0, -2.0], [0.0, 0.0, 1.0, 0.0], [0, 0, 0, 1]]
    early = {}
    for how in ("auto", "machine"):
        job = daemon.post("/api/jobs", files=conformal_files(settings={**FAST_SETTINGS, "placement": how})).json()
        # resolved on submission, as the slicer will resolve it, not "unresolved" until sliced
        early[how] = (job, daemon.get(f"/api/jobs/{job['id']}/placement").json())
        assert early[how][1]["resolved"] and early[how][1]["how"] == how, early[how][1]
        assert early[how][1]["platter"]["diameter"] == 45.0
    # the E3D's bed seen from the platter: its centre (150, 100) on its top (z 52) is P's origin
    assert np.allclose(np.array(early["machine"][1]["matrix"])[:3, 3], [-150.0, -100.0, -52.0])
    by_matrix = daemon.post("/api/jobs", files=conformal_files(settings={**FAST_SETTINGS, "placement": turned})).json()
    assert daemon.get(f"/api/jobs/{by_matrix['id']}/placement").json()["matrix"] == turned
    for job, how in ((early["auto"][0], "auto"), (early["machine"][0], "machine"), (by_matrix, "matrix")):
        job = daemon.wait_state(job["id"], ("ready", "printing", "done", "failed"), timeout=240)
        placed = daemon.get(f"/api/jobs/{job['id']}/placement").json()
        assert placed["resolved"] and placed["how"] == how
        if job["state"] == "failed":   # the buzzer 150 mm off the platter may not reach: still placed
            assert how == "machine", job["reason"]
            continue
        assert np.allclose(placed["matrix"], job["report"]["gcode"]["placement"]["matrix"])
        if how in early:   # the slicer placed it where the endpoint said before the slice
            assert np.allclose(early[how][1]["matrix"], placed["matrix"], atol=1e-9)
    plain = daemon.post("/api/jobs", files={"gcode": ("plain.gcode", gcode_bytes())}).json()
    placed = daemon.get(f"/api/jobs/{plain['id']}/placement").json()
    assert placed["how"] == "identity" and np.allclose(placed["matrix"], np.eye(4))
    assert daemon.get("/api/jobs/nope/placement").status_code == 404


def test_a_placement_that_cannot_be_resolved_says_why():
    # in the daemon's worker, as the slicer would: a sphere has no flat face to stand on
    import trimesh

    from c5xd.dashboard.routes import _resolve_placement
    from c5xd.machine.bundled import resolve
    import tempfile
    with tempfile.TemporaryDirectory() as folder:
        mesh = f"{folder}/ball.stl"
        trimesh.creation.icosphere(3, radius=10.0).export(mesh)
        from kinematics import load_machine
        machine = load_machine(str(resolve("e3d-toolchanger")))   # the model, as the daemon sends it
        facts = _resolve_placement(mesh, "mm", "auto", None, machine, None)
        assert "no flat face to stand on" in facts["error"], facts
        assert _resolve_placement(mesh, "mm", "machine", None, machine, None)["how"] == "machine"


def test_the_first_replay_does_not_hold_the_event_loop(daemon):
    # the dashboard's worker process starts with the first paths.json: the submit that forks
    # it runs in a thread (on the loop it held every request for 0.9-1.8 s)
    job = daemon.post("/api/jobs", files={"gcode": ("plain.gcode", gcode_bytes(2000))}).json()
    wait_until(lambda: daemon.get("/healthz").status_code == 200, "the daemon up")
    time.sleep(1.0)
    assert daemon.get(f"/api/jobs/{job['id']}/paths.json").status_code == 200
    time.sleep(0.3)   # the lag watcher's turns (every 0.1 s) after the request: what it measures
    lag = daemon.get("/healthz").json()["loop_lag_ms"]["max"]
    assert lag < 400, f"the event loop was held {lag:.0f} ms"
