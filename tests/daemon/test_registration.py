"""Registration against the simulator's real part: a buzzer shifted, tilted and warped, probed,
fitted and printed on; the wrong part refused before anything is extruded; a registration run
on its own and reused; kept over a restart.

The real daemon (its HTTP server, its slicing workers, the simulator on a pty) with
``simulator.part`` set to a deviated copy of the job's mesh, built here.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from c5xd.printer.connection import Connection
from kinematics.gcode_words import clean

from .conftest import EXAMPLE, FAST_SETTINGS, Daemon, conformal_files, holds_for, wait_until

pytestmark = pytest.mark.slow

SHIFT, TILT_DEG, WARP = 0.3, 0.6, 0.15
FIGURES = ("points", "rms_mm", "max_mm", "shift_mm", "rotation_deg", "deviation_max_mm", "seconds")


def deviated(path, shift=SHIFT, tilt_deg=TILT_DEG, warp=WARP):
    """The buzzer as it really came out: moved along X, tilted about X, its top warped up
    towards the rim (a bowl over the 20 mm radius)."""
    mesh = trimesh.load(EXAMPLE / "buzzer.stl")
    v = np.asarray(mesh.vertices, float).copy()
    v[:, 2] += warp * (v[:, 0] ** 2 + v[:, 1] ** 2) / 400.0 * (v[:, 2] > 1.0)
    c, s = np.cos(np.radians(tilt_deg)), np.sin(np.radians(tilt_deg))
    v = v @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]]).T + [shift, 0.0, 0.0]
    trimesh.Trimesh(v, mesh.faces, process=False).export(path)
    return path


def wrong_part(path):
    """A part that is not the buzzer: a plain 30 mm cylinder 10 mm tall, lower than its top."""
    trimesh.creation.cylinder(radius=15.0, height=10.0, sections=96).apply_translation(
        [0, 0, 5.0]).export(path)
    return path


def as_built(d) -> None:
    """The daemon calibrated to the simulated machine's true axes (what calibration would
    find), so the registration measures the part, not the machine."""
    shift = Connection.SIM_AS_BUILT
    g = d.server.machine.nominal.config.geometry
    offsets = {"c_A": [a + b for a, b in zip(g.c_A, shift["c_A"])],
               "c_B": [a + b for a, b in zip(g.c_B, shift["c_B"])]}
    assert d.post("/api/calibration", json={"offsets": offsets}).status_code == 201


def submit(d, settings=None) -> str:
    s = {**FAST_SETTINGS, "registration": "probe", **(settings or {})}
    resp = d.post("/api/jobs", files=conformal_files(settings=s))
    assert resp.status_code == 201, resp.text
    job = d.wait_state(resp.json()["id"], ("ready", "failed"), timeout=240)
    assert job["state"] == "ready", job["reason"]
    return job["id"]


def probes(d) -> int:
    return sum(1 for e in d.server.printer.sim.log if e.cmd.startswith("G38.2"))


def extrusions(d) -> list[str]:
    """Commands the simulator executed that moved the extruder forward."""
    out = []
    for e in d.server.printer.sim.log:
        if e.cmd.startswith(("G1", "G0", "G2", "G3")) and e.after[-1] > e.before[-1] + 1e-9:
            out.append(e.cmd)
    return out


@pytest.fixture
def real_part(tmp_path):
    return str(deviated(tmp_path / "real-buzzer.stl"))


def test_a_deviated_part_is_probed_fitted_and_printed_on(tmp_path, real_part):
    d = Daemon(tmp_path / "state", **{"simulator.part": real_part, "queue.autostart": False}).start()
    try:
        d.wait_connected()
        as_built(d)
        job_id = submit(d)
        unregistered = d.get(f"/api/jobs/{job_id}/files/gcode").text
        assert d.post(f"/api/jobs/{job_id}/start").status_code == 200
        job = d.wait_state(job_id, ("done", "failed", "cancelled"), timeout=600)
        assert job["state"] == "done", job["reason"]
        reg = job["report"]["registration"]
        for key in FIGURES:
            assert key in reg, (key, reg)
        assert 8 <= reg["points"] <= 60 and reg["probes"] <= 60
        assert probes(d) == reg["probes"]
        # the part was found moved and warped (how the pose and the field share a dome's
        # tilt is the fit's to choose: the surface they give is what is checked below)
        assert 0.1 < reg["shift_mm"] < 1.0 and reg["rotation_deg"] > 0.1
        assert 0.03 < reg["deviation_max_mm"] < 0.3
        assert reg["rms_mm"] < 0.02 and not reg["reused"]
        assert reg["probe_seconds_machine"] < 600
        printed = d.get(f"/api/jobs/{job_id}/files/gcode").text
        assert printed != unregistered
        assert d.get(f"/api/jobs/{job_id}/files/nominal").text == unregistered
        # the extrusions the simulator executed, after the probing, are the corrected file's
        sent = [e.cmd for e in d.server.printer.sim.log]
        last_probe = max(i for i, c in enumerate(sent) if c.startswith("G38.2"))
        # probed once homed and heated, as the job's start script does it
        first_probe = min(i for i, c in enumerate(sent) if c.startswith("G38.2"))
        assert "G28" in sent[:first_probe]
        assert {"M116 P1", "M190 S60.0"} <= set(sent[:first_probe]), sent[:first_probe][:12]
        extruded = [c for c in sent[last_probe:] if " E" in c]
        in_file = [c for c in map(clean, printed.splitlines()) if " E" in c]
        assert extruded and extruded == in_file
        stored = d.get(f"/api/jobs/{job_id}/files/registration").json()
        assert len(stored["points"]) == len(stored["nominal"]) == len(stored["deviation_mm"])
        mesh = trimesh.load(EXAMPLE / "buzzer.stl", process=False)
        assert len(stored["face_deviation_mm"]) == len(mesh.faces)
        # the touches, by forward kinematics, lie on the real part (its 3 µm of probe noise)
        real = trimesh.load(real_part, process=False)
        touched = np.array([p for p in stored["points"] if p is not None and p[0] is not None])
        assert len(touched) == reg["probes"]
        assert np.abs(trimesh.proximity.closest_point(real, touched)[1]).max() < 0.015
        # and the surface the layer was sliced on is the real one, where the mesh is not
        from slicing.registration import Registration
        corrected = Registration.from_json(stored["registration"]).apply_mesh(mesh)
        v = np.asarray(mesh.vertices)
        region = np.flatnonzero((np.hypot(v[:, 0], v[:, 1]) < 17.0) & (v[:, 2] > 12.6))[::7]
        before = trimesh.proximity.closest_point(real, v[region])[1]
        after = trimesh.proximity.closest_point(real, np.asarray(corrected.vertices)[region])[1]
        assert np.percentile(before, 90) > 0.15      # a dome moved sideways is off mostly at its sides
        assert np.percentile(after, 99) < 0.03 and np.median(after) < 0.01, \
            (np.median(after), np.percentile(after, 99))
    finally:
        d.stop()


def test_the_wrong_part_is_refused_before_anything_is_extruded(tmp_path):
    part = str(wrong_part(tmp_path / "cylinder.stl"))
    d = Daemon(tmp_path / "state", **{"simulator.part": part, "queue.autostart": False}).start()
    try:
        d.wait_connected()
        as_built(d)
        job_id = submit(d)
        assert d.post(f"/api/jobs/{job_id}/start").status_code == 200
        job = d.wait_state(job_id, ("done", "failed", "cancelled"), timeout=600)
        assert job["state"] == "failed"
        assert "registration" in job["reason"] and "nothing was printed" in job["reason"]
        assert probes(d) > 0
        assert extrusions(d) == []
        # as every stop path: heaters off, the nozzle lifted clear
        heaters = d.server.printer.sim.firmware.heaters
        assert all(target == 0.0 for _, target, _ in heaters.values()), heaters
        assert d.server.printer.sim.firmware.pos["Z"] >= 60.0
    finally:
        d.stop()


def test_register_on_its_own_is_reused_by_the_print_and_kept_over_a_restart(tmp_path, real_part):
    opts = {"simulator.part": real_part, "queue.autostart": False}
    d = Daemon(tmp_path / "state", **opts).start()
    try:
        d.wait_connected()
        as_built(d)
        job_id = submit(d)
        resp = d.post(f"/api/jobs/{job_id}/register")
        assert resp.status_code == 201, resp.text
        reg = resp.json()["registration"]
        assert reg["probes"] == probes(d) and not reg["reused"]
        firmware = d.server.printer.sim.firmware
        assert all(target == 0.0 for _, target, _ in firmware.heaters.values())
        job = d.get(f"/api/jobs/{job_id}").json()
        assert job["state"] == "ready" and job["report"]["registration"]["key"] == reg["key"]
        corrected = d.get(f"/api/jobs/{job_id}/files/gcode").text
        assert corrected != d.get(f"/api/jobs/{job_id}/files/nominal").text

        # a second job of the same part, printed: nothing moved, so no probe touches the part
        again = submit(d)
        before = probes(d)
        assert d.post(f"/api/jobs/{again}/start").status_code == 200
        done = d.wait_state(again, ("done", "failed", "cancelled"), timeout=600)
        assert done["state"] == "done", done["reason"]
        assert probes(d) == before
        assert done["report"]["registration"]["reused"] is True
        assert done["report"]["registration"]["key"] == reg["key"]
        assert d.get(f"/api/jobs/{again}/files/gcode").text == corrected

        # the link opened again (the firmware may have rebooted, its homing lost): a move too
        assert d.post("/api/printer/connect").status_code in (200, 202)
        d.wait_connected()
        third = submit(d)
        assert d.post(f"/api/jobs/{third}/start").status_code == 200
        done = d.wait_state(third, ("done", "failed", "cancelled"), timeout=600)
        assert done["state"] == "done", done["reason"]
        assert done["report"]["registration"]["reused"] is False
        assert probes(d) > before and done["report"]["registration"]["key"] != reg["key"]

        # a new calibration is a move: the next registration probes again
        assert d.post("/api/calibration", json={"offsets": {"tool_offsets": {"T1": [0, 0, 0.1]}}}
                      ).status_code == 201
        assert d.server.registration.valid == {}
    finally:
        d.stop()

    d2 = Daemon(tmp_path / "state", **opts).start()
    try:
        job = d2.get(f"/api/jobs/{job_id}").json()
        assert job["report"]["registration"]["key"] == reg["key"]
        assert d2.get(f"/api/jobs/{job_id}/files/gcode").text == corrected
        kept = d2.get(f"/api/jobs/{job_id}/files/registration").json()
        assert kept["summary"]["key"] == reg["key"]
        # a restart is a move too (what happened to the machine meanwhile is not known)
        assert d2.server.registration.valid == {}
    finally:
        d2.stop()


def test_registration_setting_and_sim_part_are_checked(tmp_path, daemon):
    bad = daemon.post("/api/jobs", files=conformal_files(settings={**FAST_SETTINGS,
                                                                   "registration": "yes"}))
    assert bad.status_code == 400 and "registration" in bad.json()["error"]["message"], bad.text
    from c5xd.config import ConfigError, load_config
    with pytest.raises(ConfigError, match="simulator.part"):
        load_config(None, {"simulator.part": str(tmp_path / "missing.stl")})
    with pytest.raises(ConfigError, match="simulator.part"):
        load_config(None, {"simulator.part": str(tmp_path / "part.txt")})
    job = json.loads(daemon.post("/api/jobs", files=conformal_files(settings=FAST_SETTINGS)).text)
    assert job["settings"]["registration"] == "off"


def test_a_cancel_while_probing_stops_the_probe_and_prints_nothing(tmp_path, real_part):
    # slow enough (10 times real speed: a probe about a second) to cancel mid-probing
    d = Daemon(tmp_path / "state", **{"simulator.part": real_part, "queue.autostart": False,
                                      "simulator.speed": 10.0}).start()
    try:
        d.wait_connected()
        as_built(d)
        job_id = submit(d)
        assert d.post(f"/api/jobs/{job_id}/start").status_code == 200
        wait_until(lambda: probes(d), "two probes", 240, until=lambda n: n >= 2)
        resp = d.post(f"/api/jobs/{job_id}/cancel")
        # answered at once, the job printing (its probing under way); the probe stops after it
        assert resp.status_code == 202 and resp.json()["state"] == "printing", resp.text
        job = d.wait_state(job_id, ("cancelled", "failed", "done"), timeout=120)
        assert job["state"] == "cancelled", job["reason"]
        assert "while probing" in job["reason"] and "nothing was printed" in job["reason"]
        stopped_at = probes(d)
        assert stopped_at < 20
        holds_for(lambda: probes(d) == stopped_at, "no probe after the cancel", 1.0)
        assert extrusions(d) == []
        firmware = d.server.printer.sim.firmware
        assert all(target == 0.0 for _, target, _ in firmware.heaters.values())
        assert firmware.pos["Z"] >= 60.0
    finally:
        d.stop()


def test_registration_needs_a_probe_tool(make_daemon):
    d = make_daemon(machine="klipper-5axis")      # its tools all print: nothing to probe with
    resp = d.post("/api/jobs", files=conformal_files(settings={**FAST_SETTINGS,
                                                               "registration": "probe"}))
    assert resp.status_code == 400, resp.text
    err = resp.json()["error"]
    assert err["code"] == "invalid_settings" and "probe tool" in err["message"], err
