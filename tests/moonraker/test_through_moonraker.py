"""c5xd driving a Klipper printer the way Klipper users run it: through an unmodified Moonraker
(``c5xd --machine klipper-5axis --moonraker URL``), with mainline klippy behind it (the
linux-process MCU, its command stream to a file: tests/moonraker/stack.py).

Jobs print to done with B and C turning (decoded from the MCU stream with klippy's
parsedump.py), a pause Klipper makes itself shows as paused, a cancel's heaters off reaches
Klipper, a Moonraker restart mid-job is shown and recovered from without the job starting
twice (Moonraker's own job history counts its starts), and a Klipper that is not ready when
c5xd starts is waited for, saying so. Each test has its own stack (own port, own data folder).
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import urllib.error

import pytest
import requests

from tests.klipper.klippy import REPO, gcode_travel, step_sizes, stepper_travel
from tests.waiting import holds_for, wait_until

from .stack import Stack

pytestmark = [pytest.mark.firmware, pytest.mark.slow]


class C5xd:
    """The daemon, as a Klipper user starts it."""

    def __init__(self, folder, moonraker_url: str):
        config = folder / "c5xd.yaml"
        config.write_text("queue:\n  autostart: true\n")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "c5xd.main", "--machine", "klipper-5axis", "--moonraker",
             moonraker_url, "--port", "0", "--config", str(config),
             "--state-dir", str(folder / "state"), "--log-level", "INFO"],
            cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, stdout=subprocess.PIPE,
            stderr=open(folder / "c5xd.log", "a"), text=True, start_new_session=True)
        m = re.search(r"listening on (http://\S+)", self.proc.stdout.readline())
        assert m, "c5xd did not start"
        self.url = m.group(1)

    def get(self, path):
        return requests.get(self.url + path, timeout=30).json()

    def post(self, path, **kw):
        return requests.post(self.url + path, timeout=90, **kw)

    def printer(self) -> dict:
        return self.get("/api/c5xd/printer")

    def submit(self, path, text: str | None = None) -> str:
        data = text.encode() if text is not None else path.read_bytes()
        resp = self.post("/api/jobs", files={"gcode": (path.name, data)})
        assert resp.status_code == 201, resp.text
        return resp.json()["id"]

    def job(self, job_id) -> dict:
        return self.get(f"/api/jobs/{job_id}")

    def state(self, job_id, states, timeout=120) -> dict:
        return wait_until(lambda: (j := self.job(job_id))["state"] in states and j,
                          f"job {job_id} {states}", timeout)

    def close(self):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            self.proc.wait(30)


def _ready(stack: Stack) -> None:
    wait_until(lambda: (i := stack.info()) and i.get("klippy_state") == "ready" and i,
               "Moonraker up with klippy ready", 90)


@pytest.fixture
def stack(moonraker_stack_env, tmp_path):
    klipper, moonraker, pythons = moonraker_stack_env
    s = Stack(tmp_path / "stack", klipper, moonraker, pythons)
    yield s
    s.close()


@pytest.fixture
def running(stack, tmp_path):
    """klippy and Moonraker up and ready, then c5xd connected to them."""
    started = time.monotonic()
    stack.start_klippy()
    stack.start_moonraker()
    _ready(stack)
    up = time.monotonic()
    daemon = C5xd(tmp_path, stack.url)
    wait_until(lambda: daemon.printer()["state"] == "idle", "c5xd connected and idle", 60)
    print(f"\nklippy + Moonraker ready in {up - started:.1f} s, c5xd connected in "
          f"{time.monotonic() - up:.1f} s")
    yield stack, daemon
    daemon.close()


def _rotated_as(stack: Stack, gcode_text: str) -> None:
    """B and C where the file sends them, from what Klipper told its MCU."""
    want, size = gcode_travel(gcode_text), step_sizes()
    moved = stepper_travel(stack.klippy_decode())
    assert moved["C"].final * size["C"] == pytest.approx(want["C"].final, abs=size["C"])
    assert moved["B"].high * size["B"] == pytest.approx(want["B"].high, abs=size["B"])
    assert abs(want["C"].final) > 90 and want["B"].high > 10    # the part really turned


def _starts(stack: Stack, remote: str) -> int:
    return sum(1 for j in stack.history() if j["filename"] == remote)


def _with_pause(text: str, at: float = 0.4) -> str:
    """The job with a PAUSE of Klipper's own (as a filament-change macro makes) part-way in."""
    lines = text.splitlines(keepends=True)
    moves = [i for i, line in enumerate(lines) if line.startswith("G1 ")]
    cut = moves[int(len(moves) * at)]
    return "".join(lines[:cut] + ["PAUSE\n"] + lines[cut:])


