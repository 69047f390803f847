"""Every shipped machine config, and a cartesian one, end to end through HTTP on the simulator:
a conformal job sliced and printed, paused (the position recorded by the machine's own letters,
the nozzle lifted clear of the part), resumed to done; a job cancelled (every heater off, the
nozzle lifted); an emergency stop and a reconnect; calibration where the kind has it."""
from __future__ import annotations

import json

import numpy as np
import pytest

from c5xd.printer.printer import Printer

from .conftest import (FAST_SETTINGS, REPO, conformal_files, holds_for, pause_print, wait_status,
                       wait_until)

CARTESIAN = REPO / "tests" / "daemon" / "machines" / "cartesian.yaml"
MACHINES = {
    "e3d-toolchanger": (REPO / "config" / "e3d-toolchanger.yaml", "XYZAB", ["T0", "T1", "bed"]),
    "e3d-toolchanger-urdf": (REPO / "config" / "e3d-toolchanger-urdf.yaml", "XYZAB",
                             ["T0", "T1", "bed"]),
    "open5x-prusa": (REPO / "config" / "open5x-prusa.yaml", "XYZUV", ["T0", "bed"]),
    "klipper-5axis": (REPO / "config" / "klipper-5axis.yaml", "XYZBC", ["T0", "bed"]),
    "cartesian": (CARTESIAN, "XYZ", ["E0", "E1", "bed"]),
}


def test_every_shipped_config_is_covered_here():
    shipped = {p.stem for p in (REPO / "config").glob("*.yaml") if p.stem != "c5xd"}
    assert shipped == set(MACHINES) - {"cartesian"}


def slab_files(tmp_path) -> dict:
    """A flat-topped slab in the middle of the cartesian bed, a 10 mm circle on its top: the
    conformal job a 3-axis machine can print (the surface faces straight up)."""
    import trimesh
    box = trimesh.creation.box((60.0, 60.0, 10.0))
    box.apply_translation((110.0, 110.0, 5.0))
    v, f = trimesh.remesh.subdivide_to_size(box.vertices, box.faces, 1.5)
    path = tmp_path / "slab.stl"
    trimesh.Trimesh(v, f).export(path)
    t = np.linspace(0.0, 2 * np.pi, 64, endpoint=False)
    loop = [[110 + 10 * np.cos(a), 110 + 10 * np.sin(a), 10.0] for a in t]
    return {"mesh": ("slab.stl", path.read_bytes()),
            "boundary": ("slab.json", json.dumps({"boundaries": [loop]})),
            "settings": (None, json.dumps(FAST_SETTINGS))}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(MACHINES))
