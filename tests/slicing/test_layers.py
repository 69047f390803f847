"""Skins of several layers (issue 16 item 1): the buzzer with three crossing zig-zag layers, sliced
and written to G-code by `c5x slice`, replayed through forward kinematics; a fold refused."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from tests.slicing.conftest import write_job

REPO = Path(__file__).resolve().parents[2]
STL, BOUNDARY = REPO / "examples/buzzer/buzzer.stl", REPO / "examples/buzzer/boundary.json"
H = 0.2


def c5x(*args, cwd):
    return subprocess.run([sys.executable, "-m", "clients.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=600, cwd=cwd)


@pytest.fixture(scope="module")
def skin(tmp_path_factory):
    """The crossing zig-zag skin (its tool-path), and a contour skin as G-code: the zig-zag's
    G-code is refused by its own check on main's zig-zag since 92ac4db (a fold-back in path 1,
    width_error 1.9 % on one layer too), which is the zig-zag's, not the layering's."""
    d = tmp_path_factory.mktemp("skin")
    tp, ctp, gcode = d / "skin.json", d / "contour.json", d / "contour.gcode"
    r = c5x("slice", STL, "--boundary", BOUNDARY, "--pattern", "zigzag", "--layers", 3, "--angles", "0,90",
            "--toolpath", tp, cwd=d)
    assert r.returncode == 0, r.stderr
    r = c5x("slice", STL, "--boundary", BOUNDARY, "--machine", "e3d-toolchanger", "--layers", 3,
            "--toolpath", ctp, "--gcode", gcode, cwd=d)
    assert r.returncode == 0, r.stderr
    return json.loads(tp.read_text()), gcode.read_text(), json.loads(ctp.read_text())


@pytest.mark.slow
def test_each_layer_tip_rides_k_layer_heights_above_the_part(skin):
    """Replaying the G-code through forward kinematics: layer k's nozzle tip is k·h above the
    original surface (the buzzer's own mesh), within ±0.01 mm, on every extruding move."""
    from kinematics import load_machine
    from kinematics.gcode_parse import parse_gcode
    from slicing import Surface, load_mesh
    _, text, _ = skin
    machine = load_machine(REPO / "config/e3d-toolchanger.yaml")
    kin = machine.kinematics
    lines = text.splitlines()
    marks = [i + 1 for i, line in enumerate(lines) if line.startswith("; layer ")]
    assert [lines[i - 1].split(":")[0] for i in marks] == ["; layer 1 of 3", "; layer 2 of 3", "; layer 3 of 3"]
    mv = parse_gcode(text, kin.letters)
    extruding = mv.e > 1e-9
    layer = np.searchsorted(marks, mv.line[extruding])   # 1, 2 or 3
    tips, _ = kin.forward(kin.from_firmware(mv.end[extruding]))
    surface = Surface(load_mesh(STL))
    _, dist, _, _ = surface.closest(tips)
    for k in (1, 2, 3):
        err = np.abs(dist[layer == k] - k * H)
        assert (layer == k).sum() > 1000
        assert err.max() <= 0.01, (k, err.max())


def test_each_layer_covers_its_region_on_its_own_surface(skin):
    zigzag, _, contour = skin
    for tp in (zigzag, contour):
        layers = tp["report"]["layers"]
        assert [l["layer"] for l in layers] == [1, 2, 3]
        assert [l["surface_offset_mm"] for l in layers] == pytest.approx([0.0, 0.2, 0.4])
        for l in layers:
            assert l["coverage"] >= 0.995, l
        assert tp["report"]["coverage"] == min(l["coverage"] for l in layers)
        # every path says which layer it is and how high its surface lies
        assert {(p["layer"], p["offset"]) for p in tp["paths"]} == {(1, 0.0), (2, 0.2), (3, 0.4)}
    assert [l["angle"] for l in zigzag["report"]["layers"]] == [0.0, 90.0, 0.0]
    # the report says which layers cross a neighbour square (their lines kept straight)
    assert [l["crossing"] for l in zigzag["report"]["layers"]] == [True, True, True]
    assert [l["crossing"] for l in contour["report"]["layers"]] == [False, False, False]


@pytest.mark.parametrize("settings, crossing", [
    ({"pattern": "zigzag", "layers": 3, "angles": [0, 90]}, [True, True, True]),
    ({"pattern": "zigzag", "layers": 3, "angles": [0, 0, 90]}, [False, True, True]),
    ({"pattern": "zigzag", "layers": 2, "angles": [0, 45]}, [False, False]),
    ({"layers": 2, "angles": [0, 90], "patterns": ["zigzag", "contour"]}, [False, False]),
    ({"pattern": "zigzag", "angles": [0, 90]}, [False]),     # one layer: nothing crosses it
])
def test_only_layers_crossing_a_neighbour_square_are_kept_straight(settings, crossing):
    """Smoothing the parallels and holding the lines still (what squareness needs) is for zig-zag
    layers crossing a neighbour at 90° only: any other layer is sliced as a single layer is."""
    from slicing import SliceSettings
    s = SliceSettings.parse(settings)
    assert [s.for_layer(k)._crossing for k in range(1, s.layers + 1)] == crossing


def _lines(tp, layer, as_printed=False):
    """Infill segments of one layer brought down onto the part's surface, with their directions
    over 11 points, about 1.5 mm (a bead's direction, not one segment's), and normals. The
    directions are those brought down too, or with `as_printed` the beads' own at their height:
    bringing a layer down its normals turns its directions where the part curves unequally
    (by up to (k − 1)·h·(κ1 − κ2)/2 for layer k, about 1° for the buzzer's layer 4 at its rim)."""
    a, b, n, t = [], [], [], []
    for p in tp["paths"]:
        if p["layer"] != layer or p["kind"] != "infill":
            continue
        up, nn = np.array(p["points"]), np.array(p["normals"])
        x = up - p["offset"] * nn
        i = np.arange(len(x) - 1)
        a.append(x[:-1]), b.append(x[1:]), n.append(nn[1:])
        d = up if as_printed else x
        t.append(d[np.minimum(i + 6, len(x) - 1)] - d[np.maximum(i - 5, 0)])
    return [np.vstack(v) for v in (a, b, n, t)]


def crossing_angles(tp, lower, upper, centre, inside, as_printed=False):
    """The angle (degrees, in the surface's tangent plane) at every crossing of two layers'
    zig-zag lines more than `inside` mm from the centre's axis... within `inside` of it."""
    a1, b1, _, t1 = _lines(tp, lower, as_printed)
    a2, b2, n2, t2 = _lines(tp, upper, as_printed)
    pairs = cKDTree((a1 + b1) / 2).query_ball_point((a2 + b2) / 2, 0.3)
    j2 = np.repeat(np.arange(len(a2)), [len(q) for q in pairs])
    j1 = np.concatenate([np.asarray(q, int) for q in pairs])
    n = n2[j2]

    def flat(v):
        return v - np.einsum("ij,ij->i", v, n)[:, None] * n
    e1, e2, r = flat(b1[j1] - a1[j1]), flat(b2[j2] - a2[j2]), flat(a1[j1] - a2[j2])

    def cross(u, v):
        return np.einsum("ij,ij->i", np.cross(u, v), n)
    den = cross(e2, e1)
    ok = np.abs(den) > 1e-12
    s, t = cross(r, e1) / np.where(ok, den, 1), cross(r, e2) / np.where(ok, den, 1)
    hit = ok & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)
    at = a2[j2] + s[:, None] * (b2[j2] - a2[j2])
    hit &= np.hypot(at[:, 0] - centre[0], at[:, 1] - centre[1]) < inside
    f1, f2 = flat(t1[j1]), flat(t2[j2])
    c = np.abs(np.einsum("ij,ij->i", f1, f2)) / np.linalg.norm(f1, axis=1) / np.linalg.norm(f2, axis=1)
    return np.degrees(np.arccos(np.clip(c, 0, 1)))[hit]