def test_two_conformal_jobs_print_to_done_through_moonraker_with_b_and_c_turning(running, sliced):
    stack, c5xd = running
    for name in ("contour", "zigzag"):
        started = time.monotonic()
        job = c5xd.submit(sliced[name])
        seen = wait_until(lambda: (p := c5xd.printer())["job"] and p["state"] == "printing" and p,
                          f"{name} printing on Klipper", 120)
        assert seen["firmware"]["print_state"] == "printing"
        remote = seen["firmware"]["filename"]
        assert remote.startswith("c5xd/") and job in remote
        done = c5xd.state(job, ("done", "failed", "cancelled"), 300)
        assert done["state"] == "done", done["reason"]
        assert done["progress"]["line"] == done["progress"]["total_lines"] > 10000
        klipper = done["report"]["print"]      # Klipper's own account, in the job's history
        assert klipper["klipper_file"] == remote and klipper["klipper_filament_used"] > 50
        print(f"{name}: submitted to done in {time.monotonic() - started:.1f} s")
        # Klipper printed it, once, from our folder
        assert stack.query(print_stats=["state", "filename"])["print_stats"] == \
            {"state": "complete", "filename": remote}
        assert [j["status"] for j in stack.history() if j["filename"] == remote] == ["completed"]
        _rotated_as(stack, sliced[name].read_text())
        # the end script handed B and C back to Klipper
        assert set(stack.query(gcode_move=["axis_map"])["gcode_move"]["axis_map"]) == set("XYZE")
        octo = c5xd.get("/api/job")
        assert octo["state"] == "Operational"


def test_a_pause_klipper_makes_shows_then_a_cancel_turns_the_heaters_off(running, sliced):
    stack, c5xd = running
    job = c5xd.submit(sliced["contour"], _with_pause(sliced["contour"].read_text()))
    paused = c5xd.state(job, ("paused", "done", "failed"), 120)
    assert paused["state"] == "paused", paused["reason"]
    status = c5xd.printer()
    assert status["state"] == "paused" and status["firmware"]["print_state"] == "paused"
    assert 0 < status["job"]["line"] < status["job"]["total_lines"]
    assert c5xd.get("/api/job")["state"] == "Paused"
    heated = stack.query(extruder=["target"], heater_bed=["target"])
    assert heated["extruder"]["target"] == 215 and heated["heater_bed"]["target"] == 60
    assert c5xd.post("/api/printer/pause").status_code == 409     # paused already
    # a job waiting behind it: it must not start before the cancel's stop lines have run
    following = c5xd.submit(sliced["contour"], "G28\nG1 Z60 F600\nM400\n")

    resp = c5xd.post("/api/printer/cancel")
    assert resp.ok, resp.text     # 200 once done, or 202 once begun: the outcome is below
    out = c5xd.state(job, ("cancelled", "failed", "done"), 60)
    assert out["state"] == "cancelled", out["reason"]
    assert c5xd.state(following, ("done", "failed", "cancelled"), 120)["state"] == "done"
    # Klipper's own records: the end script's last line (B and C handed back) came before
    # the next print began (before, the next job started while the lift and end script ran)
    store = stack.get("/server/gcode_store?count=1000")["gcode_store"]
    released = [e["time"] for e in store if e["type"] == "command" and any(
        ln.startswith("MANUAL_STEPPER") and ln.rstrip().endswith("GCODE_AXIS=")
        for ln in e["message"].splitlines())]
    prints = sorted(stack.history(), key=lambda j: j["start_time"])
    assert [j["status"] for j in prints[-2:]] == ["cancelled", "completed"], prints
    assert released and max(released) < prints[-1]["start_time"], (released, prints[-1])
    klipper = stack.query(extruder=["target"], heater_bed=["target"], gcode_move=["axis_map"])
    assert klipper["extruder"]["target"] == 0 and klipper["heater_bed"]["target"] == 0
    assert set(klipper["gcode_move"]["axis_map"]) == set("XYZE")   # the end script ran
    wait_until(lambda: c5xd.printer()["state"] == "idle", "c5xd idle after the cancel")


