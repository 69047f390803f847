"""Projection on steep regions: the split into sub-regions with their own directions (issue 7).

Everything is measured by slicing.evaluate (the strategy-independent evaluator) or read off the
tool-path itself, on the project's reference meshes."""
import json
import subprocess
import sys

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from slicing import SliceInputError, SliceSettings, Surface, shapes, slice_surface, split
from slicing.evaluate import evaluate
from slicing.pipeline import snap_loops
from slicing.polyline import SegmentSet
from slicing.quality import measure, region_samples_3d
from slicing.surface_region import build
from tests.slicing.conftest import write_job

R, W = 20.0, 0.5


class Case:
    def __init__(self, mesh, loops):
        self.surface = Surface(mesh)
        self.loops = loops
        self.snapped = snap_loops(self.surface, loops, 0.5)
        self.region = build(self.surface, self.snapped)

    def slice(self, **options):
        # the split is judged on rings as laid (joining them, issue 16, adds its steps' overlap:
        # tests/slicing/test_contour_join.py)
        return slice_surface(self.surface, self.loops,
                             SliceSettings(strategy="projection", **{"join_contours": False, **options}))

    def evaluate(self, tp):
        return evaluate(self.surface, self.snapped, tp, W, self.region, samples=60_000)


def cap(slope, n_faces=40_000):
    return Case(shapes.sphere_cap(R, slope, n_faces), [shapes.circle(R * np.sin(np.radians(slope)), shapes.sphere_height(R), 256)])


@pytest.fixture(scope="module")
def cap85():
    return cap(85)


@pytest.mark.parametrize("slope, unsplit_below", [(75, 0.90), (85, 0.80)])
def test_steep_cap_split_covers_what_one_direction_leaves_bare(slope, unsplit_below, cap85):
    case = cap85 if slope == 85 else cap(slope)
    plain = case.evaluate(case.slice(split_angle=0))
    tp = case.slice()
    m = case.evaluate(tp)
    assert plain["coverage"] < unsplit_below, plain
    assert m["coverage"] >= 0.995, m
    assert m["double_coverage"] <= 0.01 and m["spill"] <= 0.005, m
    info = tp.report["projection_split"]
    assert info["split"] and info["sub_regions"] >= 2 and len(info["directions"]) == info["sub_regions"]
    assert np.allclose(np.linalg.norm(info["directions"], axis=1), 1.0, atol=1e-5)
    # each sub-region's normals stay within the split angle of its own direction
    assert max(info["max_angle_deg"]) <= SliceSettings().split_angle
    assert sum(info["area_mm2"]) == pytest.approx(case.region.area, rel=0.05)


@pytest.mark.slow
@pytest.mark.parametrize("which", ["buzzer", "cap30", "plane"])
def test_gentle_region_is_not_split_and_unchanged(which):
    if which == "buzzer":
        case = Case(shapes.buzzer(40_000), [shapes.circle(19, shapes.buzzer_height(), 256)])
    elif which == "cap30":
        case = cap(30)
    else:
        phi = np.linspace(0, 2 * np.pi, 256, endpoint=False)
        case = Case(shapes.plane(20, 100), [np.c_[15 * np.cos(phi), 15 * np.sin(phi), 0 * phi]])
    split_on, split_off = case.slice(), case.slice(split_angle=None)
    info = split_on.report["projection_split"]
    assert not info["split"] and info["sub_regions"] == 1
    assert info["directions"] == [split_on.report["projection_direction"]]
    assert split_on.report["projection_split"]["spread_deg"] <= SliceSettings().split_angle
    assert len(split_on.paths) == len(split_off.paths)
    for a, b in zip(split_on.paths, split_off.paths):
        assert np.array_equal(a.points, b.points) and np.array_equal(a.widths, b.widths)


def _labels(points, normals, directions):
    """Which sub-region a point is in: the direction its normal is nearest (the sub-regions are
    clusters of normals, so this is their partition up to a bead or so at the borders)."""
    return np.argmax(normals @ np.asarray(directions).T, axis=1)


