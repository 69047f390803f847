"""A tool-path file (edited or not) and its mesh through HTTP (issue 16 item 6, the API side of
`c5x gcode`): G-code with the same checks, as a job that prints; an allowed collision recorded."""
from __future__ import annotations

import io
import json

import pytest
import trimesh

from slicing import slice_files

from .conftest import EXAMPLE


def _stl(mesh) -> bytes:
    buf = io.BytesIO()
    mesh.export(buf, file_type="stl")
    return buf.getvalue()


@pytest.mark.slow
def test_an_edited_tool_path_becomes_a_job_that_prints(daemon):
    tp = slice_files(EXAMPLE / "buzzer.stl", EXAMPLE / "boundary.json", {"join_contours": False}).to_dict()
    tp["paths"] = tp["paths"][1:]                    # the user's edit: the outer ring left out
    for p in tp["paths"]:
        p["speeds"] = [0.9 * v for v in p["speeds"]]
    resp = daemon.post("/api/jobs", data={"settings": json.dumps({"tool": "T0"}), "print": "true"},
                       files={"toolpath": ("edited.json", json.dumps(tp).encode()),
                              "mesh": ("buzzer.stl", (EXAMPLE / "buzzer.stl").read_bytes())})
    assert resp.status_code == 201, resp.text
    job = resp.json()
    assert job["kind"] == "gcode" and job["sources"]["toolpath"] == "edited.json"
    done = daemon.wait_state(job["id"], ["done"], timeout=240)
    gcode = daemon.get(f"/api/jobs/{job['id']}/files/gcode").text
    assert gcode.count("; path ") == len(tp["paths"]) and "\nT0\n" in gcode
    report = done["report"]["gcode"]
    assert report["paths"] == len(tp["paths"]) and report["verify"]["offset_error_mm"]["worst"] <= 0.01


def _beside_a_wall():
    pts = [[0, 0, 5.0], [1, 0, 5.0], [2, 0, 5.0]]
    tp = {"units": "mm", "frame": "part", "paths": [
        {"kind": "infill", "points": pts, "normals": [[0, 0, 1]] * 3, "widths": [0.5] * 3,
         "heights": [0.2] * 3, "speeds": [20.0] * 3}]}
    slab = trimesh.creation.box(bounds=[[-5.0, -5.0, 0.0], [2.8, 5.0, 5.0]])
    tall = trimesh.creation.box(bounds=[[3.0, -10.0, 0.0], [4.0, 10.0, 30.0]])
    return json.dumps(tp).encode(), _stl(trimesh.util.concatenate([slab, tall]))


def test_a_collision_is_a_400_unless_allowed_and_then_on_record(daemon):
    tp, wall = _beside_a_wall()
    files = {"toolpath": ("tp.json", tp), "mesh": ("wall.stl", wall)}
    resp = daemon.post("/api/jobs", files=files)
    assert resp.status_code == 400, resp.text
    err = resp.json()["error"]
    assert err["code"] == "invalid_toolpath"
    assert "tool-path 'tp.json': collision at travel to path 0: head solid 'heater block' hits the part" in err["message"]
    resp = daemon.post("/api/jobs", data={"settings": json.dumps({"allow_collision": True})}, files=files)
    assert resp.status_code == 201, resp.text
    job = resp.json()
    assert job["report"]["gcode"]["collision"]["allowed"] is True
    header = daemon.get(f"/api/jobs/{job['id']}/files/gcode").text.split("\nG", 1)[0]
    assert "WARNING: collision allowed by the user: at travel to path 0: head solid 'heater block'" in header


def test_bad_tool_path_jobs_are_400s_naming_what(daemon):
    tp, wall = _beside_a_wall()
    cases = [
        ({"toolpath": ("tp.json", b"{paths: ["), "mesh": ("wall.stl", wall)}, None, "tool-path 'tp.json': not a JSON"),
        ({"toolpath": ("tp.json", b'{"paths": [{"kind": "infill"}]}'), "mesh": ("wall.stl", wall)}, None,
         "paths[0]: missing 'points'"),
        ({"toolpath": ("tp.json", tp)}, None, "the part mesh is missing"),
        ({"toolpath": ("tp.json", tp), "mesh": ("wall.stl", wall)}, {"width": 0.6}, "setting 'width': not an option"),
        ({"toolpath": ("tp.json", tp), "mesh": ("wall.stl", wall)}, {"tool": "T7"}, "setting 'tool'"),
        ({"toolpath": ("tp.json", tp), "mesh": ("wall.stl", wall)}, {"allow_collision": "yes"},
         "setting 'allow_collision'"),
    ]
    for files, settings, said in cases:
        data = {"settings": json.dumps(settings)} if settings is not None else {}
        resp = daemon.post("/api/jobs", data=data, files=files)
        assert resp.status_code == 400 and said in resp.json()["error"]["message"], (said, resp.text)