def test_a_klipper_shutdown_mid_job_fails_it_with_klippers_words_and_a_restart_recovers(
        running, sliced):
    stack, c5xd = running
    text = _with_pause(sliced["contour"].read_text()).replace("PAUSE\n", "M112\n", 1)
    job = c5xd.submit(sliced["contour"], text)
    out = c5xd.state(job, ("failed", "done", "cancelled"), 120)
    assert out["state"] == "failed" and "Klipper shut down" in out["reason"], out["reason"]
    assert 0 < out["progress"]["line"] < out["progress"]["total_lines"]
    status = c5xd.printer()
    assert status["state"] == "halted" and status["firmware"]["state"] == "shutdown"
    assert c5xd.get("/api/job")["state"].startswith("Error: Klipper shut down")   # OctoPrint API
    assert c5xd.post("/api/printer/connect").status_code == 200
    wait_until(lambda: c5xd.printer()["state"] == "idle", "Klipper restarted, idle", 90)


def test_a_moonraker_restart_mid_job_is_shown_and_recovered_without_a_second_start(running, sliced):
    stack, c5xd = running
    text = _with_pause(sliced["zigzag"].read_text())
    job = c5xd.submit(sliced["zigzag"], text)
    c5xd.state(job, ("paused",), 120)
    remote = c5xd.printer()["firmware"]["filename"]
    assert _starts(stack, remote) == 1

    started = time.monotonic()
    stack.stop_moonraker()
    lost = wait_until(lambda: (p := c5xd.printer())["connection"] != "connected" and p,
                      "c5xd showing Moonraker gone", 30)
    shown = time.monotonic() - started
    assert lost["state"] == "offline" and "Moonraker" in lost["error"], lost["error"]
    assert c5xd.get("/api/job")["state"].startswith("Offline")
    assert c5xd.job(job)["state"] == "paused"    # Klipper holds it: not failed, not restarted
    holds_for(lambda: c5xd.job(job)["state"] == "paused", "the job waiting for Moonraker", 2)
    stack.start_moonraker()
    back = wait_until(lambda: (p := c5xd.printer())["state"] == "paused" and p,
                      "c5xd reconnected, the job still paused", 90)
    print(f"Moonraker gone shown in {shown:.1f} s, back and resubscribed "
          f"{time.monotonic() - started:.1f} s after it stopped")
    assert back["job"]["id"] == job and back["error"] is None

    assert c5xd.post("/api/printer/resume").status_code == 200
    done = c5xd.state(job, ("done", "failed", "cancelled"), 300)
    assert done["state"] == "done", done["reason"]
    assert _starts(stack, remote) == 1          # started once, on Moonraker's own count
    _rotated_as(stack, text)