def test_contour_rings_cross_the_borders_as_one_path(cap85):
    tp = cap85.slice(pattern="contour")
    dirs = tp.report["projection_split"]["directions"]
    rings = [p for p in tp.paths if p.kind == "perimeter"]
    assert len(rings) == len(tp.paths)  # no gap-fill, no stray pieces
    crossing = 0
    for p in rings:
        # one ring, one closed path round the top: no ring is cut where it passes into another
        # sub-region, nor made of pieces
        assert np.linalg.norm(p.points[0] - p.points[-1]) < 1e-6
        assert np.linalg.norm(np.diff(p.points, axis=0), axis=1).max() <= 0.2 + 1e-6
        turn = np.diff(np.unwrap(np.arctan2(p.points[:, 1], p.points[:, 0])))
        assert abs(turn.sum()) == pytest.approx(2 * np.pi, abs=1e-6)
        crossing += len(np.unique(_labels(p.points, p.normals, dirs))) >= 2
    assert crossing >= 0.5 * len(rings)
    # one ring per level: as many rings as the plain projection lays from the rim to the top,
    # give or take the lengthened spacing on the slope (not several pieces per level)
    plain = cap85.slice(split_angle=0)
    assert len(rings) <= 2 * len(plain.paths)


def _by_border(case, directions, band_deg=3.0):
    """Region samples whose normal is nearly as close to a second direction as to its own (a
    band about 1 mm wide along the borders on this sphere), and the others."""
    inside, w_in, _, _ = region_samples_3d(case.region, 60_000, 0.75)
    _, _, face, bary = case.surface.closest(inside)
    n = case.surface.normals_at(face, bary)
    c = np.sort(n @ np.asarray(directions).T, axis=1)
    near = np.degrees(np.arccos(np.clip(c[:, -2], -1, 1)) - np.arccos(np.clip(c[:, -1], -1, 1))) < band_deg
    return (inside[near], w_in[near]), (inside[~near], w_in[~near])


def _border_and_rest(case, tp):
    """Coverage measures of the samples along the borders, checked against the rest's."""
    near, away = _by_border(case, tp.report["projection_split"]["directions"])
    assert len(near[0]) > 2000  # the borders are long: a real sample of them
    beads = SegmentSet([p.points for p in tp.paths], [p.widths for p in tp.paths])
    none = (np.zeros((0, 3)), np.zeros(0))
    at, off = measure(*near, *none, beads), measure(*away, *none, beads)
    # a seam would leave a bare strip or a doubled bead along the border: it is as well
    # covered as the rest of the region
    assert at["coverage"] >= off["coverage"] - 0.005, (at, off)
    assert at["double_coverage"] <= off["double_coverage"] + 0.005, (at, off)
    return at


@pytest.mark.slow
@pytest.mark.parametrize("pattern", ["contour", "zigzag"])
def test_no_gap_and_no_double_bead_along_the_borders(pattern, cap85):
    at = _border_and_rest(cap85, cap85.slice(pattern=pattern, angle=20))
    assert at["coverage"] >= 0.99 and at["double_coverage"] <= 0.01, at


def lopsided():
    """The cap down to 100° cut by the plane x = -5: normals leaning up to ~80° from the mean and
    mostly one way, so no symmetry of the sphere lines the borders up."""
    z0, rs = R * np.cos(np.radians(100)), np.sqrt(R * R - 25.0)
    t = np.linspace(np.pi - np.arcsin(z0 / rs), np.arcsin(z0 / rs), 120)
    cut = np.c_[np.full(len(t), -5.0), rs * np.cos(t), rs * np.sin(t)]
    r0 = np.sqrt(R * R - z0 * z0)
    phi = np.linspace(np.arctan2(cut[-1, 1], -5.0), np.arctan2(cut[0, 1], -5.0) + 2 * np.pi, 240)[1:-1]
    rim = np.c_[r0 * np.cos(phi), r0 * np.sin(phi), np.full(len(phi), z0)]
    return Case(shapes.sphere_cap(R, 110, 40_000), [np.vstack([cut, rim])])


@pytest.mark.slow
def test_a_lopsided_region_splits_as_well():
    case = lopsided()
    plain = case.evaluate(case.slice(split_angle=0))
    tp = case.slice()
    m = case.evaluate(tp)
    assert tp.report["projection_split"]["sub_regions"] >= 2
    assert plain["coverage"] < 0.95 and m["coverage"] >= 0.995, (plain, m)
    # a split plan gets global widths (auto): the default's bars, the width jump's included
    assert tp.report["compensation"] == "global"
    assert m["double_coverage"] <= 0.03 and m["spill"] <= 0.005 and m["width_jump_over_w"] <= 0.15, m
    # seamless on this one too: zig-zag, and contour with global widths (the greedy pass leaves
    # its slivers where rings from opposite sides meet, which here runs along a border)
    for options in ({"pattern": "zigzag", "angle": 30}, {"compensation_method": "global"}):
        _border_and_rest(case, case.slice(**options))


