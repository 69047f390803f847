"""Continuous contours (issue 16 item 2): the buzzer's rings as one extrusion, a travel per layer;
seams where they were asked for."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from tests.slicing.conftest import write_job

REPO = Path(__file__).resolve().parents[2]
STL, BOUNDARY = REPO / "examples/buzzer/buzzer.stl", REPO / "examples/buzzer/boundary.json"


def c5x(*args, cwd):
    return subprocess.run([sys.executable, "-m", "clients.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=600, cwd=cwd)


def travels(gcode: str) -> int:
    """Travel moves between beads as the G-code has them: a retract followed by a rapid move (the
    last one lifts the nozzle off the finished job)."""
    lines = gcode.splitlines()
    return sum(1 for a, b in zip(lines, lines[1:]) if a.startswith("G1 E-") and b.startswith("G0")) - 1


@pytest.mark.slow
def test_the_buzzer_contour_is_one_extrusion_with_one_travel_per_layer(tmp_path):
    from slicing import Surface, load_mesh
    out = {}
    for name, extra in (("joined", []), ("separate", ["--no-join"])):
        tp, g = tmp_path / f"{name}.json", tmp_path / f"{name}.gcode"
        r = c5x("slice", STL, "--boundary", BOUNDARY, "--machine", "e3d-toolchanger", "--layers", 2,
                "--toolpath", tp, "--gcode", g, *extra, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        out[name] = json.loads(tp.read_text()), g.read_text()
    (joined, gj), (separate, gs) = out["joined"], out["separate"]
    rings = sum(1 for p in separate["paths"] if p["layer"] == 1)
    assert rings >= 38 and travels(gs) == len(separate["paths"]) - 1         # before: a retract-and-lift per ring
    assert [p["layer"] for p in joined["paths"]] == [1, 2]       # now: one extrusion per layer
    assert travels(gj) == 1                                       # ... and the one travel between them
    assert [l["contour_joins"] for l in joined["report"]["layers"]] == [rings - 1] * 2
    surface = Surface(load_mesh(STL))
    for p in joined["paths"]:
        pts, n = np.array(p["points"]), np.array(p["normals"])
        w, v = np.array(p["widths"]), np.array(p["speeds"])
        assert 0.75 * 0.5 - 1e-9 <= w.min() and w.max() <= 1.5 * 0.5 + 1e-9     # within the limits
        assert np.allclose(v, 20.0)                                              # at the same speed
        _, dist, _, _ = surface.closest(pts - p["offset"] * n)                   # along the surface
        assert dist.max() < 2e-3, dist.max()
        assert np.linalg.norm(np.diff(pts, axis=0), axis=1).max() <= 0.2 * 1.01   # no jump at a join
    for layer in joined["report"]["layers"]:
        assert layer["coverage"] >= 0.999, layer


def _plate_with_l_region(tmp_path):
    g = np.linspace(-10, 10, 81)
    x, y = np.meshgrid(g, g)
    v = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    n = len(g)
    i = np.arange(n - 1)
    a = (i[:, None] * n + i[None, :]).ravel()
    f = np.vstack([np.column_stack([a, a + 1, a + n]), np.column_stack([a + 1, a + n + 1, a + n])])
    corners = np.array([[-6, -6], [6, -6], [6, 0], [0, 0], [0, 6], [-6, 6]], float)  # concave at (0, 0)
    loop = np.vstack([np.linspace(c, d, 40, endpoint=False) for c, d in zip(corners, np.roll(corners, -1, axis=0))])
    return write_job(tmp_path, trimesh.Trimesh(v, f, process=False), [np.column_stack([loop, np.zeros(len(loop))])], "L")


@pytest.mark.slow
def test_seams_go_where_asked(tmp_path):
    stl, boundary = _plate_with_l_region(tmp_path)
    starts = {}
    for seam in ("concave", "aligned"):
        tp = tmp_path / f"{seam}.json"
        r = c5x("slice", stl, "--boundary", boundary, "--seam", seam, "--layers", 2, "--toolpath", tp, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        paths = json.loads(tp.read_text())["paths"]
        starts[seam] = [np.array(next(p for p in paths if p["layer"] == k)["points"][0]) for k in (1, 2)]
    # hidden in the L's inner corner (the first ring runs w/2 inside the boundary)
    for s in starts["concave"]:
        assert np.hypot(*s[:2]) < 1.0, s
    # aligned: every layer's seam on the same line from the centre, here the +X side
    a, b = starts["aligned"]
    assert np.hypot(*(a - b)[:2]) < 0.3 and a[0] > 5.0