def test_klipper_not_ready_when_c5xd_starts_is_waited_for_and_said(stack, tmp_path, sliced):
    stack.start_moonraker()
    wait_until(lambda: (i := stack.info()) and i, "Moonraker up", 60)
    c5xd = C5xd(tmp_path, stack.url)
    try:
        waiting = wait_until(lambda: (p := c5xd.printer())["connection"] == "connected" and p,
                             "c5xd connected to Moonraker", 60)
        assert waiting["state"] == "unresponsive"
        assert "Klipper is" in waiting["error"] and "waits" in waiting["error"], waiting["error"]
        job = c5xd.submit(sliced["contour"])
        holds_for(lambda: c5xd.job(job)["state"] == "ready",
                  "the job waiting for Klipper (not started into it)", 3)
        started = time.monotonic()
        stack.start_klippy()
        done = c5xd.state(job, ("done", "failed", "cancelled"), 300)
        assert done["state"] == "done", done["reason"]
        print(f"klippy started to the job done: {time.monotonic() - started:.1f} s")

        # a Klipper shutdown (M112 typed in the console) is shown, and restarting it recovers
        assert c5xd.post("/api/printer/gcode", json={"command": "M112"}).status_code == 200
        halted = wait_until(lambda: (p := c5xd.printer())["state"] == "halted" and p,
                            "c5xd showing Klipper shut down", 30)
        assert "Klipper shut down" in halted["error"]
        assert c5xd.post("/api/printer/connect").status_code == 200
        wait_until(lambda: c5xd.printer()["state"] == "idle", "Klipper restarted, idle", 90)
        # and c5xd's own emergency stop is Klipper's, until a reconnect restarts it
        assert c5xd.post("/api/printer/emergency_stop").status_code == 200
        assert c5xd.printer()["state"] == "halted"
        wait_until(lambda: stack.info()["klippy_state"] == "shutdown", "Klipper shut down", 30)
        assert c5xd.post("/api/printer/connect").status_code == 200
        wait_until(lambda: c5xd.printer()["state"] == "idle", "Klipper restarted again", 90)
    finally:
        c5xd.close()


@pytest.mark.parametrize("delivered", [True, False], ids=["start-delivered", "start-dropped"])
def test_a_start_whose_answer_is_lost_is_never_sent_twice(stack, tmp_path, sliced, delivered):
    """Upload done, start sent, its answer lost (a relay closes c5xd's websocket before it
    comes): c5xd looks at what Klipper did instead of asking again. Delivered: Klipper prints
    it, once, and the job is done. Dropped: Klipper never saw it, and the job fails saying so;
    the start is not sent a second time."""
    from .proxy import LosingProxy
    stack.start_klippy()
    stack.start_moonraker()
    _ready(stack)
    proxy = LosingProxy(stack.url, deliver=delivered)
    c5xd = C5xd(tmp_path, proxy.url)
    try:
        wait_until(lambda: c5xd.printer()["state"] == "idle", "c5xd idle through the relay", 60)
        job = c5xd.submit(sliced["contour"])
        out = c5xd.state(job, ("done", "failed", "cancelled"), 300)
        assert proxy.lost is not None, "the relay saw no start"
        remote = proxy.lost["params"]["filename"]
        if delivered:
            assert out["state"] == "done", out["reason"]
            assert _starts(stack, remote) == 1
        else:
            assert out["state"] == "failed"
            assert "answer was lost" in out["reason"] and "not sent again" in out["reason"], \
                out["reason"]
            holds_for(lambda: stack.query(print_stats=["state"])["print_stats"]["state"] ==
                      "standby", "Klipper not printing it", 3)
            assert _starts(stack, remote) == 0
        # the file is in Moonraker either way, in our folder
        assert any(f["path"] == remote for f in stack.get("/server/files/list?root=gcodes"))
    finally:
        c5xd.close()
        proxy.close()


# A Z probe on a free pin of the linux-process MCU. With its commands going to a file, klippy's
# probing moves run their whole way (no endstop fires), so every PROBE "touches" at the same
# height: a flat platter.
PROBE_CFG = "\n[probe]\npin: gpio27\nz_offset: 1.0\n"


