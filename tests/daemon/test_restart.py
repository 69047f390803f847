"""A job once accepted survives a restart; a job printing when the daemon died comes back failed.

These run the real ``c5xd`` command in a subprocess, stopped with SIGTERM or killed with SIGKILL.
"""
from __future__ import annotations

import pytest
import requests

from .conftest import gcode_bytes


def submit(d, name, n_moves=50):
    resp = d.post("/api/jobs", files={"gcode": (f"{name}.gcode", gcode_bytes(n_moves))})
    assert resp.status_code == 201, resp.text
    return resp.json()["id"]


@pytest.mark.slow
def test_restart_keeps_the_queue(daemon_process):
    d = daemon_process()
    d.post("/api/queue/pause")
    ids = [submit(d, f"part{i}") for i in range(3)]
    order = [ids[2], ids[0], ids[1]]
    resp = requests.put(d.url + "/api/queue/order", json={"jobs": order}, timeout=10)
    assert resp.status_code == 200, resp.text
    assert d.terminate() == 0

    d2 = daemon_process()
    queue = d2.get("/api/queue").json()
    assert [j["id"] for j in queue["jobs"]] == order
    assert queue["state"] == "paused"
    jobs = {j["id"]: j for j in d2.get("/api/jobs").json()["jobs"]}
    assert all(jobs[i]["state"] == "ready" for i in ids)
    assert d2.get(f"/api/jobs/{ids[0]}/files/gcode").content == gcode_bytes()


def test_kill_mid_print_leaves_job_failed_with_reason(daemon_process):
    d = daemon_process()
    d.wait_connected()
    d.post("/api/queue/pause")
    long_job = submit(d, "long", n_moves=20000)
    after = submit(d, "after")
    d.post("/api/queue/start")
    d.wait_state(long_job, "printing")
    line = d.wait_line(51, timeout=30)["job"]["line"]
    d.kill()

    d2 = daemon_process()
    job = d2.get(f"/api/jobs/{long_job}").json()
    assert job["state"] == "failed"
    assert "daemon stopped" in job["reason"] and "not restarted" in job["reason"]
    assert f"of {job['progress']['total_lines']}" in job["reason"]
    recorded = job["progress"]["line"]
    assert recorded >= line and f"line {recorded} of" in job["reason"]
    # the file line named is that command's: 5 header lines (1 a comment) before the moves
    assert f"(G-code file line {recorded + 1})" in job["reason"]
    # the queue holds rather than starting the next job on a half-printed bed
    queue = d2.get("/api/queue").json()
    assert queue["state"] == "paused" and "interrupted" in queue["reason"]
    assert d2.get(f"/api/jobs/{after}").json()["state"] == "ready"


@pytest.mark.slow
def test_kill_mid_slicing_slices_again_after_restart(daemon_process):
    from .conftest import FAST_SETTINGS, conformal_files
    d = daemon_process()
    d.post("/api/queue/pause")
    job = d.post("/api/jobs", files=conformal_files(settings=FAST_SETTINGS)).json()
    d.wait_state(job["id"], "slicing")
    d.kill()

    d2 = daemon_process()
    history = d2.get(f"/api/jobs/{job['id']}/history").json()["history"]
    assert history[0]["state"] in ("queued", "slicing", "ready")
    assert any("slicing restarts" in (h["message"] or "") for h in history)
    job = d2.wait_state(job["id"], ("ready", "failed"), timeout=120)
    assert job["state"] == "ready", job["reason"]
    assert d2.get(job["files"]["gcode"]).status_code == 200


@pytest.mark.slow
def test_sigterm_mid_print_fails_the_job_honestly(daemon_process):
    d = daemon_process()
    d.wait_connected()
    job = submit(d, "long", n_moves=20000)
    d.wait_state(job, "printing")
    assert d.terminate() == 0
    d2 = daemon_process()
    job = d2.get(f"/api/jobs/{job}").json()
    assert job["state"] == "failed" and "not restarted" in job["reason"]
    assert d2.get("/api/queue").json()["state"] == "paused"
