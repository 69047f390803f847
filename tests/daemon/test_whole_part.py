"""The whole part in one job (issue 16 item 5): a base part's planar G-code printed first, then
conformal layers on it, without anyone touching the printer; the mesh placed where the base was
printed, and a placement that disagrees with the base refused at submission."""
from __future__ import annotations

import json

import numpy as np
import pytest

from tests.slicer_gcode import prusa_style_disc

from .conftest import EXAMPLE, FAST_SETTINGS

# the E3D machine: platter centre at X 150 Y 100, its top at Z 52 (the base's Z offset)
CX, CY, Z0 = 150.0, 100.0, 52.0


def whole_part(settings: dict, base: str) -> dict:
    return {"mesh": ("buzzer.stl", (EXAMPLE / "buzzer.stl").read_bytes()),
            "boundary": ("boundary.json", (EXAMPLE / "boundary.json").read_bytes()),
            "settings": (None, json.dumps(settings)),
            "base": ("buzzer-base.gcode", base.encode())}


@pytest.mark.slow
def test_the_base_then_three_conformal_layers_to_done(daemon):
    daemon.wait_connected()
    # the buzzer's base as PrusaSlicer would print it: a 40 mm disc, 18 mm tall, 4 mm right of
    # the platter centre; the mesh as drawn is centred: placed onto the base, it moves 4 mm
    base = prusa_style_disc(CX + 4.0, CY, 20.0, 18.0, z0=Z0)
    resp = daemon.post("/api/jobs", files=whole_part({**FAST_SETTINGS, "layers": 3}, base))
    assert resp.status_code == 201, resp.text
    job = daemon.wait_state(resp.json()["id"], ("done", "failed"), timeout=300)
    assert job["state"] == "done", job["reason"]
    placed = job["report"]["gcode"]["placement"]
    assert placed["how"] == "base" and placed["matrix"][0][3] == pytest.approx(4.0, abs=1e-6)
    assert placed["base"]["worst_mm"] < 0.1
    assert job["sources"]["base"] == "buzzer-base.gcode" and "base" in job["files"]
    joined = job["report"]["gcode"]["base"]
    assert joined["homing_left_out"] >= 1 and joined["end_script_lines_left_out"] >= 3
    gcode = daemon.get(job["files"]["gcode"]).text
    commands = [ln.split(";")[0].strip() for ln in gcode.splitlines()]
    commands = [c for c in commands if c]
    assert job["progress"]["line"] == job["progress"]["total_lines"] == len(commands)
    # what the firmware did, in order: the base's extrusion, then the three layers; homed once,
    # at the start (never over the printed part), the base's end script never run
    cmds = [e.cmd for e in daemon.server.printer.sim.log]
    homes = [i for i, c in enumerate(cmds) if c.startswith("G28")]
    layers = [i for i, c in enumerate(cmds) if c.startswith("G1") and "A" in c and "E" in c]
    base_moves = [i for i, c in enumerate(cmds) if c.startswith("G2 ")]
    assert len(homes) == 1 and homes[0] < base_moves[0]
    assert base_moves and layers and base_moves[-1] < layers[0]
    assert "G1 Z82.000 F720" not in cmds  # the base's end-script lift (Z0 + 30)
    for k in (1, 2, 3):
        assert f"; layer {k} of 3" in gcode
    # the preview replays the whole file in the part's frame: the conformal layers' placement
    # is found though their header comes after the base's thousands of lines
    replay = daemon.get(f"/api/jobs/{job['id']}/paths.json")
    assert replay.status_code == 200, replay.text
    assert np.allclose(replay.json()["placement"], placed["matrix"], atol=1e-9)
    # ... and the base with them, where it printed: A and B at home until the layers turn them.
    # In the part's frame its perimeters are the mesh's rim (radius 20 less half a 0.45 mm
    # line, about the mesh's axis, not 4 mm off it), up to the mesh's 18 mm; the layers above
    end = next(i for i, ln in enumerate(gcode.splitlines(), 1) if "the base part ends here" in ln)
    points = [(p, n) for path in replay.json()["paths"] for p, n in zip(path["points"], path["lines"])]
    base = np.array([p for p, n in points if n <= end])
    layers = np.array([p for p, n in points if n > end])
    assert len(base) and len(layers), "the replay leaves the base out"
    rim = base[np.abs(np.hypot(base[:, 0], base[:, 1]) - 19.775) < 0.01]
    assert len(rim) > 1000 and rim[:, 2].max() == pytest.approx(18.0, abs=1e-6), len(rim)
    centre = (rim[:, :2].min(axis=0) + rim[:, :2].max(axis=0)) / 2
    assert np.abs(centre).max() < 0.05, centre
    assert layers[:, 2].min() > 12.0 and np.hypot(layers[:, 0], layers[:, 1]).max() < 20.0


