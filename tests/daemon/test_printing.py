"""Jobs over HTTP on the simulator: conformal and plain G-code to done, pause/resume/cancel,
queue order, re-slicing on a settings change, export and resubmission, OctoPrint upload."""
from __future__ import annotations

import pytest
import requests

from .conftest import (FAST_SETTINGS, conformal_files, gcode_bytes, holds_for, pause_print,
                       wait_status)


def submit_gcode(d, name, n_moves=50):
    resp = d.post("/api/jobs", files={"gcode": (f"{name}.gcode", gcode_bytes(n_moves))})
    assert resp.status_code == 201, resp.text
    return resp.json()


@pytest.mark.slow
def test_conformal_job_sliced_and_printed(daemon):
    daemon.wait_connected()
    resp = daemon.post("/api/jobs", files=conformal_files())
    assert resp.status_code == 201, resp.text
    job = resp.json()
    assert job["kind"] == "conformal" and job["state"] in ("queued", "slicing")
    job = daemon.wait_state(job["id"], ("printing", "done", "failed"), timeout=120)
    assert job["state"] != "failed", job["reason"]
    assert job["report"]["slicing"]["coverage"] > 0.5
    toolpath = daemon.get(job["files"]["toolpath"]).json()
    assert toolpath["frame"] == "part" and toolpath["paths"]
    gcode = daemon.get(job["files"]["gcode"]).text
    assert "G1" in gcode
    job = daemon.wait_state(job["id"], ("done", "failed"), timeout=180)
    assert job["state"] == "done", job["reason"]
    n_commands = sum(1 for line in gcode.splitlines() if line.split(";")[0].strip())
    assert job["progress"]["line"] == job["progress"]["total_lines"] == n_commands


def test_gcode_job_printed_to_done(daemon):
    daemon.wait_connected()
    job = submit_gcode(daemon, "base", 200)
    job = daemon.wait_state(job["id"], ("done", "failed"))
    assert job["state"] == "done", job["reason"]
    assert job["started"] <= job["finished"]
    states = [h["state"] for h in reversed(daemon.get(f"/api/jobs/{job['id']}/history").json()["history"])]
    assert states == ["ready", "printing", "done"]


def test_pause_resume_cancel(daemon):
    daemon.wait_connected()
    job = submit_gcode(daemon, "long", 20000)
    daemon.wait_state(job["id"], "printing")
    daemon.wait_line(20)   # past the homing, down at the job's Z
    pause_print(daemon)
    assert daemon.get(f"/api/jobs/{job['id']}").json()["state"] == "paused"
    line = daemon.get("/api/c5xd/printer").json()["job"]["line"]
    holds_for(lambda: daemon.get("/api/c5xd/printer").json()["job"]["line"] == line,
              "the paused line", 0.5)   # really held, for a while
    assert daemon.post("/api/printer/pause").status_code == 409
    # lifted clear of anything the platter can swing through: the A axis height plus its reach
    # to the platter's rim and a 50 mm part, plus margin (E3D config: 40 + 12 + 54.8 + 5 mm)
    top = wait_status(daemon, lambda s: s["position"]["Z"] >= 111, "lifted", 10)
    assert top["position"]["Z"] == pytest.approx(40 + 12 + 54.8 + 5, abs=0.1)
    assert daemon.post("/api/printer/resume").status_code == 200
    daemon.wait_state(job["id"], "printing")
    daemon.wait_line(line + 1, timeout=10)
    resp = daemon.post(f"/api/jobs/{job['id']}/cancel")
    assert resp.status_code == 202, resp.text
    job = daemon.wait_state(job["id"], "cancelled")
    assert job["progress"]["line"] < job["progress"]["total_lines"]
    wait_status(daemon, lambda s: s["state"] == "idle", "idle once the stop lines ran", 10)


def test_queue_order_respected(daemon):
    daemon.wait_connected()
    daemon.post("/api/queue/pause")
    ids = [submit_gcode(daemon, f"p{i}", 30)["id"] for i in range(3)]
    order = [ids[1], ids[2], ids[0]]
    assert requests.put(daemon.url + "/api/queue/order", json={"jobs": order}, timeout=10).ok
    daemon.post("/api/queue/start")
    for i in order:
        daemon.wait_state(i, "done")
    started = [daemon.get(f"/api/jobs/{i}").json()["started"] for i in order]
    assert started == sorted(started)


def test_autostart_off_pauses_after_each_job(make_daemon):
    d = make_daemon(**{"queue.autostart": False})
    d.wait_connected()
    a, b = submit_gcode(d, "a")["id"], submit_gcode(d, "b")["id"]
    d.post("/api/queue/start")   # without autostart nothing prints unasked (test_review_then_print)
    d.wait_state(a, "done")
    holds_for(lambda: d.get(f"/api/jobs/{b}").json()["state"] == "ready", "b waiting", 0.3)
    assert d.get("/api/queue").json()["state"] == "paused"
    d.post("/api/queue/start")
    d.wait_state(b, "done")


