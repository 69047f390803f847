"""Changes that meet across an await: each decision is taken on the state as it is when it is
written, never on a copy read before the wait.

Each test widens the race's window with real traffic (a request body held open, a long console
command, a big upload's check) so the other change lands inside it, over HTTP on the real daemon.
"""
from __future__ import annotations

import json
import threading
import time

import requests

from .conftest import FAST_SETTINGS, conformal_files, gcode_bytes, wait_until

# the daemon's loop has taken a request's headers (and run its handler up to the body) by now:
# there is nothing a client can observe of it, so this is a settle time, not a wait for a result
HEADERS_SETTLE_S = 0.3


def submit_gcode(d, name, n_moves=50):
    resp = d.post("/api/jobs", files={"gcode": (f"{name}.gcode", gcode_bytes(n_moves))})
    assert resp.status_code == 201, resp.text
    return resp.json()


class HeldRequest:
    """A JSON request whose body is sent in two halves: the second only on ``release()``. The
    daemon reads the headers (and runs the handler's first steps) before the body is complete."""

    def __init__(self, method: str, url: str, body: dict):
        text = json.dumps(body).encode()
        self._halves = (text[: len(text) // 2], text[len(text) // 2:])
        self._go = threading.Event()
        self.response: requests.Response | None = None
        self._thread = threading.Thread(target=self._send, args=(method, url), daemon=True)
        self._thread.start()

    def _body(self):
        yield self._halves[0]
        self._go.wait(60)
        yield self._halves[1]

    def _send(self, method, url):
        self.response = requests.request(method, url, data=self._body(), timeout=120,
                                         headers={"Content-Type": "application/json"})

    def release(self) -> requests.Response:
        self._go.set()
        self._thread.join(120)
        assert self.response is not None, "the held request got no answer"
        return self.response


def test_a_reorder_made_while_a_job_slices_stays_when_it_is_ready(make_daemon):
    d = make_daemon(**{"queue.autostart": False})
    a = d.post("/api/jobs", files=conformal_files(settings=FAST_SETTINGS)).json()["id"]
    b, c = submit_gcode(d, "b")["id"], submit_gcode(d, "c")["id"]
    d.wait_state(a, "slicing", timeout=60)
    resp = d.request("PUT", "/api/queue/order", json={"jobs": [b, c]})
    assert resp.status_code == 200, resp.text
    assert [j["id"] for j in resp.json()["jobs"]] == [b, c, a]
    job = d.wait_state(a, ("ready", "failed"), timeout=180)
    assert job["state"] == "ready", job["reason"]
    assert [j["id"] for j in d.get("/api/queue").json()["jobs"]] == [b, c, a]
    assert [d.get(f"/api/jobs/{i}").json()["queue_position"] for i in (b, c, a)] == [0, 1, 2]


def test_a_settings_change_whose_body_arrives_after_the_job_started_is_refused(make_daemon):
    # a print that lasts: the buzzer's FAST G-code at 20 takes tens of seconds
    d = make_daemon(**{"queue.autostart": False, "simulator.speed": 20})
    d.wait_connected()
    job = d.post("/api/jobs", files=conformal_files(settings=FAST_SETTINGS)).json()
    job = d.wait_state(job["id"], ("ready", "failed"), timeout=180)
    assert job["state"] == "ready", job["reason"]
    gcode = d.get(job["files"]["gcode"]).content
    patch = HeldRequest("PATCH", f"{d.url}/api/jobs/{job['id']}", {"settings": {"width": 1.2}})
    time.sleep(HEADERS_SETTLE_S)
    started = d.post(f"/api/jobs/{job['id']}/start")
    assert started.status_code == 200 and started.json()["state"] == "printing", started.text
    resp = patch.release()
    assert resp.status_code == 409, resp.text
    assert "printing" in resp.json()["error"]["message"]
    now = d.get(f"/api/jobs/{job['id']}").json()
    assert now["state"] in ("printing", "done"), now
    assert now["settings"]["width"] == FAST_SETTINGS["width"] and now["revision"] == 0
    assert d.get(job["files"]["gcode"]).content == gcode   # the printing G-code is still there
    d.post(f"/api/jobs/{job['id']}/cancel")


def test_a_job_started_while_a_console_command_runs_waits_for_it(make_daemon):
    # at sim speed 1 a dwell takes its real time: the console command runs two seconds
    d = make_daemon(**{"queue.autostart": False, "simulator.speed": 1})
    d.wait_connected()
    job = submit_gcode(d, "after-the-console", 5)
    console: dict = {}

    def send():
        console["sent"] = time.time()
        console["response"] = d.post("/api/printer/gcode", json={"command": "G4 S2"})
    thread = threading.Thread(target=send, daemon=True)
    thread.start()
    time.sleep(HEADERS_SETTLE_S)      # the dwell is on the link (it lasts 2 s)
    resp = d.post(f"/api/jobs/{job['id']}/start")
    assert resp.status_code == 200, resp.text
    asked = resp.json()
    thread.join(30)
    assert console["response"].status_code == 200, console["response"].text
    # the job was not started into the running command: it went first in the queue, and it
    # starts once the command is answered
    assert asked["state"] == "ready" and asked["queue_position"] == 0, asked
    printed = d.wait_state(job["id"], ("printing", "done"), timeout=30)
    assert printed["started"] >= console["sent"] + 2.0, "the job started during the dwell"
    d.wait_state(job["id"], "done", timeout=60)


def test_an_octoprint_reupload_never_removes_the_file_that_started_meanwhile(make_daemon):
    d = make_daemon(**{"queue.autostart": False, "simulator.speed": 20})
    d.wait_connected()
    first = d.post("/api/files/local", files={"file": ("part.gcode", gcode_bytes(4000))})
    assert first.status_code == 201, first.text
    old = first.json()["job"]
    jobs_dir = d.state_dir / "jobs"
    # big enough that its check (in a worker) takes seconds: the old file starts meanwhile
    big = gcode_bytes(200_000)
    answer: dict = {}

    def reupload():
        answer["resp"] = d.post("/api/files/local", files={"file": ("part.gcode", big)})
    thread = threading.Thread(target=reupload, daemon=True)
    thread.start()

    def staged_complete():
        for part in jobs_dir.glob("*/part-file"):
            if part.stat().st_size == len(big):
                return part
        return None
    staged = wait_until(staged_complete, "the re-upload's body on disk", timeout=60)
    started = d.post(f"/api/jobs/{old['id']}/start")
    assert started.status_code == 200 and started.json()["state"] == "printing", started.text
    assert staged.exists(), "the re-upload's check ended before the old file started: no race"
    thread.join(120)
    resp = answer["resp"]
    assert resp.status_code == 409, resp.text
    assert resp.json()["error"] == "Trying to overwrite file that is currently being printed"
    now = d.get(f"/api/jobs/{old['id']}")
    assert now.status_code == 200 and now.json()["state"] in ("printing", "done"), now.text
    assert d.get(f"/api/jobs/{old['id']}/files/gcode").content == gcode_bytes(4000)
    listed = [f for f in d.get("/api/files/local").json()["files"] if f["path"] == "part.gcode"]
    assert len(listed) == 1
    assert not staged.exists()          # the refused upload left nothing behind
    d.post(f"/api/jobs/{old['id']}/cancel")
