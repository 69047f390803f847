"""c5xd restarted while Klipper prints one of its jobs through Moonraker (killed with SIGKILL,
as a crash or a power cut to the host does, or stopped with SIGTERM, as a systemctl restart
does): Klipper goes on printing, and the restarted daemon takes the print back (the job stays
paused or printing, its progress goes on from where Klipper is, it ends as Klipper says)
without ever failing it or starting it a second time (Moonraker's own job history counts the
starts). A print Klipper runs that is not c5xd's shows the printer busy, and no c5xd job
starts into it.

Klipper's MCU side is a file here, so a print runs in seconds: the jobs hold with Klipper's own
``PAUSE`` (as a filament-change macro does) where the test needs them mid-print, and Mainsail's
part (a resume, another file) is done through Moonraker's HTTP API as Mainsail would."""
from __future__ import annotations

import os
import signal

import pytest
import requests

from tests.waiting import holds_for, wait_until

from .test_through_moonraker import C5xd, _starts, running, stack  # noqa: F401 (fixtures)

pytestmark = [pytest.mark.firmware, pytest.mark.slow]


def _job_text(moves: int = 3000, pauses=()) -> str:
    """A plain job (no slicing: the restart is the point), with Klipper PAUSEs part-way in."""
    lines = ["G28\n", "G90\n", "G1 Z5 F600\n"]
    cuts = {int(moves * at) for at in pauses}
    for i in range(moves):
        if i in cuts:
            lines.append("PAUSE\n")
        lines.append(f"G1 X{20 + (i % 50) * 2:.1f} Y{20 + (i * 7) % 100:.1f} F12000\n")
    return "".join(lines)


def _kill(daemon: C5xd) -> None:
    os.killpg(daemon.proc.pid, signal.SIGKILL)
    daemon.proc.wait(10)


def _klipper(stack) -> dict:
    status = stack.query(print_stats=["state", "filename"], virtual_sdcard=["file_position"])
    return {**status["print_stats"], "position": status["virtual_sdcard"]["file_position"]}


def _states(daemon: C5xd, job: str) -> list[str]:
    """Every state the job went through, oldest first (its history)."""
    rows = daemon.get(f"/api/jobs/{job}/history")["history"]
    return [r["state"] for r in reversed(rows)]


def test_c5xd_killed_mid_print_takes_the_print_back_and_never_starts_it_twice(running, tmp_path):
    stack, c5xd = running
    # 1. killed with Klipper paused in our job; Mainsail's resume runs it on to its next pause
    job = c5xd.submit(tmp_path / "restart.gcode", _job_text(pauses=(0.3, 0.6)))
    c5xd.state(job, ("paused",), 120)
    before = c5xd.printer()
    remote, line_before = before["firmware"]["filename"], before["job"]["line"]
    assert remote.startswith("c5xd/") and job in remote and 0 < line_before
    at_kill = _klipper(stack)
    _kill(c5xd)
    stack.post("/printer/print/resume")
    wait_until(lambda: (k := _klipper(stack))["state"] == "paused"
               and k["position"] > at_kill["position"] and k,
               "Klipper printing on without c5xd, to the job's second pause", 60)

    c5xd = C5xd(tmp_path, stack.url)        # the same state folder: the same daemon, restarted
    try:
        back = wait_until(lambda: (p := c5xd.printer())["job"] and p["state"] == "paused"
                          and p["job"]["line"] > line_before and p,
                          "the restarted c5xd showing the job paused where Klipper is", 60)
        assert back["job"]["id"] == job and back["firmware"]["filename"] == remote
        assert c5xd.job(job)["state"] == "paused"
        assert "failed" not in _states(c5xd, job)
        # the printer is taken: another job waits
        other = c5xd.submit(tmp_path / "next.gcode", _job_text(200))
        holds_for(lambda: c5xd.job(other)["state"] == "ready", "the next job waiting", 2)
        assert c5xd.post("/api/printer/resume").status_code == 200
        done = c5xd.state(job, ("done", "failed", "cancelled"), 120)
        assert done["state"] == "done", done["reason"]
        assert done["progress"]["line"] == done["progress"]["total_lines"]
        assert _starts(stack, remote) == 1          # Klipper started it once
        assert "failed" not in _states(c5xd, job)
        # the queue goes on once the printer is free
        assert c5xd.state(other, ("done", "failed"), 120)["state"] == "done"

        # 2. stopped gracefully this time (SIGTERM: a systemctl restart) with the job paused;
        # meanwhile Klipper finishes it and Mainsail starts a file of its own: the restarted
        # daemon finds its job done (Moonraker's history says so) and shows the printer busy
        # with the other file, starting nothing into it
        job = c5xd.submit(tmp_path / "second.gcode", _job_text(pauses=(0.5,)))
        c5xd.state(job, ("paused",), 120)
        remote = c5xd.printer()["firmware"]["filename"]
        c5xd.close()
        stack.post("/printer/print/resume")
        wait_until(lambda: _klipper(stack)["state"] == "complete", "Klipper done with it", 60)
        resp = requests.post(stack.url + "/server/files/upload", timeout=60, data={"print": "true"},
                             files={"file": ("theirs.gcode", _job_text(pauses=(0.5,)).encode())})
        assert resp.ok, resp.text
        wait_until(lambda: (k := _klipper(stack))["state"] == "paused"
                   and k["filename"] == "theirs.gcode" and k,
                   "Klipper paused in the file Mainsail started", 60)

        c5xd = C5xd(tmp_path, stack.url)
        done = c5xd.state(job, ("done", "failed", "cancelled"), 60)
        assert done["state"] == "done", done["reason"]
        assert _starts(stack, remote) == 1
        assert "failed" not in _states(c5xd, job)      # not at the stop, not at the restart
        busy = c5xd.printer()
        assert busy["job"] is None and busy["state"] == "paused"
        assert busy["firmware"]["filename"] == "theirs.gcode"
        assert c5xd.get("/api/job")["state"] == "Paused"     # busy to OctoPrint's clients too
        mine = c5xd.submit(tmp_path / "mine.gcode", _job_text(200))
        holds_for(lambda: c5xd.job(mine)["state"] == "ready",
                  "c5xd's job waiting while Klipper holds another file", 2)
        stack.post("/printer/print/cancel")
        assert c5xd.state(mine, ("done", "failed"), 120)["state"] == "done"
    finally:
        c5xd.close()