def test_crossing_layers_cross_square_on_the_curved_surface(skin):
    """The 0°/90° skin's zig-zag lines cross at 90° ± 2° on the dome (not only in the projection
    plane): every crossing inside the last perimeters (1.5 mm in from the boundary circle of
    radius 19), the median within 0.5°. (Worst 0.87 / 1.23° off, layers 1/2 and 2/3; 3 of 8,542
    outside, worst 2.1°, before the crossed parallels were smoothed and the crossing lines held
    their places in the width solve; 98.5 %, worst 7.4° off, before the seeded distance field
    was mended and ψ carried along its descent; parallels alone give 59 %.)"""
    tp, _, _ = skin
    for lower, upper in ((1, 2), (2, 3)):
        # the lines brought down onto the part, and the beads' directions as printed (worst 0.86 /
        # 0.98° off): both square
        for as_printed in (False, True):
            ang = crossing_angles(tp, lower, upper, (0.0, 0.0), 17.5, as_printed)
            assert len(ang) > 2000
            assert abs(np.median(ang) - 90) <= 0.5, np.median(ang)
            off = np.abs(ang - 90)
            assert off.max() <= 2.0, (lower, upper, as_printed, int((off > 2.0).sum()), off.max(),
                                      np.percentile(ang, [0, 0.1, 1, 50]))


def test_the_cli_says_what_is_wrong_with_layer_options(tmp_path):
    for args, said in ((["--layers", "0"], "setting 'layers'"), (["--angles", "0,x"], "--angles"),
                       (["--patterns", "zigzag,spiral"], "setting 'patterns.1'")):
        r = c5x("slice", STL, "--boundary", BOUNDARY, *args, cwd=tmp_path)
        assert r.returncode == 2 and said in r.stderr and r.stderr.count("\n") == 1, r.stderr


