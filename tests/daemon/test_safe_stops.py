"""Stopping a print leaves the machine safe, judged by what the simulated firmware received and did:
a cancel turns every heater off and lifts the nozzle clear before the end script turns anything;
a pause that cannot be done says why (its status and event) and the print goes on."""
from __future__ import annotations

from .conftest import gcode_bytes, wait_status

# E3D reference machine: the A axis at 40 mm, the platter 12 mm above it, 22.5 mm radius, a part
# up to 50 mm tall, 5 mm margin: nothing reaches above this at any tilt
E3D_SAFE_Z = 40 + 12 + 54.8 + 5


def heated_job(n_moves: int) -> bytes:
    """Two hotends and the bed heated, then a long low job (the nozzle 1 mm above the platter)."""
    head = b"M140 S60\nM104 T0 S215\nM568 P1 S205 A2\n"
    return head + gcode_bytes(n_moves)


def test_cancel_turns_every_heater_off_and_lifts_clear_before_the_end_script(daemon):
    daemon.wait_connected()
    job = daemon.post("/api/jobs", files={"gcode": ("hot.gcode", heated_job(20000))}).json()
    daemon.wait_state(job["id"], "printing")
    daemon.wait_line(40)
    sim = daemon.server.printer.sim
    heaters = sim.firmware.temperatures()
    assert heaters["T0"][1] == 215 and heaters["T1"][1] == 205 and heaters["B"][1] == 60
    # the status polls temperatures every 2 s
    status = wait_status(daemon, lambda s: s["heaters"]["T1"]["target"] is not None,
                         "T1's target known", 5)
    # every heater of the machine, named as its config names them; the bed is not "B"
    assert set(status["heaters"]) == {"T0", "T1", "bed"}
    assert status["heaters"]["T1"]["target"] == 205 and status["heaters"]["bed"]["target"] == 60
    mark = len(sim.log)
    resp = daemon.post("/api/printer/cancel")
    assert resp.status_code == 202, resp.text
    assert daemon.wait_state(job["id"], "cancelled")["state"] == "cancelled"
    wait_status(daemon, lambda s: s["state"] == "idle", "the stop lines run", 30)

    after = sim.log[mark:]
    cmds = [e.cmd for e in after]
    for off in ("M104 T0 S0", "M104 T1 S0", "M140 S0"):
        assert off in cmds, f"{off} never reached the firmware: {cmds}"
    assert all(target == 0 for _, target in sim.firmware.temperatures().values())
    # the lift is straight up (no X Y or rotary change) to where nothing can touch the nozzle
    lift = next(e for e in after if e.after[2] > e.before[2] + 1)
    assert lift.after[:2] == lift.before[:2] and lift.after[3:5] == lift.before[3:5]
    assert lift.after[2] >= E3D_SAFE_Z - 1e-6
    # the machine's end script ran, its rotary move only once the nozzle was up there
    end = cmds.index("G0 A0")
    assert "M84" in cmds[end:] and "T-1" in cmds
    assert after[end].before[2] >= E3D_SAFE_Z - 1e-6
    # nothing of the job ran once the heaters were off
    first_off = cmds.index("M104 T0 S0")
    assert not any(c.startswith("G1 X") for c in cmds[first_off:])
    status = daemon.get("/api/c5xd/printer").json()
    assert status["state"] == "idle" and status["heaters"]["T1"]["target"] in (0, 0.0, None)


def test_a_pause_that_cannot_be_done_says_why_and_the_print_goes_on(daemon):
    daemon.wait_connected()
    sim = daemon.server.printer.sim
    # a firmware whose M114 names only X Y Z E (Klipper's form), and a job that never sets the
    # rotary axes: where A and B are cannot be known, so resuming could not restore them
    klipper_m114 = (lambda pos: f"X:{pos['X']:.3f} Y:{pos['Y']:.3f} Z:{pos['Z']:.3f} "
                                f"E:{pos['E']:.3f}")
    daemon.loop.call_soon_threadsafe(setattr, sim.firmware.dialect, "position", klipper_m114)
    job = daemon.post("/api/jobs", files={"gcode": ("plain.gcode", gcode_bytes(3000))}).json()
    daemon.wait_state(job["id"], "printing")
    daemon.wait_line(20)
    # the pause is answered at once; what it finds once the moves in flight ran is said in
    # the status (and the print_action event), and the print goes on
    resp = daemon.post("/api/printer/pause")
    assert resp.status_code == 202 and resp.json()["state"] == "pausing", resp.text
    status = wait_status(daemon, lambda s: s["job"]["action"] is not None, "the pause's end", 30)
    action = status["job"]["action"]
    assert action["action"] == "pause" and action["state"] == "failed", action
    message = action["error"]
    assert "cannot pause" in message and "A B" in message and "M114" in message
    assert message.count("cannot pause") == 1
    # not frozen: still printing, lines still going, and it finishes
    line = daemon.get("/api/c5xd/printer").json()["job"]["line"]
    assert daemon.get(f"/api/jobs/{job['id']}").json()["state"] == "printing"
    daemon.wait_line(line + 50)
    assert daemon.wait_state(job["id"], ("done", "failed"), timeout=60)["state"] == "done"
    assert daemon.get("/api/c5xd/printer").json()["state"] == "idle"


def test_the_next_job_starts_only_once_the_cancels_stop_lines_have_run(daemon):
    """A cancel ends the job at once (its state, the queue told), but its heaters-off, lift and
    end script still go out after that: the queue's next job must not start into them (its
    start script's heat-up would land between the end script's lines)."""
    daemon.wait_connected()
    sim = daemon.server.printer.sim
    first = daemon.post("/api/jobs", files={"gcode": ("hot.gcode", heated_job(20000))}).json()
    second = daemon.post("/api/jobs", files={"gcode": ("next.gcode",
                                                        b"M117 second job\n" + gcode_bytes(20))}).json()
    daemon.wait_state(first["id"], "printing")
    daemon.wait_line(40)
    mark = len(sim.log)
    assert daemon.post(f"/api/jobs/{first['id']}/cancel").status_code == 202
    assert daemon.wait_state(second["id"], ("done", "failed", "cancelled"), timeout=120)["state"] == "done"
    cmds = [e.cmd for e in sim.log[mark:]]
    begun = next(i for i, c in enumerate(cmds) if c.startswith("M117 second job"))
    # the end script's last line (motors off) went out before the next job's first
    assert "M84" in cmds[:begun], cmds[:begun + 1]
    assert not any(c.startswith(("M104 T0 S0", "M140 S0", "M84")) for c in cmds[begun:]), cmds[begun:]
