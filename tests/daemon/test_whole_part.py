"""The whole part in one job through HTTP (issue 16 item 5): a slicer's planar G-code of the base
part printed first, then three conformal layers on it, to done on the simulator; a placement 2 mm
off what the base printed refused with the side named."""
from __future__ import annotations

import json

import numpy as np

from tests.kinematics.test_placement import cura_style_box

from .conftest import EXAMPLE

# the buzzer (a cylinder of radius 20, 18 mm tall, drawn standing on z = 0) as Cura sliced it on
# the E3D's bed, centred on the B axis (machine X 150, Y 100; the platter's top at Z 52): its
# bounding box, as a box of walls and fill
BASE = cura_style_box(130.0, 80.0, 170.0, 120.0, height=18.0, z0=52.0)


def _files(settings, base=BASE):
    return {"mesh": ("buzzer.stl", (EXAMPLE / "buzzer.stl").read_bytes()),
            "boundary": ("boundary.json", (EXAMPLE / "boundary.json").read_bytes()),
            "settings": (None, json.dumps(settings)), "base": ("buzzer-base.gcode", base.encode())}


def test_base_then_three_layers_to_done_and_a_2mm_mismatch_refused(daemon):
    shifted = np.eye(4)
    shifted[0, 3] = 2.0      # the mesh 2 mm further along x than the base was printed
    resp = daemon.post("/api/jobs", files=_files({"layers": 3, "placement": shifted.tolist()}))
    assert resp.status_code == 400, resp.text
    err = resp.json()["error"]
    assert err["code"] == "invalid_placement", err
    # both x sides are 2 mm off (one beyond, one inside): either is named
    assert err["message"].startswith("base 'buzzer-base.gcode': placement: the mesh's x m"), err
    assert "side is 2.00 mm" in err["message"] and "what the base G-code printed (allowed 1 mm)" in err["message"]

    resp = daemon.post("/api/jobs", files=_files({"layers": 3}), data={"print": "true"})
    assert resp.status_code == 201, resp.text
    job = daemon.wait_state(resp.json()["id"], ["done"], timeout=400)
    assert job["sources"]["base"] == "buzzer-base.gcode"
    report = job["report"]
    assert [l["layer"] for l in report["slicing"]["layers"]] == [1, 2, 3]
    assert report["gcode"]["placement"]["how"] == "base"
    assert report["gcode"]["placement"]["base"]["moves"] > 0
    gcode = daemon.get(f"/api/jobs/{job['id']}/files/gcode").text
    base_end = gcode.index("; ---- c5xd: the base part is printed")
    assert gcode[:base_end].rstrip("\n") == BASE.rstrip("\n")          # the base, as uploaded, first
    after = gcode[base_end:]
    assert [after.index(f"; layer {k} of 3") for k in (1, 2, 3)] == sorted(after.index(f"; layer {k} of 3") for k in (1, 2, 3))
    # every line of it was sent and acknowledged: the base's and the layers'
    commands = [l for l in gcode.splitlines() if l.split(";", 1)[0].strip()]
    assert report["print"]["acked"] == report["print"]["lines"] == len(commands), report["print"]


def test_c5x_submit_sends_the_base_and_says_why_it_is_refused(daemon, tmp_path):
    import subprocess
    import sys
    tall = tmp_path / "taller-base.gcode"   # a base printed 2 mm taller than the mesh
    tall.write_text(cura_style_box(130.0, 80.0, 170.0, 120.0, height=20.0, z0=52.0))
    r = subprocess.run([sys.executable, "-m", "clients.cli", "submit", str(EXAMPLE / "buzzer.stl"), "--boundary",
                        str(EXAMPLE / "boundary.json"), "--layers", "3", "--base", str(tall), "--url", daemon.url],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and r.stderr.count("\n") == 1, r.stderr
    assert "base 'taller-base.gcode': placement: the mesh's z max side is 2.00 mm inside what the base" in r.stderr