def test_calibration_probes_with_klippers_probe_and_reads_its_result(ready_stack, tmp_path):
    stack = ready_stack(PROBE_CFG)
    c5xd = C5xd(tmp_path, stack.url)
    try:
        wait_until(lambda: c5xd.printer()["state"] == "idle", "c5xd idle", 60)
        assert c5xd.post("/api/printer/gcode", json={"command": "G28"}).status_code == 200
        resp = c5xd.post("/api/calibration/run", json={"routine": "b_axis"})
        assert resp.status_code == 201, resp.text
        cal = resp.json()
        probes = stack.klippy_log.read_text().count("probe: at ")
        found = cal["details"]["details"]      # the routine's own (CalibrationResult.details)
        assert probes >= 20 and found["probes"] == probes, (probes, found)
        # the flat platter Klipper's probe found: the rotation axis straight up
        assert cal["details"]["measured"]["u_B"] == pytest.approx([0.0, 0.0, 1.0], abs=1e-6)
        klipper_z = stack.query(probe=["last_z_result"])["probe"]["last_z_result"]
        assert klipper_z is not None
        assert c5xd.printer()["firmware"]["probe"]["last_z_result"] == pytest.approx(klipper_z)
        # C really turned to each angle (registered for the routine, released after)
        size, moved = step_sizes(), stepper_travel(stack.klippy_decode())
        assert moved["C"].high * size["C"] == pytest.approx(270.0, abs=size["C"])
        assert set(stack.query(gcode_move=["axis_map"])["gcode_move"]["axis_map"]) == set("XYZE")
    finally:
        c5xd.close()


def test_an_api_key_reaches_a_moonraker_that_trusts_no_one(stack, tmp_path):
    """printer.moonraker.api_key: Moonraker's own key (asked for while loopback was trusted),
    then Moonraker restarted trusting no client: without the key c5xd says it is refused, with
    it c5xd connects, uploads and prints."""
    stack.start_klippy()
    stack.start_moonraker()
    _ready(stack)
    key = stack.get("/access/api_key")
    stack.stop_moonraker()
    conf = stack.data / "config" / "moonraker.conf"
    conf.write_text(conf.read_text().replace("trusted_clients:\n    127.0.0.0/8\n", ""))
    stack.start_moonraker()
    wait_until(lambda: _refused(stack), "Moonraker up, refusing a request without a key", 60)

    (tmp_path / "no-key").mkdir()
    refused = C5xd(tmp_path / "no-key", stack.url)
    try:
        why = wait_until(lambda: (p := refused.printer())["error"] and "refused" in p["error"]
                         and p, "c5xd saying Moonraker refused it", 60)
        assert "printer.moonraker.api_key" in why["error"], why["error"]
        assert why["connection"] != "connected"
    finally:
        refused.close()

    folder = tmp_path / "key"
    folder.mkdir()
    (folder / "c5xd.yaml").write_text(f"queue:\n  autostart: true\nprinter:\n  moonraker:\n"
                                      f"    url: {stack.url}\n    api_key: {key}\n")
    proc = subprocess.Popen(
        [sys.executable, "-m", "c5xd.main", "--machine", "klipper-5axis", "--port", "0",
         "--config", str(folder / "c5xd.yaml"), "--state-dir", str(folder / "state")],
        cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL, text=True, start_new_session=True)
    try:
        url = re.search(r"listening on (http://\S+)", proc.stdout.readline()).group(1)
        wait_until(lambda: requests.get(url + "/api/c5xd/printer", timeout=30).json()["state"]
                   == "idle", "c5xd connected with the key", 60)
        job = requests.post(url + "/api/jobs", timeout=60, files={
            "gcode": ("home.gcode", b"G28\nG1 X10 Y10 F3000\n")}).json()["id"]
        done = wait_until(lambda: (j := requests.get(f"{url}/api/jobs/{job}", timeout=30).json())
                          ["state"] in ("done", "failed") and j, "the job printed", 120)
        assert done["state"] == "done", done["reason"]
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(30)


def _refused(stack: Stack) -> bool:
    try:
        stack.get("/server/info")
    except urllib.error.HTTPError as exc:
        return exc.code == 401
    except OSError:
        return False
    return False