@pytest.mark.parametrize("base, settings, message", [
    # the base printed 2 mm right of the centre, the mesh placed as drawn: refused
    (prusa_style_disc(CX + 2.0, CY, 20.0, 18.0, z0=Z0), {"placement": "identity"},
     "x min side is 2.0"),
    # a bigger part than the mesh (44 mm across): no placement makes them agree
    (prusa_style_disc(CX, CY, 22.0, 18.0, z0=Z0), {}, "x min side is 1.98 mm inside what the base"),
    # sliced for a bed at Z 0: below this platter
    (prusa_style_disc(CX, CY, 20.0, 18.0, z0=0.0), {}, "Z offset of 52 mm"),
])
@pytest.mark.slow
def test_a_base_that_disagrees_with_the_mesh_is_refused_at_submission(daemon, base, settings,
                                                                      message):
    resp = daemon.post("/api/jobs", files=whole_part({**FAST_SETTINGS, **settings}, base))
    assert resp.status_code == 400, resp.text
    assert message in resp.json()["error"]["message"], resp.json()
    assert resp.json()["error"]["code"] == "invalid_base", resp.json()
    assert daemon.get("/api/jobs").json()["jobs"] == []


@pytest.mark.slow
def test_a_whole_part_job_exports_and_imports_with_its_base(daemon):
    daemon.post("/api/queue/pause")
    base = prusa_style_disc(CX - 3.0, CY + 1.0, 20.0, 18.0, z0=Z0)
    job = daemon.post("/api/jobs", files=whole_part(FAST_SETTINGS, base)).json()
    job = daemon.wait_state(job["id"], ("ready", "failed"), timeout=180)
    assert job["state"] == "ready", job["reason"]
    bundle = daemon.get(f"/api/jobs/{job['id']}/export").content
    resp = daemon.post("/api/jobs/import", files={"bundle": ("job.zip", bundle)})
    assert resp.status_code == 201, resp.text
    again = daemon.wait_state(resp.json()["id"], ("ready", "failed"), timeout=180)
    assert again["state"] == "ready", again["reason"]
    assert daemon.get(again["files"]["base"]).text == base
    assert again["report"]["gcode"]["placement"]["matrix"] == job["report"]["gcode"]["placement"]["matrix"]
    assert daemon.get(again["files"]["gcode"]).text.count("\n") == daemon.get(job["files"]["gcode"]).text.count("\n")


def test_c5x_submit_sends_the_base_and_says_why_it_is_refused(daemon, tmp_path):
    """`c5x submit --base`: the base part's G-code goes with the mesh; one 2 mm taller than the
    mesh is refused in one line naming the side."""
    import subprocess
    import sys
    from tests.kinematics.test_placement import cura_style_box
    from .conftest import EXAMPLE
    tall = tmp_path / "taller-base.gcode"
    tall.write_text(cura_style_box(130.0, 80.0, 170.0, 120.0, height=20.0, z0=52.0))
    r = subprocess.run([sys.executable, "-m", "clients.cli", "submit", str(EXAMPLE / "buzzer.stl"), "--boundary",
                        str(EXAMPLE / "boundary.json"), "--layers", "3", "--base", str(tall), "--url", daemon.url],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and r.stderr.count("\n") == 1, r.stderr
    assert "z max side is 2.00 mm" in r.stderr and "what the base" in r.stderr, r.stderr