def _bowl(radius: float):
    """A square plate with a spherical bowl of the given radius pressed into it (concave)."""
    g = np.linspace(-6, 6, 121)
    x, y = np.meshgrid(g, g)
    r2 = x ** 2 + y ** 2
    rim = 0.8 * radius
    z = np.where(r2 < rim ** 2, radius - np.sqrt(np.clip(radius ** 2 - r2, 0, None)),
                 radius - np.sqrt(radius ** 2 - rim ** 2))
    v = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    n = len(g)
    i = np.arange(n - 1)
    a = (i[:, None] * n + i[None, :]).ravel()
    f = np.vstack([np.column_stack([a, a + 1, a + n]), np.column_stack([a + 1, a + n + 1, a + n])])
    return trimesh.Trimesh(v, f, process=False), lambda rr: np.full_like(rr, 0.0)


@pytest.mark.slow
def test_a_fold_of_the_offset_surfaces_is_refused_with_the_place_named(tmp_path):
    """A bowl of radius 2 mm: three layers of 0.2 mm (0.6 mm) stay clear of its fold; twelve
    (2.4 mm) fold in it, and the job is refused naming a point in the bowl."""
    mesh, _ = _bowl(2.0)
    t = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    ring = np.column_stack([4.5 * np.cos(t), 4.5 * np.sin(t), np.zeros_like(t)])
    ring[:, 2] = 2.0 - np.sqrt(2.0 ** 2 - 1.6 ** 2)
    stl, boundary = write_job(tmp_path, mesh, [ring], "bowl")
    ok = c5x("slice", stl, "--boundary", boundary, "--layers", 3, "--toolpath", tmp_path / "ok.json", cwd=tmp_path)
    assert ok.returncode == 0, ok.stderr
    assert json.loads((tmp_path / "ok.json").read_text())["report"]["fold"]["smallest_concave_radius_mm"] > 0.6
    r = c5x("slice", stl, "--boundary", boundary, "--layers", 12, cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "layers: the offset surfaces fold near (" in r.stderr and "12 × 0.2" in r.stderr
    x, y, _ = (float(v) for v in r.stderr.split("near (")[1].split(")")[0].split(","))
    assert np.hypot(x, y) < 1.6      # in the bowl
    radius = float(r.stderr.split("radius of ")[1].split(" mm")[0])
    assert 1.5 < radius < 2.5


@pytest.mark.slow
def test_a_fold_is_trimmed_away_from_each_layer_it_would_fold_with_folds_trim(tmp_path):
    """The same bowl and twelve layers with `--folds trim`: the layers whose tips would lie
    deeper than the bowl's radius (10 to 12: k × 0.2 mm from 2.0 mm, the bowl's estimated radius
    1.99 mm) keep clear of it (no bead within 2 mm of the axis, the bowl's rim at 1.6 mm plus a
    bead width), and their reports name the place; the layers below still fill the bowl, and
    every layer covers its own (trimmed) region."""
    mesh, _ = _bowl(2.0)
    t = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    ring = np.column_stack([4.5 * np.cos(t), 4.5 * np.sin(t), np.full_like(t, 2.0 - np.sqrt(2.0 ** 2 - 1.6 ** 2))])
    stl, boundary = write_job(tmp_path, mesh, [ring], "bowl")
    out = tmp_path / "trimmed.json"
    r = c5x("slice", stl, "--boundary", boundary, "--layers", 12, "--folds", "trim", "--toolpath", out, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    tp = json.loads(out.read_text())
    for layer in tp["report"]["layers"]:
        k, trimmed = layer["layer"], layer["fold_trimmed"]
        beads = np.vstack([p["points"] for p in tp["paths"] if p["layer"] == k])
        reach = np.hypot(beads[:, 0], beads[:, 1]).min()
        assert layer["coverage"] >= 0.995, layer
        if k < 10:
            assert trimmed is None and reach < 0.5, (k, trimmed, reach)
        else:
            assert reach > 2.0, (k, reach)
            assert np.hypot(*trimmed["near_mm"][:2]) < 1.6 and trimmed["limit_mm"] == pytest.approx(k * H)
            assert 1.5 < trimmed["smallest_concave_radius_mm"] < k * H


def test_layer_inset_moves_each_layers_boundary_in_along_the_surface():
    """layer_inset 1 mm: layer k's outermost bead runs (k − 1) mm further in from the boundary
    (carried up onto its surface) than the first layer's w/2, within 0.05 mm all round; every layer
    is still covered."""
    from slicing import Surface, load_boundary, load_mesh, slice_files
    tp = slice_files(STL, BOUNDARY, {"layers": 3, "layer_inset": 1.0})
    surface = Surface(load_mesh(STL))
    on, _, face, bary = surface.snap(load_boundary(BOUNDARY)[0], 1.0)
    normals = surface.normals_at(face, bary)
    for k in (1, 2, 3):
        beads = np.vstack([p.points for p in tp.paths if p.layer == k])
        gap, _ = cKDTree(beads).query(on + (k - 1) * H * normals)
        want = (k - 1) * 1.0 + 0.25
        assert np.abs(np.percentile(gap, [2, 50, 98]) - want).max() < 0.05, (k, np.percentile(gap, [2, 50, 98]))
    assert min(l["coverage"] for l in tp.report["layers"]) >= 0.995
