"""The machine model is read once, when the daemon starts, and every part uses that one: the
slicing workers, the submission checks, the calibration store. A machine file edited (or broken)
under a running daemon changes nothing until the next start, instead of reaching the slicer
while the printer side still runs on the file as it was."""
from __future__ import annotations

from .conftest import FAST_SETTINGS, REPO, conformal_files


def test_the_daemon_runs_on_the_model_it_started_with(make_daemon, tmp_path):
    machine = tmp_path / "machine.yaml"
    machine.write_text((REPO / "config" / "e3d-toolchanger.yaml").read_text())
    d = make_daemon(**{"machine": str(machine), "queue.autostart": False})
    machine.write_text("kind: [not, a, machine\n")   # broken after the start

    offsets = {"c_B": [150.2, 100.1, 52.0]}   # the platter measured 0.2 mm off
    resp = d.post("/api/calibration", json={"offsets": offsets})
    assert resp.status_code == 201, resp.text
    job = d.post("/api/jobs", files=conformal_files(settings=FAST_SETTINGS)).json()
    job = d.wait_state(job["id"], ("ready", "failed"), timeout=180)
    assert job["state"] == "ready", job["reason"]
    assert job["calibration"]["offsets"] == offsets    # sliced on the calibrated model