def test_machine_end_to_end(name, make_daemon, tmp_path):
    path, letters, heaters = MACHINES[name]
    # The slab's job is 1,874 lines of 18 s planned: at the tests' simulator speed (200) its
    # print is as short as the link makes it (0.7-1.9 s at load 8, a fraction of that quiet),
    # and the pause, the cancel and the stop below must land while it prints. At 10 its moves
    # take 1.8 s however fast the link (the buzzer's: 9,306 lines, 1.2 s or more at 200)
    speed = {"simulator.speed": 10.0} if name == "cartesian" else {}
    d = make_daemon(machine=str(path), **speed)
    status = d.wait_connected()
    assert [a["letter"] for a in status["axes"]] == list(letters)
    assert list(status["position"]) == list(letters)
    assert list(status["heaters"]) == heaters
    machine, sim = d.server.machine, d.server.printer.sim

    # -- a conformal job, sliced and printed; paused and resumed on the way ----------------
    files = slab_files(tmp_path) if name == "cartesian" else conformal_files(settings=FAST_SETTINGS)
    job = d.post("/api/jobs", files=files).json()
    job = d.wait_state(job["id"], ("printing", "failed"), timeout=180)
    assert job["state"] == "printing", job["reason"]
    gcode = d.get(job["files"]["gcode"]).text
    start_lines = len([ln for ln in machine.model.config.gcode.start.splitlines() if ln.strip()])
    wait_status(d, lambda s: s["job"] and s["job"]["line"] > start_lines + 30, "past the start script")
    mark = len(sim.log)
    pause_print(d)
    assert d.get(f"/api/jobs/{job['id']}").json()["state"] == "paused"
    paused = d.get("/api/c5xd/printer").json()
    saved = paused["job"]["paused_at"]
    assert set(saved) == set(letters) | {"E"} and None not in saved.values()
    # the position recorded is where the firmware was when the pause moves began
    retract = next(e for e in sim.log[mark:] if e.cmd.startswith("G1 E-"))
    assert list(retract.before[:len(letters)]) == pytest.approx([saved[a] for a in letters])
    # lifted straight up (no X Y or rotary change) to where nothing reaches the nozzle
    geom = machine.pause_geometry()
    lift_z = geom.lift_height(saved["Z"])
    assert lift_z >= min(geom.safe_z, geom.z_max) or not machine.rotary
    assert lift_z >= saved["Z"] + geom.lift or lift_z == geom.z_max
    top = wait_status(d, lambda s: s["position"]["Z"] is not None
                   and s["position"]["Z"] >= lift_z - 1e-3, "lifted")
    assert all(top["position"][a] == pytest.approx(saved[a]) for a in letters if a != "Z")
    line = paused["job"]["line"]
    holds_for(lambda: d.get("/api/c5xd/printer").json()["job"]["line"] == line,
              "the paused line", 0.3)                                 # really held, for a while
    assert d.post("/api/printer/resume").status_code == 200
    job = d.wait_state(job["id"], ("done", "failed"), timeout=180)
    assert job["state"] == "done", job["reason"]
    n_commands = sum(1 for ln in gcode.splitlines() if ln.split(";")[0].strip())
    assert job["progress"]["line"] == job["progress"]["total_lines"] == n_commands

    # -- the same G-code again, cancelled: every heater off, the nozzle lifted ---------------
    again = d.post("/api/jobs", files={"gcode": ("again.gcode", gcode.encode())}).json()
    d.wait_state(again["id"], "printing")
    wait_status(d, lambda s: s["job"] and s["job"]["line"] > start_lines + 30, "past the start script")
    mark = len(sim.log)
    assert d.post("/api/printer/cancel").status_code == 202
    assert d.wait_state(again["id"], "cancelled")["state"] == "cancelled"
    wait_status(d, lambda s: s["state"] == "idle", "the stop lines run", 30)
    after = sim.log[mark:]
    assert all(target == 0 for _, target in sim.firmware.temperatures().values())
    lift = next(e for e in after if e.after[2] > e.before[2] + 0.5)
    assert lift.after[:2] == lift.before[:2]
    assert lift.after[2] >= min(geom.safe_z, geom.z_max) or not machine.rotary
    # the status polls the heaters every 2 s
    wait_status(d, lambda s: s["state"] == "idle" and all(h["target"] in (0, None)
                                                       for h in s["heaters"].values()),
             "idle with every heater off", timeout=10)

    # -- emergency stop, then reconnect -----------------------------------------------------
    third = d.post("/api/jobs", files={"gcode": ("third.gcode", gcode.encode())}).json()
    d.wait_state(third["id"], "printing")
    resp = d.post("/api/printer/emergency_stop")
    assert resp.status_code == 200 and resp.json()["state"] == "halted"
    assert "emergency stop" in d.wait_state(third["id"], "failed")["reason"]
    # M112 is on the wire when the daemon answers; the board reads it a moment later (its
    # simulator runs on the link's thread, which may not have had its next turn yet)
    wait_until(lambda: sim.firmware.halted, "the board halted", 2.0, interval=0.01)
    resp = d.post("/api/printer/connect")
    assert resp.status_code == 200 and resp.json()["state"] == "idle", resp.text

    # -- calibration, where the kind has it ---------------------------------------------------
    resp = d.post("/api/calibration/run", json={"routine": "platter_centre"})
    if not machine.rotary:
        assert resp.status_code == 409 and "no rotary axes" in resp.json()["error"]["message"]
        return
    assert resp.status_code == 201, resp.text
    nominal = machine.nominal.config.geometry.c_B
    dx, dy, _ = Printer.SIM_AS_BUILT["c_B"]
    cx, cy, _ = resp.json()["offsets"]["c_B"]
    assert abs(cx - (nominal[0] + dx)) < 0.02 and abs(cy - (nominal[1] + dy)) < 0.02
    # the machine component re-derived the model: pauses now clear the part where it really is
    assert machine.model.config.geometry.c_B[0] == pytest.approx(cx)