@pytest.mark.slow
def test_settings_change_reslices_and_export_roundtrip(daemon):
    daemon.post("/api/queue/pause")
    job = daemon.post("/api/jobs", files=conformal_files(settings=FAST_SETTINGS)).json()
    job = daemon.wait_state(job["id"], ("ready", "failed"), timeout=120)
    assert job["state"] == "ready", job["reason"]
    first = daemon.get(job["files"]["gcode"]).text
    resp = daemon.request("PATCH", f"/api/jobs/{job['id']}", json={"settings": {"width": 1.2}})
    assert resp.status_code == 200, resp.text
    assert resp.json()["revision"] == 1 and resp.json()["state"] in ("queued", "slicing")
    job = daemon.wait_state(job["id"], ("ready", "failed"), timeout=120)
    assert job["settings"]["width"] == 1.2 and job["report"]["slicing"]["settings"]["width"] == 1.2
    assert daemon.get(job["files"]["gcode"]).text != first

    bundle = daemon.get(f"/api/jobs/{job['id']}/export")
    assert bundle.headers["Content-Type"] == "application/zip"
    resp = daemon.post("/api/jobs/import", files={"bundle": ("job.zip", bundle.content)})
    assert resp.status_code == 201, resp.text
    again = daemon.wait_state(resp.json()["id"], ("ready", "failed"), timeout=120)
    assert again["id"] != job["id"] and again["settings"] == job["settings"]
    assert daemon.get(again["files"]["mesh"]).content == daemon.get(job["files"]["mesh"]).content
    kept = sorted(p.name for p in (daemon.state_dir / "jobs" / again["id"]).iterdir())
    assert kept == sorted(p.name for p in (daemon.state_dir / "jobs" / job["id"]).iterdir())
    bad = daemon.post("/api/jobs/import", files={"bundle": ("job.zip", b"not a zip")})
    assert bad.status_code == 400 and "not a zip" in bad.json()["error"]["message"]


def test_cancel_while_slicing(daemon):
    daemon.post("/api/queue/pause")
    job = daemon.post("/api/jobs", files=conformal_files()).json()
    daemon.wait_state(job["id"], "slicing", timeout=30)
    resp = daemon.post(f"/api/jobs/{job['id']}/cancel")
    assert resp.status_code == 200 and resp.json()["state"] == "cancelled"
    # the slice it cut short lands nothing later on
    holds_for(lambda: (lambda j: j["state"] == "cancelled" and "gcode" not in j["files"])(
        daemon.get(f"/api/jobs/{job['id']}").json()), "cancelled, without G-code", 0.5)


def test_octoprint_upload_prints(daemon):
    daemon.wait_connected()
    resp = daemon.post("/api/files/local", files={"file": ("from-prusaslicer.gcode", gcode_bytes())},
                       data={"print": "true"})
    assert resp.status_code == 201, resp.text
    body = resp.json()
    assert body["done"] is True and body["files"]["local"]["name"] == "from-prusaslicer.gcode"
    daemon.wait_state(body["job"]["id"], "done")


def test_console(daemon):
    daemon.wait_connected()
    resp = daemon.post("/api/printer/gcode", json={"command": "M114"})
    assert resp.status_code == 200, resp.text
    assert any("X:" in line for line in resp.json()["response"])
    assert daemon.post("/api/printer/gcode", json={"command": 5}).status_code == 400


def test_emergency_stop_then_reconnect(daemon):
    daemon.wait_connected()
    job = submit_gcode(daemon, "long", 20000)
    daemon.wait_state(job["id"], "printing")
    resp = daemon.post("/api/printer/emergency_stop")
    assert resp.status_code == 200, resp.text
    assert resp.json()["state"] == "halted"
    job = daemon.wait_state(job["id"], "failed")
    assert "emergency stop" in job["reason"]
    queue = daemon.get("/api/queue").json()
    assert queue["state"] == "paused" and queue["reason"] == "emergency stop"
    nxt = submit_gcode(daemon, "next")
    assert daemon.get(f"/api/jobs/{nxt['id']}").json()["state"] == "ready"  # nothing starts
    resp = daemon.post("/api/printer/connect")
    assert resp.status_code == 200, resp.text
    assert resp.json()["state"] == "idle"
    daemon.post("/api/queue/start")
    daemon.wait_state(nxt["id"], "done")


def test_lost_port_fails_the_job_and_holds_the_queue(daemon):
    daemon.wait_connected()
    job = submit_gcode(daemon, "long", 20000)
    after = submit_gcode(daemon, "after")
    daemon.wait_state(job["id"], "printing")
    sim = daemon.server.printer.sim
    daemon.server.printer.conn.thread.post(sim.vanish, 1.0)  # the USB cable pulled for a second
    job = daemon.wait_state(job["id"], "failed", timeout=30)
    assert f"of {job['progress']['total_lines']}" in job["reason"]
    queue = daemon.get("/api/queue").json()
    assert queue["state"] == "paused" and job["id"] in queue["reason"]
    daemon.wait_connected(timeout=30)  # the link reopens the port by itself
    holds_for(lambda: daemon.get(f"/api/jobs/{after['id']}").json()["state"] == "ready",
              "the next job waiting", 0.5)   # the held queue starts nothing


@pytest.mark.slow
def test_unreachable_part_fails_with_the_reason(make_daemon, tmp_path):
    # a machine whose cradle tilts only 2 degrees cannot face the buzzer's flanks to the nozzle
    from .conftest import REPO
    text = (REPO / "config" / "e3d-toolchanger.yaml").read_text()
    stiff = tmp_path / "stiff.yaml"
    stiff.write_text(text.replace("min: -95, max: 95", "min: -2, max: 2"))
    d = make_daemon(machine=str(stiff))
    d.post("/api/queue/pause")
    job = d.post("/api/jobs", files=conformal_files(settings=FAST_SETTINGS)).json()
    job = d.wait_state(job["id"], ("ready", "failed"), timeout=120)
    assert job["state"] == "failed" and job["reason"].startswith("slicing failed: ")
    assert "internal error" not in job["reason"] and "gcode" not in job["files"]
    assert d.get("/api/queue").json()["jobs"] == []
