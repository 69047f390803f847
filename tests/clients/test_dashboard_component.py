"""The dashboard's component in the daemon: its static files, and meshes as STL for the preview."""
from __future__ import annotations

import io
import json

import numpy as np
import trimesh

from .conftest import EXAMPLE, REPO


def test_static_files_are_served_from_the_dashboard_folder_only(start_daemon):
    d = start_daemon()
    root = d.get("/", allow_redirects=False)
    assert root.status_code == 302 and root.headers["Location"] == "/dashboard/"
    page = d.get("/dashboard/")
    assert page.status_code == 200 and "<canvas id=\"job-canvas\"" in page.text
    for name, ctype in (("app.js", "text/javascript"), ("view3d.js", "text/javascript"),
                        ("style.css", "text/css")):
        r = d.get(f"/dashboard/{name}")
        assert r.status_code == 200 and r.headers["Content-Type"].startswith(ctype)
        assert r.content == (REPO / "clients" / "dashboard" / name).read_bytes()
    for bad in ("..%2Fserver.py", ".hidden.js", "INSTALL.md", "nope.js"):
        r = d.get(f"/dashboard/{bad}")
        assert r.status_code == 404 and r.json()["error"]["code"] == "not_found", bad
    # No file of the page is fetched from anywhere but the daemon.
    for name in ("index.html", "app.js", "view3d.js", "style.css"):
        text = (REPO / "clients" / "dashboard" / name).read_text()
        assert "http://" not in text and "https://" not in text and "//cdn" not in text, name


def test_mesh_as_stl_for_any_upload_format(start_daemon, tmp_path):
    d = start_daemon()
    mesh = trimesh.load(EXAMPLE / "buzzer.stl")
    obj = tmp_path / "buzzer.obj"
    mesh.export(obj)
    r = d.post("/api/jobs", files={
        "mesh": ("buzzer.obj", obj.read_bytes()),
        "boundary": ("boundary.json", (EXAMPLE / "boundary.json").read_bytes()),
        "settings": (None, json.dumps({"width": 0.5}))})
    assert r.status_code == 201, r.text
    stl = d.get(f"/api/jobs/{r.json()['id']}/mesh.stl")
    assert stl.status_code == 200 and stl.headers["Content-Type"] == "model/stl"
    back = trimesh.load(io.BytesIO(stl.content), file_type="stl")
    assert len(back.faces) == len(mesh.faces)
    assert np.allclose(back.bounds, mesh.bounds, atol=1e-4)
    g = d.post("/api/jobs", files={"gcode": ("a.gcode", b"G28\nG1 X1\n")})
    r = d.get(f"/api/jobs/{g.json()['id']}/mesh.stl")
    assert r.status_code == 409 and "gcode job" in r.json()["error"]["message"]
    assert d.get("/api/jobs/nosuchjob000/mesh.stl").status_code == 404


def test_paths_replay_of_a_job_s_gcode(start_daemon):
    from .conftest import gcode_text
    d = start_daemon(autostart=False)
    g = d.post("/api/jobs", files={"gcode": ("a.gcode", gcode_text(50).encode())}).json()
    r = d.get(f"/api/jobs/{g['id']}/paths.json")
    assert r.status_code == 200 and r.headers["Content-Type"].startswith("application/json")
    body = r.json()
    assert body["frame"] == "part" and body["moves"] == 49   # 50 moves, the first from home
    assert all(len(p["points"]) == len(p["lines"]) == len(p["normals"]) for p in body["paths"])
    assert d.get(f"/api/jobs/{g['id']}/paths.json").json() == body     # kept beside the job
    travel = d.post("/api/jobs", files={"gcode": ("t.gcode", b"G28\nG1 X1 F3000\n")}).json()
    r = d.get(f"/api/jobs/{travel['id']}/paths.json")
    assert r.status_code == 409 and "no extruding moves" in r.json()["error"]["message"]
    assert d.get("/api/jobs/nosuchjob000/paths.json").status_code == 404
