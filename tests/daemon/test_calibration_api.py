"""Calibration over HTTP: probe on the simulator, store with time/method/residuals, and apply the
current offsets to every job sliced afterwards (the job says which it used)."""
from __future__ import annotations

import pytest

from c5xd.printer.printer import Printer

from .conftest import FAST_SETTINGS, conformal_files


def test_probe_store_and_apply(daemon):
    daemon.wait_connected()
    daemon.post("/api/queue/pause")
    before = daemon.post("/api/jobs", files=conformal_files(settings=FAST_SETTINGS)).json()
    before = daemon.wait_state(before["id"], ("ready", "failed"), timeout=120)
    assert before["state"] == "ready", before["reason"]
    assert before["calibration"] is None

    names = [r["name"] for r in daemon.get("/api/calibration/routines").json()["routines"]]
    assert "platter_centre" in names
    resp = daemon.post("/api/calibration/run", json={"routine": "platter_centre"})
    assert resp.status_code == 201, resp.text
    cal = resp.json()
    # the simulated machine's platter centre sits off the nominal one by SIM_AS_BUILT
    dx, dy, _ = Printer.SIM_AS_BUILT["c_B"]
    cx, cy, _ = cal["offsets"]["c_B"]
    assert abs(cx - (150.0 + dx)) < 0.02 and abs(cy - (100.0 + dy)) < 0.02
    assert cal["method"] == "probe:platter_centre" and cal["time"] > 0
    assert len(cal["residuals"]) >= 3 and max(abs(r) for r in cal["residuals"]) < 0.02

    listing = daemon.get("/api/calibration").json()
    assert listing["current"]["id"] == cal["id"] and listing["history"][0]["id"] == cal["id"]

    after = daemon.post("/api/jobs", files=conformal_files(settings=FAST_SETTINGS)).json()
    after = daemon.wait_state(after["id"], ("ready", "failed"), timeout=120)
    assert after["state"] == "ready", after["reason"]
    assert after["calibration"]["id"] == cal["id"]
    assert after["calibration"]["offsets"]["c_B"] == cal["offsets"]["c_B"]
    g_before = daemon.get(before["files"]["gcode"]).text
    g_after = daemon.get(after["files"]["gcode"]).text
    assert g_before != g_after  # the moves follow the measured platter centre


def test_manual_offsets_and_errors(daemon):
    resp = daemon.post("/api/calibration", json={"offsets": {"tool_offsets": {"T1": [0, 0, 0.12]}},
                                                 "method": "feeler gauge"})
    assert resp.status_code == 201, resp.text
    first = resp.json()
    resp = daemon.post("/api/calibration", json={"offsets": {"c_B": [150.2, 100.1, 52.0]}})
    merged = resp.json()["offsets"]
    assert merged["tool_offsets"] == {"T1": [0, 0, 0.12]} and merged["c_B"] == [150.2, 100.1, 52.0]
    bad = daemon.post("/api/calibration", json={"offsets": {"warp": 1}})
    assert bad.status_code == 400 and "warp" in bad.json()["error"]["message"]
    bad = daemon.post("/api/calibration/run", json={"routine": "nope"})
    assert bad.status_code == 400 and "platter_centre" in bad.json()["error"]["message"]
    back = daemon.post(f"/api/calibration/{first['id']}/activate")
    assert back.status_code == 200
    assert daemon.get("/api/calibration").json()["current"]["id"] == first["id"]


def _assert_as_built_tilt_axis(cal):
    """The measured tilt axis is where the simulated machine really has it (SIM_AS_BUILT)."""
    _, dy, dz = Printer.SIM_AS_BUILT["c_A"]
    _, cy, cz = cal["offsets"]["c_A"]
    assert abs(cy - (100.0 + dy)) < 0.02 and abs(cz - (40.0 + dz)) < 0.02


def test_a_axis_with_params_finds_the_as_built_tilt_axis(daemon):
    daemon.wait_connected()
    resp = daemon.post("/api/calibration/run", json={
        "routine": "a_axis", "params": {"tilts": [-45, -30, 0, 30, 45]}})
    assert resp.status_code == 201, resp.text
    cal = resp.json()
    _assert_as_built_tilt_axis(cal)
    assert cal["details"]["measured"]["c_A"] == cal["offsets"]["c_A"]
    bad = daemon.post("/api/calibration/run", json={"routine": "a_axis", "params": {"tilts": [0]}})
    assert bad.status_code == 422 and "three or more" in bad.json()["error"]["message"]


def test_a_axis_with_no_params_works_on_the_configured_machine(daemon):
    """What the dashboard's button sends: the routine's own tilts (±60°) on the E3D cradle."""
    daemon.wait_connected()
    resp = daemon.post("/api/calibration/run", json={"routine": "a_axis"})
    assert resp.status_code == 201, resp.text
    cal = resp.json()
    _assert_as_built_tilt_axis(cal)
    assert max(cal["details"]["details"]["tilts"]) >= 60


def test_a_axis_on_the_klipper_build_measures_its_tilt_about_y(make_daemon):
    """The machine model says the Klipper cradle tilts about +Y, its motor the other way: the
    routine probes and fits in that frame, and finds the simulated machine as built."""
    d = make_daemon(machine="klipper-5axis")
    d.wait_connected()
    resp = d.post("/api/calibration/run", json={"routine": "a_axis"})
    assert resp.status_code == 201, resp.text
    cal = resp.json()
    dx, _, dz = Printer.SIM_AS_BUILT["c_A"]
    cx, _, cz = cal["offsets"]["c_A"]          # nominal (175, 175, 30); X is across the axis
    assert abs(cx - (175.0 + dx)) < 0.02 and abs(cz - (30.0 + dz)) < 0.02
    ux, uy, uz = cal["offsets"]["u_A"]
    assert uy > 0.9999 and abs(ux) < 1e-3 and abs(uz) < 1e-3
    assert d.server.machine.model.config.geometry.c_A[0] == cx   # applied to the machine


def test_tool_z_offset_works_on_a_cartesian_printer(make_daemon):
    """A plain 3-axis printer has no axis geometry, but its second hotend's height is measured
    all the same: the bed probed with each tool at its centre, stored under the tool's name."""
    from .test_machines import CARTESIAN
    d = make_daemon(machine=str(CARTESIAN))
    d.wait_connected()
    refused = d.post("/api/calibration/run", json={"routine": "a_axis"})
    assert refused.status_code == 409 and "no rotary axes" in refused.json()["error"]["message"]
    resp = d.post("/api/calibration/run", json={"routine": "tool_z_offset"})
    assert resp.status_code == 201, resp.text
    offset = resp.json()["offsets"]["tool_offsets"]["E1"]
    assert offset[2] == pytest.approx(Printer.SIM_AS_BUILT["tool_z_error"][1], abs=0.01)
    assert d.server.machine.model.config.tools[1].offset[2] == offset[2]
