"""Review, then print: with the default config nothing prints that nobody asked to print.

Each job waits at ``ready`` (its preview and quality report to be read) until it is started by
name, with ``print=true`` on its upload, or by a start of the queue (which prints the next ready
job only); ``queue.autostart: true`` makes the queue print one job after another by itself.
"""
from __future__ import annotations

import pytest

from c5xd.config import ConfigError, load_config

from .conftest import FAST_SETTINGS, conformal_files, gcode_bytes, holds_for


@pytest.fixture
def held(make_daemon):
    d = make_daemon(**{"queue.autostart": False})   # the shipped default
    d.wait_connected()
    return d


def test_the_default_config_holds_jobs():
    assert load_config(None, {}).queue.autostart is False


@pytest.mark.slow
def test_a_sliced_conformal_job_waits_at_ready_until_started(held):
    job = held.post("/api/jobs", files=conformal_files(settings=FAST_SETTINGS)).json()
    job = held.wait_state(job["id"], ("ready", "failed"), timeout=120)
    assert job["state"] == "ready", job["reason"]
    assert job["report"]["slicing"]["coverage"] > 0.9      # there to be read before it prints
    # queue kicks and status polls (every 2 s) for a while: still nothing moves
    holds_for(lambda: held.get(f"/api/jobs/{job['id']}").json()["state"] == "ready", "ready", 2.0)
    status = held.get("/api/c5xd/printer").json()
    assert status["state"] == "idle" and status["job"] is None
    queue = held.get("/api/queue").json()
    assert queue["state"] == "paused" and "autostart is off" in queue["reason"]
    assert [j["id"] for j in queue["jobs"]] == [job["id"]]

    started = held.post(f"/api/jobs/{job['id']}/start")
    assert started.status_code == 200 and started.json()["state"] in ("printing", "paused")
    assert held.wait_state(job["id"], ("done", "failed"), timeout=120)["state"] == "done"


@pytest.mark.slow
def test_print_true_on_the_upload_prints_it_once_sliced(held):
    files = {**conformal_files(settings=FAST_SETTINGS), "print": (None, "true")}
    resp = held.post("/api/jobs", files=files)
    assert resp.status_code == 201, resp.text
    job = resp.json()
    assert job["state"] in ("queued", "slicing") and job["queue_position"] == 0
    done = held.wait_state(job["id"], ("done", "failed", "cancelled"), timeout=180)
    assert done["state"] == "done", done["reason"]
    # a G-code upload with print=true prints at once; without it, it waits
    now = held.post("/api/jobs", files={"gcode": ("now.gcode", gcode_bytes()), "print": (None, "true")})
    assert now.status_code == 201 and now.json()["state"] in ("printing", "done")
    later = held.post("/api/jobs", files={"gcode": ("later.gcode", gcode_bytes())}).json()
    held.wait_state(now.json()["id"], "done")
    holds_for(lambda: held.get(f"/api/jobs/{later['id']}").json()["state"] == "ready",
              "the later job waiting", 1.0)   # the freed printer takes nothing by itself


def test_a_print_part_that_is_not_true_or_false_is_refused(held):
    resp = held.post("/api/jobs", files={"gcode": ("x.gcode", gcode_bytes()), "print": (None, "yes please")})
    assert resp.status_code == 400
    assert "part 'print' must be true or false" in resp.json()["error"]["message"]
    assert held.get("/api/jobs").json()["total"] == 0     # and nothing was accepted


def test_starting_the_queue_prints_the_next_job_only(held):
    a = held.post("/api/jobs", files={"gcode": ("a.gcode", gcode_bytes())}).json()
    b = held.post("/api/jobs", files={"gcode": ("b.gcode", gcode_bytes())}).json()
    holds_for(lambda: {held.get(f"/api/jobs/{j['id']}").json()["state"] for j in (a, b)} == {"ready"},
              "both jobs waiting", 1.0)   # an idle printer takes neither by itself
    assert held.post("/api/queue/start").json()["state"] in ("running", "paused")
    assert held.wait_state(a["id"], "done")["state"] == "done"
    holds_for(lambda: held.get(f"/api/jobs/{b['id']}").json()["state"] == "ready",
              "the next job waiting", 1.0)   # the queue's start was for one job
    assert held.get("/api/queue").json()["state"] == "paused"
    # started by name while another prints: it prints next, once the printer is free
    c = held.post("/api/jobs", files={"gcode": ("c.gcode", gcode_bytes(3000))}).json()
    held.post(f"/api/jobs/{c['id']}/start")
    held.post(f"/api/jobs/{b['id']}/start")
    assert held.wait_state(b["id"], "done", timeout=120)["state"] == "done"
    jobs = {j: held.get(f"/api/jobs/{j}").json() for j in (b["id"], c["id"])}
    assert jobs[c["id"]]["state"] == "done" and jobs[c["id"]]["started"] < jobs[b["id"]]["started"]


def test_autostart_prints_one_job_after_another(make_daemon):
    d = make_daemon(**{"queue.autostart": True})
    d.wait_connected()
    ids = [d.post("/api/jobs", files={"gcode": (f"{n}.gcode", gcode_bytes())}).json()["id"]
           for n in range(2)]
    for job_id in ids:
        assert d.wait_state(job_id, "done")["state"] == "done"


@pytest.mark.parametrize("value", ["1", "'yes'", "sometimes"])
def test_autostart_must_be_true_or_false_in_the_config(tmp_path, value):
    path = tmp_path / "c5xd.yaml"
    path.write_text(f"queue:\n  autostart: {value}\n")
    with pytest.raises(ConfigError, match=r"queue\.autostart"):
        load_config(path)
