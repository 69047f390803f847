"""A firmware that stops answering: the job fails, the printer says it is not ready, and no job
starts into it (idle, mid-print or with the job paused); once it answers again the queue goes on."""
from .conftest import gcode_bytes, holds_for, pause_print, wait_status


def submit(d, name, n_moves=50):
    resp = d.post("/api/jobs", files={"gcode": (f"{name}.gcode", gcode_bytes(n_moves))})
    assert resp.status_code == 201, resp.text
    return resp.json()


def held_for(d, job_id, seconds):
    """The job stays where it is (not printing) for ``seconds``."""
    holds_for(lambda: (lambda job: job if job["state"] in ("queued", "slicing", "ready") else None)(
        d.get(f"/api/jobs/{job_id}").json()), f"job {job_id} not printing", seconds, interval=0.1)


def hang(d):
    sim = d.server.printer.sim
    sim.faults.hang_at = sim.firmware.executed + 1     # nothing is answered from the next line on


def printing_with_one_waiting(d):
    first = submit(d, "first", 4000)
    d.wait_state(first["id"], "printing")
    wait_status(d, lambda s: s["job"] and s["job"]["line"] > 20, "under way")
    return first, submit(d, "second")


def test_an_idle_printer_that_stops_answering_is_not_ready_until_it_answers(make_daemon):
    d = make_daemon(**{"printer.timeout": 1.0})
    d.wait_connected()
    hang(d)
    status = wait_status(d, lambda s: s["state"] == "unresponsive", "unresponsive", 30)
    assert "does not answer" in status["error"] and status["connection"] == "connected"
    assert d.get("/api/printer").status_code == 409       # OctoPrint clients: not operational
    job = submit(d, "waits")
    held_for(d, job["id"], 3.0)                  # the job does not start into a hung firmware
    d.server.printer.sim.faults.hang_at = None   # the firmware answers again
    wait_status(d, lambda s: s["state"] in ("idle", "printing"), "answering again", 30)
    assert d.wait_state(job["id"], ("done", "failed"), timeout=60)["state"] == "done"


def test_a_firmware_that_hangs_mid_print_fails_the_job_and_nothing_follows(make_daemon):
    d = make_daemon(**{"printer.timeout": 1.0})
    d.wait_connected()
    first, second = printing_with_one_waiting(d)
    hang(d)
    failed = d.wait_state(first["id"], "failed", timeout=30)
    assert "no answer" in failed["reason"], failed["reason"]
    status = wait_status(d, lambda s: s["state"] == "unresponsive", "unresponsive", 30)
    assert status["job"] is None
    held_for(d, second["id"], 3.0)


def test_a_paused_job_on_a_firmware_that_hangs_fails_and_nothing_follows(make_daemon):
    d = make_daemon(**{"printer.timeout": 1.0})
    d.wait_connected()
    first, second = printing_with_one_waiting(d)
    pause_print(d)
    assert d.get(f"/api/jobs/{first['id']}").json()["state"] == "paused"
    hang(d)                                      # only the status polls go out now
    failed = d.wait_state(first["id"], "failed", timeout=30)
    assert "no answer" in failed["reason"], failed["reason"]
    wait_status(d, lambda s: s["state"] == "unresponsive", "unresponsive", 30)
    held_for(d, second["id"], 3.0)
