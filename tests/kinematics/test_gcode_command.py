"""`c5x gcode`: a tool-path file, edited or not, into G-code with slicing's own checks; an allowed
collision stays on record in the report and the G-code header."""
import json
import subprocess
import sys

import pytest
import trimesh

from tests.kinematics.conftest import machine_path

EXAMPLE_STL = "examples/buzzer/buzzer.stl"


def c5x(*args, cwd):
    return subprocess.run([sys.executable, "-m", "clients.cli", *args], capture_output=True,
                          text=True, timeout=300, cwd=cwd)


@pytest.mark.slow
def test_an_edited_buzzer_tool_path_becomes_gcode_that_verifies(tmp_path):
    from pathlib import Path
    repo = Path(__file__).resolve().parents[2]
    stl, tp = str(repo / EXAMPLE_STL), tmp_path / "buzzer.json"
    r = c5x("slice", stl, "--boundary", str(repo / "examples/buzzer/boundary.json"),
            "--pattern", "contour", "--no-join", "--toolpath", str(tp), cwd=tmp_path)   # a path per ring
    assert r.returncode == 0, r.stderr
    data = json.loads(tp.read_text())
    # the user's edit: the outermost ring dropped, every remaining bead 10 % slower
    kept = data["paths"][1:]
    for p in kept:
        p["speeds"] = [0.9 * v for v in p["speeds"]]
    data["paths"] = kept
    edited = tmp_path / "edited.json"
    edited.write_text(json.dumps(data))
    out = tmp_path / "edited.gcode"
    r = c5x("gcode", str(edited), "--mesh", stl, "--machine", "e3d-toolchanger", "--gcode", str(out),
            cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["paths"] == len(kept) and summary["collision"] is None
    assert summary["worst_deviation_mm"] <= 0.01 and summary["filament_mm"] > 0
    assert "WARNING: collision" not in out.read_text()
    v = c5x("verify", stl, "--machine", "e3d-toolchanger", "--gcode", str(out), "--toolpath", str(edited),
            cwd=tmp_path)
    assert v.returncode == 0 and json.loads(v.stdout)["ok"], v.stdout[-2000:]


def _flat_toolpath(path):
    pts = [[0, 0, 5.0], [1, 0, 5.0], [2, 0, 5.0]]
    path.write_text(json.dumps({"units": "mm", "frame": "part", "paths": [
        {"kind": "infill", "points": pts, "normals": [[0, 0, 1]] * 3, "widths": [0.5] * 3,
         "heights": [0.2] * 3, "speeds": [20.0] * 3}]}))


def test_a_collision_is_refused_unless_allowed_and_then_recorded(tmp_path):
    tp, wall, out = tmp_path / "tp.json", tmp_path / "wall.stl", tmp_path / "out.gcode"
    _flat_toolpath(tp)
    # the beads lie on a slab's top at z = 5; a wall beside it stands in the heater block's way
    slab = trimesh.creation.box(bounds=[[-5.0, -5.0, 0.0], [2.8, 5.0, 5.0]])
    tall = trimesh.creation.box(bounds=[[3.0, -10.0, 0.0], [4.0, 10.0, 30.0]])
    trimesh.util.concatenate([slab, tall]).export(wall)
    machine = str(machine_path("e3d-toolchanger.yaml"))
    r = c5x("gcode", str(tp), "--mesh", str(wall), "--machine", machine, "--gcode", str(out), cwd=tmp_path)
    assert r.returncode == 2 and not out.exists()
    assert r.stderr.count("\n") == 1 and "collision at travel to path 0: head solid 'heater block' hits the part" in r.stderr
    r = c5x("gcode", str(tp), "--mesh", str(wall), "--machine", machine, "--gcode", str(out),
            "--allow-collision", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    col = json.loads(r.stdout)["collision"]
    assert col["allowed"] and col["first"]["solid"] == "heater block"
    header = out.read_text().split("\nG", 1)[0]
    assert "WARNING: collision allowed by the user: at travel to path 0: head solid 'heater block' hits the part" in header


@pytest.mark.slow
def test_bad_tool_path_files_are_one_line(tmp_path):
    wall = tmp_path / "wall.stl"
    trimesh.creation.box(extents=[5, 5, 5]).export(wall)
    cases = {"missing.json": None, "notjson.json": "{paths: [", "empty.json": "{}",
             "nofield.json": json.dumps({"paths": [{"kind": "infill", "points": [[0, 0, 0]]}]})}
    for name, text in cases.items():
        f = tmp_path / name
        if text is not None:
            f.write_text(text)
        r = c5x("gcode", str(f), "--mesh", str(wall), "--machine", "e3d-toolchanger",
                "--gcode", str(tmp_path / "o.gcode"), cwd=tmp_path)
        assert r.returncode == 2, (name, r.stderr)
        assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr and name in r.stderr, (name, r.stderr)


def _two_layer_toolpath(path, z2):
    """Layer 1 along x on a slab's top (z = 5); layer 2 (its surface 0.2 mm up) across it along y,
    its points at z2."""
    ys = [-2.0, -1.0, 0.0, 1.0, 2.0]
    path.write_text(json.dumps({"units": "mm", "frame": "part", "paths": [
        {"kind": "infill", "layer": 1, "offset": 0.0, "points": [[x, 0.0, 5.0] for x in ys],
         "normals": [[0, 0, 1]] * 5, "widths": [0.5] * 5, "heights": [0.2] * 5, "speeds": [20.0] * 5},
        {"kind": "infill", "layer": 2, "offset": 0.2, "points": [[0.0, y, z2] for y in ys],
         "normals": [[0, 0, 1]] * 5, "widths": [0.5] * 5, "heights": [0.2] * 5, "speeds": [20.0] * 5}]}))


@pytest.mark.slow
def test_a_layer_is_checked_against_the_layers_below(tmp_path):
    """A second layer edited down into the first (its tip 0.05 mm under the first layer's top)
    ploughs through it: refused, naming the layers below; laid on top of it, it is written and
    verifies at two layer heights above the slab."""
    slab, tp, out = tmp_path / "slab.stl", tmp_path / "tp.json", tmp_path / "out.gcode"
    # the slab's top as a fine sheet: verify compares the tool axis with its smooth normals
    top = trimesh.creation.box(bounds=[[-6.0, -6.0, 0.0], [6.0, 6.0, 5.0]])
    v, f = trimesh.remesh.subdivide_to_size(top.vertices, top.faces[top.face_normals[:, 2] > 0.9], 0.5)
    trimesh.Trimesh(v, f).export(slab)
    machine = str(machine_path("e3d-toolchanger.yaml"))
    _two_layer_toolpath(tp, 4.95)
    r = c5x("gcode", str(tp), "--mesh", str(slab), "--machine", machine, "--gcode", str(out), cwd=tmp_path)
    assert r.returncode == 2 and not out.exists(), r.stderr
    assert "collision at path 1 point" in r.stderr and "hits the layers below layer 2" in r.stderr
    _two_layer_toolpath(tp, 5.2)
    r = c5x("gcode", str(tp), "--mesh", str(slab), "--machine", machine, "--gcode", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "; layer 2 of 2: surface offset 0.2 mm" in out.read_text()
    v = c5x("verify", str(slab), "--machine", machine, "--gcode", str(out), cwd=tmp_path)
    assert v.returncode == 0 and json.loads(v.stdout)["checks"]["offset_error_mm"]["worst"] < 0.01, v.stdout
