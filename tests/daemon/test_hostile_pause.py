"""Pause and cancel answer at once and take effect within a bounded motion time (issue 27,
item 2), tried as the issue did: a print of 6-second moves on the simulator at speed 1, where
a pause used to answer after 113.6 s with the nozzle printing all that time (20 moves: the
window of 4 lines and the firmware's 16-move planner).

The bound (docs/streaming.md): the moves already planned when the pause comes are at most
``printer.motion_ahead`` (2 s) of planned motion beyond the move under way, so the nozzle
stops within 2 s + the longest move (6 s here) of the request, and then lifts.
"""
from __future__ import annotations

import time

import pytest
import requests

from .conftest import wait_status

MOVE_S = 6.0
BOUND_S = 2.0 + MOVE_S      # printer.motion_ahead + the move under way


def six_second_moves(n: int) -> bytes:
    # 40 mm at 400 mm/min: 6 s a move, on the platter top (machine Z 52 on the E3D machine),
    # from X 0 Y 0: the first move goes there from wherever homing left the head, and the M400
    # after it (as start scripts wait for their moves) is where the clock is exact again.
    lines = ["G21", "G90", "M83", "G28", "G1 X0 Y0 Z53 F3000", "M400"]
    lines += [f"G1 X{40 if i % 2 == 0 else 0} Y0 F400" for i in range(n)]
    return ("\n".join(lines) + "\n").encode()


def _start(d) -> tuple[str, object]:
    d.wait_connected()
    resp = d.post("/api/jobs", files={"gcode": ("slow.gcode", six_second_moves(40))})
    assert resp.status_code == 201, resp.text
    job_id = resp.json()["id"]
    d.wait_state(job_id, "printing")
    d.wait_line(7, timeout=60)       # past the head, two moves in
    return job_id, d.server.printer.sim


def _first_lift(sim, mark: int):
    """The first move after ``mark`` that raises Z by more than a millimetre: the pause's or
    the cancel's lift, which goes out once the job's planned moves have run."""
    return next((e for e in sim.log[mark:] if e.after[2] > e.before[2] + 1), None)


@pytest.mark.slow
def test_pause_answers_at_once_and_the_nozzle_stops_within_the_bound(make_daemon):
    d = make_daemon(**{"simulator.speed": 1.0})
    job_id, sim = _start(d)
    mark = len(sim.log)
    t0 = time.monotonic()
    resp = requests.post(d.url + "/api/printer/pause", timeout=10)
    answered = time.monotonic() - t0
    assert resp.status_code == 202, resp.text
    assert resp.json()["state"] == "pausing"
    assert answered < 1.0, answered
    # a second pause meanwhile is the same pause; clients see "pausing", then "paused"
    assert d.post("/api/printer/pause").json()["state"] == "pausing"
    status = wait_status(d, lambda s: s["state"] == "paused", "paused", BOUND_S + 10)
    paused_after = time.monotonic() - t0
    lift = _first_lift(sim, mark)
    assert lift is not None
    # the job's moves ended (the lift went out after M400) within the bound of the request
    stopped_after = lift.t - t0
    print(f"pause: answered in {answered * 1000:.0f} ms, nozzle stopped after "
          f"{stopped_after:.2f} s, paused after {paused_after:.2f} s (bound {BOUND_S:g} s)")
    assert stopped_after <= BOUND_S + 0.5, stopped_after
    job_moves = [e for e in sim.log[mark:] if e.cmd.startswith("G1 X")]
    assert len(job_moves) <= 2, [e.cmd for e in job_moves]
    assert status["job"]["action"] == {"action": "pause", "id": job_id, "state": "paused",
                                       "error": None}
    assert d.get(f"/api/jobs/{job_id}").json()["state"] == "paused"
    # and it resumes and cancels like any pause
    assert d.post("/api/printer/resume").status_code == 200
    wait_status(d, lambda s: s["state"] == "printing", "printing again", 30)


@pytest.mark.slow
def test_cancel_answers_at_once_and_stops_within_the_bound(make_daemon):
    d = make_daemon(**{"simulator.speed": 1.0})
    job_id, sim = _start(d)
    mark = len(sim.log)
    t0 = time.monotonic()
    resp = requests.post(d.url + f"/api/jobs/{job_id}/cancel", timeout=10)
    answered = time.monotonic() - t0
    assert resp.status_code == 202, resp.text
    assert answered < 1.0, answered
    # the printer says so until the moves planned have run and the nozzle is up
    assert d.get("/api/c5xd/printer").json()["state"] == "cancelling"
    wait_status(d, lambda s: s["state"] == "idle", "idle after the cancel", BOUND_S + 20)
    idle_after = time.monotonic() - t0
    lift = _first_lift(sim, mark)
    assert lift is not None and lift.t - t0 <= BOUND_S + 0.5, lift.t - t0
    assert idle_after >= lift.t - t0
    job = d.wait_state(job_id, "cancelled")
    assert "cancelled by request" in job["reason"]
    cmds = [e.cmd for e in sim.log[mark:]]
    assert "M104 T0 S0" in cmds[:3] or "M104 S0" in cmds[:3], cmds[:5]   # heaters off first


@pytest.mark.slow
def test_octoprint_pause_and_cancel_answer_204_at_once(make_daemon):
    d = make_daemon(**{"simulator.speed": 1.0})
    job_id, sim = _start(d)
    for body, reached in (({"command": "pause", "action": "pause"}, "Paused"),
                          ({"command": "cancel"}, "Operational")):
        t0 = time.monotonic()
        resp = requests.post(d.url + "/api/job", json=body, timeout=10)
        answered = time.monotonic() - t0
        assert resp.status_code == 204, resp.text
        assert answered < 1.0, (body, answered)
        state = d.get("/api/job").json()["state"]
        assert state in ("Pausing", "Cancelling"), state
        wait_status(d, lambda s: s["state"] in ("paused", "idle"), reached, BOUND_S + 20)
        assert d.get("/api/job").json()["state"] == reached
    assert d.wait_state(job_id, "cancelled")["state"] == "cancelled"


@pytest.mark.slow
def test_a_console_command_while_pausing_runs_once_paused(make_daemon):
    """Cura and other OctoPrint clients show "paused" from the pausing flag on: a command typed
    then is answered once the pause has landed, after the lift, never between the job's moves
    and never as a 409 for a print that is stopping anyway."""
    d = make_daemon(**{"simulator.speed": 1.0})
    job_id, sim = _start(d)
    mark = len(sim.log)
    t0 = time.monotonic()
    assert d.post("/api/printer/pause").status_code == 202
    # M117: a line the daemon sends only when asked (its own poll sends M105)
    resp = requests.post(d.url + "/api/printer/gcode", json={"command": "M117 typed"},
                         timeout=BOUND_S + 30)
    assert resp.status_code == 200, resp.text
    assert d.get("/api/c5xd/printer").json()["state"] == "paused"
    cmds = [e.cmd for e in sim.log[mark:]]
    lift = _first_lift(sim, mark)
    assert lift is not None and lift.t - t0 <= BOUND_S + 0.5
    # the command went out after the lift: nothing of it landed between the job's moves
    typed = [i for i, c in enumerate(cmds) if c.startswith("M117")]
    assert len(typed) == 1 and typed[0] > cmds.index(lift.cmd), cmds
    # a printer that is printing, not pausing, still refuses it
    assert d.post("/api/printer/resume").status_code == 200
    wait_status(d, lambda s: s["state"] == "printing", "printing again", 30)
    refused = d.post("/api/printer/gcode", json={"command": "M117 typed"})
    assert refused.status_code == 409, refused.text