@pytest.mark.slow
def test_zigzag_lines_run_on_across_the_borders(cap85):
    plain = cap85.evaluate(cap85.slice(pattern="zigzag", split_angle=0))
    tp = cap85.slice(pattern="zigzag", angle=20)
    m = cap85.evaluate(tp)
    assert plain["coverage"] < 0.85, plain
    assert m["coverage"] >= 0.995 and m["double_coverage"] <= 0.03 and m["spill"] <= 0.005, m
    assert m["width_jump_over_w"] <= 0.15, m
    dirs = tp.report["projection_split"]["directions"]
    infill = [p for p in tp.paths if p.kind == "infill"]
    # the scan-lines and their connectors are a few long paths, not pieces per sub-region
    assert len(infill) <= 3
    longest = max(infill, key=lambda p: len(p.points))
    lab = _labels(longest.points, longest.normals, dirs)
    assert len(np.unique(lab)) == len(dirs)
    assert np.linalg.norm(np.diff(longest.points, axis=0), axis=1).max() <= 0.2 + 1e-6
    # every path end lies at the region's edge (on the last perimeter), none at an internal border
    ends = np.vstack([np.vstack([p.points[0], p.points[-1]]) for p in infill])
    d, _ = SegmentSet([np.vstack([l, l[:1]]) for l in cap85.snapped]).nearest(ends)
    assert d.max() <= 2.0 * W


def test_sub_regions_are_contiguous_and_within_the_angle(cap85):
    region = cap85.region
    e = np.unique(np.sort(np.vstack([region.triangles[:, [0, 1]], region.triangles[:, [1, 2]],
                                     region.triangles[:, [2, 0]]]), axis=1), axis=0)
    weight = np.ones(len(region.vertices))
    label, dirs = split.partition(region.vertex_normals, weight, e, 40.0, 0.02 * weight.sum())
    assert len(dirs) >= 3
    assert np.degrees(np.arccos(np.einsum("ij,ij->i", region.vertex_normals, dirs[label]).min())) <= 40.0
    same = label[e[:, 0]] == label[e[:, 1]]
    for k in range(len(dirs)):
        mine = np.flatnonzero(label == k)
        keep = same & (label[e[:, 0]] == k)
        g = sp.coo_matrix((np.ones(keep.sum()), (e[keep, 0], e[keep, 1])), shape=(len(label),) * 2).tocsr()
        assert connected_components(g[mine][:, mine], directed=False)[0] == 1, k


def test_split_angle_off_keeps_one_direction(cap85):
    for off in (0, None):
        info = cap85.slice(split_angle=off).report["projection_split"]
        assert info["sub_regions"] == 1 and info["spread_deg"] > 80


@pytest.mark.parametrize("bad", [5, 95, -10, "steep"])
def test_bad_split_angle_is_one_line_naming_it(bad):
    with pytest.raises(SliceInputError) as exc:
        SliceSettings.parse({"strategy": "projection", "split_angle": bad})
    msg = str(exc.value)
    assert "split_angle" in msg and "\n" not in msg


@pytest.mark.slow
def test_cli_takes_split_angle_and_refuses_a_bad_one(tmp_path):
    mesh, boundary = write_job(tmp_path, shapes.sphere_cap(R, 85, 20_000),
                               [shapes.circle(R * np.sin(np.radians(85)), shapes.sphere_height(R), 128)])
    cli = [sys.executable, "-m", "clients.cli", "slice", str(mesh), "--boundary", str(boundary), "--strategy", "projection"]
    r = subprocess.run(cli + ["--split-angle", "95"], capture_output=True, text=True)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "split_angle" in lines[0], r.stderr
    out = tmp_path / "tp.json"
    r = subprocess.run(cli + ["--split-angle", "40", "--toolpath", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    info = json.loads(out.read_text())["report"]["projection_split"]
    assert info["split_angle_deg"] == 40 and info["sub_regions"] >= 3 and max(info["max_angle_deg"]) <= 40
