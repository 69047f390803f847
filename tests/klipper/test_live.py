"""The daemon printing on mainline Klipper: ``c5xd --machine klipper-5axis --port 0`` with its
printer port on klippy's pseudo-terminal (``-I``; the MCU side to a file, so klippy plans and
acknowledges as fast as it can), as a user whose Klipper has no Moonraker in front would run it.
Jobs print to done with B and C turning, a pause holds and lifts, a resume carries on, a cancel's
heaters-off reaches Klipper (asked over klippy's own API socket), and the next job still prints."""
from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys

import pytest
import requests

from .klippy import REPO, api, gcode_travel, step_sizes, stepper_travel, until

pytestmark = pytest.mark.firmware


class Stack:
    def __init__(self, klippy, folder):
        self.klippy, self.folder = klippy, folder
        self.pty, self.mcu, self.sock = folder / "printer", folder / "mcu.serial", folder / "klippy.sock"
        self.log = folder / "klippy.log"
        self.klippy_proc = klippy.live(self.pty, self.mcu, self.log, self.sock)
        until(lambda: self.sock.exists() and self.pty.exists(), "klippy's pty and API socket", 60)
        until(lambda: api(self.sock, "info")["state"] == "ready", "klippy ready", 60)
        config = folder / "c5xd.yaml"
        config.write_text(f"printer:\n  port: {self.pty}\nqueue:\n  autostart: true\n")
        self.daemon = subprocess.Popen(
            [sys.executable, "-m", "c5xd.main", "--machine", "klipper-5axis", "--port", "0",
             "--config", str(config), "--state-dir", str(folder / "state"), "--log-level", "WARNING"],
            cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL, text=True, start_new_session=True)
        m = re.search(r"listening on (http://\S+)", self.daemon.stdout.readline())
        assert m, "c5xd did not start"
        self.url = m.group(1)
        until(lambda: self.get("/api/c5xd/printer")["connection"] == "connected", "c5xd connected")

    def get(self, path):
        return requests.get(self.url + path, timeout=30).json()

    def post(self, path, **kw):
        return requests.post(self.url + path, timeout=60, **kw)

    def submit(self, gcode_path) -> str:
        resp = self.post("/api/jobs", files={"gcode": (gcode_path.name, gcode_path.read_bytes())})
        assert resp.status_code == 201, resp.text
        return resp.json()["id"]

    def state(self, job_id, states, timeout=120) -> dict:
        return until(lambda: (j := self.get(f"/api/jobs/{job_id}"))["state"] in states and j,
                     f"job {job_id} {states}", timeout)

    def line(self) -> int:
        job = self.get("/api/c5xd/printer")["job"]
        return job["line"] if job else 0

    def klipper(self, **objects) -> dict:
        return api(self.sock, "objects/query", {"objects": objects})["status"]

    def rotary(self) -> dict:
        """Where Klipper has put B and C, from the MCU stream (degrees; from 0 at its start)."""
        size, moved = step_sizes(), stepper_travel(self.klippy.decode(self.mcu))
        return {a: (moved[a].final * size[a], moved[a].high * size[a]) for a in "BC"}

    def close(self):
        for proc in (self.daemon, self.klippy_proc):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
                proc.wait(30)


@pytest.fixture(scope="module")
def stack(klippy, tmp_path_factory):
    s = Stack(klippy, tmp_path_factory.mktemp("klippy-live"))
    yield s
    s.close()


def _assert_rotated_as(stack, gcode_text):
    want, step = gcode_travel(gcode_text), step_sizes()
    got = stack.rotary()
    assert got["C"][0] == pytest.approx(want["C"].final, abs=step["C"])
    assert got["B"][1] == pytest.approx(want["B"].high, abs=step["B"])


def test_a_job_prints_to_done_on_klipper_with_b_and_c_turning(stack, sliced):
    job = stack.submit(sliced["contour"])
    done = stack.state(job, ("done", "failed", "cancelled"))
    assert done["state"] == "done", done["reason"]
    assert done["progress"]["line"] == done["progress"]["total_lines"]
    _assert_rotated_as(stack, sliced["contour"].read_text())
    # the end script handed B and C back (what a manual MANUAL_STEPPER MOVE needs)
    assert set(stack.klipper(gcode_move=["axis_map"])["gcode_move"]["axis_map"]) == set("XYZE")


def test_pause_resume_cancel_on_klipper_then_the_next_job_prints(stack, sliced):
    job = stack.submit(sliced["contour"])
    stack.state(job, ("printing",))
    until(lambda: stack.line() > 200, "the job past its start")
    assert set(stack.klipper(gcode_move=["axis_map"])["gcode_move"]["axis_map"]) == set("XYZEBC")
    heated = stack.klipper(extruder=["target"], heater_bed=["target"])
    assert heated["extruder"]["target"] == 215 and heated["heater_bed"]["target"] == 60

    before = stack.klipper(toolhead=["position"])["toolhead"]["position"]
    resp = stack.post("/api/printer/pause")
    assert resp.status_code == 202 and resp.json()["state"] == "pausing", resp.text
    stack.state(job, ("paused",))
    held = stack.line()
    lifted = stack.klipper(toolhead=["position"])["toolhead"]["position"]
    # the pause answers at once and the moves already planned run out (at most
    # printer.motion_ahead of motion, 2 s at the contour's 20 mm/s), then the nozzle lifts
    # straight up from where the print stopped, which is where c5xd says it paused
    stopped = stack.get("/api/c5xd/printer")["job"]["paused_at"]
    assert lifted[2] > before[2] + 1
    assert lifted[:2] == pytest.approx([stopped["X"], stopped["Y"]], abs=0.01)
    assert math.dist(lifted[:2], before[:2]) <= 2.0 * 20 + 0.5
    assert stack.post("/api/printer/pause").status_code == 409
    assert stack.line() == held        # really held: nothing more went to Klipper

    assert stack.post("/api/printer/resume").status_code == 200
    stack.state(job, ("printing",))
    until(lambda: stack.line() > held + 100, "the print going on after the resume")
    resp = stack.post(f"/api/jobs/{job}/cancel")
    assert resp.status_code == 202, resp.text
    cancelled = stack.state(job, ("cancelled",))
    assert cancelled["progress"]["line"] < cancelled["progress"]["total_lines"]
    off = stack.klipper(extruder=["target"], heater_bed=["target"])
    assert off["extruder"]["target"] == 0 and off["heater_bed"]["target"] == 0
    # the job ends cancelled at once; the printer says "cancelling" until the lift and the end
    # script have gone out, then "idle"
    until(lambda: stack.get("/api/c5xd/printer")["state"] == "idle", "idle after the stop lines", 30)
    # the cancel's end script released B and C
    until(lambda: set(stack.klipper(gcode_move=["axis_map"])["gcode_move"]["axis_map"]) == set("XYZE"),
          "B and C released", 30)

    # and the next job registers them again and prints, its C ending where the file's does
    again = stack.submit(sliced["contour"])
    done = stack.state(again, ("done", "failed", "cancelled"))
    assert done["state"] == "done", done["reason"]
    _assert_rotated_as(stack, sliced["contour"].read_text())