def test_c5xd_killed_while_klipper_prints_follows_the_print_on_to_done(running, tmp_path):
    """The plain case, no pause: killed while Klipper is printing, restarted, the job is still
    printing where Klipper is (it moved on meanwhile) and reaches done; one start."""
    stack, c5xd = running
    # long enough that Klipper (its MCU a file, no real-time pacing) is still at it after
    # c5xd's restart: ~20 s of Klipper's time here
    job = c5xd.submit(tmp_path / "long.gcode", _job_text(moves=200_000))
    seen = wait_until(lambda: (p := c5xd.printer())["job"] and p["job"]["line"] > 1000 and p,
                      "the job under way on Klipper", 180)
    assert seen["state"] == "printing"
    remote = seen["firmware"]["filename"]
    _kill(c5xd)
    at_kill = _klipper(stack)
    assert at_kill["state"] == "printing" and at_kill["filename"] == remote

    c5xd = C5xd(tmp_path, stack.url)
    try:
        back = wait_until(lambda: (p := c5xd.printer())["job"] and p["state"] == "printing"
                          and p["job"]["line"] > seen["job"]["line"] and p,
                          "the restarted c5xd following the print", 60)
        assert back["job"]["id"] == job
        later = wait_until(lambda: (p := c5xd.printer())["job"] and
                           p["job"]["line"] > back["job"]["line"] and p,
                           "the job's progress going on", 60)
        assert later["job"]["id"] == job
        done = c5xd.state(job, ("done", "failed", "cancelled"), 300)
        assert done["state"] == "done", done["reason"]
        assert done["progress"]["line"] == done["progress"]["total_lines"]
        assert _starts(stack, remote) == 1
        assert "failed" not in _states(c5xd, job)
    finally:
        c5xd.close()


def test_c5xd_restarted_while_moonraker_is_down_waits_for_it_then_takes_the_print_back(
        running, tmp_path):
    """Killed with Klipper paused in its job, and Moonraker gone too when c5xd comes back: the
    job stays paused, shown as the current job on an offline printer, and a cancel is refused
    (Klipper may be printing it: nothing is sent before Klipper says where it is); Moonraker
    back, the print is taken back, and a cancel through c5xd reaches Klipper."""
    stack, c5xd = running
    job = c5xd.submit(tmp_path / "held.gcode", _job_text(pauses=(0.5,)))
    c5xd.state(job, ("paused",), 120)
    remote = c5xd.printer()["firmware"]["filename"]
    _kill(c5xd)
    stack.stop_moonraker()

    c5xd = C5xd(tmp_path, stack.url)
    try:
        waiting = wait_until(lambda: (p := c5xd.printer())["job"] and p, "the job shown", 60)
        assert waiting["state"] == "offline" and waiting["job"]["id"] == job
        refused = c5xd.post("/api/printer/cancel")
        assert refused.status_code == 409, refused.text
        assert "taken back after a daemon restart" in refused.text, refused.text
        holds_for(lambda: c5xd.job(job)["state"] == "paused",
                  "the job waiting for Moonraker, neither failed nor restarted", 3)
        stack.start_moonraker()
        wait_until(lambda: (p := c5xd.printer())["state"] == "paused" and p["job"] and p,
                   "Moonraker back, the print taken back", 90)
        resp = c5xd.post("/api/printer/cancel")
        assert resp.ok, resp.text
        out = c5xd.state(job, ("cancelled", "failed", "done"), 60)
        assert out["state"] == "cancelled", out["reason"]
        assert _klipper(stack)["state"] == "cancelled"
        assert _starts(stack, remote) == 1
    finally:
        c5xd.close()
