"""Spacing against the formula: exact on a plane, growing as 1/cos(slope) on a sphere."""
import numpy as np
import pytest

from slicing import SliceSettings, shapes, slice_surface
from slicing.polyline import SegmentSet


@pytest.mark.slow
def test_plane_gives_exact_spacing():
    phi = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    loop = np.stack([12 * np.cos(phi), 8 * np.sin(phi), np.zeros_like(phi)], 1)
    tp = slice_surface(shapes.plane(), [loop], SliceSettings(strategy="projection", compensation=False))
    sp = tp.report["spacing_mm"]
    assert sp["min"] == pytest.approx(0.5, abs=0.002)
    assert sp["max"] == pytest.approx(0.5, abs=0.002)
    assert tp.report["coverage"] > 0.99


@pytest.mark.slow
def test_plane_zigzag_lines_are_w_apart_at_the_requested_angle():
    loop = np.array([[-10, -10, 0], [10, -10, 0], [10, 10, 0], [-10, 10, 0]], float)
    for angle in (0.0, 17.0, 45.0, 100.0):
        tp = slice_surface(shapes.plane(), [loop], SliceSettings(strategy="projection", pattern="zigzag", angle=angle, perimeters=1))
        infill = [p for p in tp.paths if p.kind == "infill"]
        assert infill
        pts = np.vstack([p.points for p in infill])
        u = np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])
        v = np.array([-u[1], u[0]])
        # points on the long straight runs sit on lines spaced exactly w apart across v
        offs = pts[:, :2] @ v
        frac = (offs - offs.min()) / 0.5
        interior = np.abs(pts[:, :2]).max(axis=1) < 8.5
        assert np.abs(frac[interior] - np.rint(frac[interior])).max() < 0.01, angle
        assert tp.report["coverage"] > 0.97, (angle, tp.report["coverage"])


def test_sphere_spacing_grows_as_the_projection_error_formula():
    R = 20.0
    mesh = shapes.sphere_cap(R, 75, n_faces=120_000)
    r_b = R * np.sin(np.radians(72))
    loop = shapes.circle(r_b, shapes.sphere_height(R), 256)
    # one projection direction (the split, on by default past 55°, would cure what is measured)
    tp = slice_surface(mesh, [loop], SliceSettings(strategy="projection", compensation=False, split_angle=0,
                                                   join_contours=False))   # rings as laid, one path each
    rings = [p.points for p in tp.paths if p.kind == "perimeter"]
    rings.sort(key=lambda p: -np.hypot(p[:, 0], p[:, 1]).mean())
    near_60 = []
    for outer, inner in zip(rings[:-1], rings[1:]):
        r1, r2 = np.hypot(outer[:, 0], outer[:, 1]).mean(), np.hypot(inner[:, 0], inner[:, 1]).mean()
        if r2 < 3:
            break
        d, _ = SegmentSet([outer]).nearest(inner)
        # exact: the chord between the circles at planar radii r1, r2 on the sphere
        chord = np.hypot(r1 - r2, np.sqrt(R * R - r1 * r1) - np.sqrt(R * R - r2 * r2))
        assert np.median(d) == pytest.approx(chord, rel=0.01)
        slope = np.degrees(np.arcsin(0.5 * (r1 + r2) / R))
        # the thesis's figure 5.5: w / cos(slope), doubling near 60 degrees
        assert np.median(d) == pytest.approx(0.5 / np.cos(np.radians(slope)), rel=0.03)
        near_60.append((abs(slope - 60), np.median(d) / 0.5))
    off, ratio = min(near_60)
    assert off < 2.0 and 1.9 < ratio < 2.1


def test_normals_are_smooth_and_match_the_sphere():
    R = 20.0
    mesh = shapes.sphere_cap(R, 50, n_faces=20_000)
    loop = shapes.circle(R * np.sin(np.radians(45)), shapes.sphere_height(R), 128)
    tp = slice_surface(mesh, [loop], SliceSettings())
    pts = np.vstack([p.points for p in tp.paths])
    nrm = np.vstack([p.normals for p in tp.paths])
    exact = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    angle = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", nrm, exact), -1, 1)))
    face_angle = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", mesh.face_normals[mesh.nearest.on_surface(pts)[2]], exact), -1, 1)))
    assert angle.max() < 0.3
    assert angle.mean() < 0.5 * face_angle.mean()  # interpolated, not faceted
    assert np.abs(np.linalg.norm(pts, axis=1) - R).max() < 0.01  # on the surface


def _measure_on_strip(paths, widths):
    from slicing import quality
    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(0, 10, 20000), rng.uniform(-0.5, 0.5, 20000), np.zeros(20000)]
    beads = SegmentSet(paths, widths)
    return quality.measure(pts, np.full(len(pts), 1.0), np.zeros((0, 3)), np.zeros(0), beads)


def test_a_path_folding_back_over_itself_counts_as_double_coverage():
    # one path: along y = -0.15, a U-turn, back along y = +0.15; beads 0.5 wide overlap by 0.2
    t = np.linspace(0, 10, 101)
    there = np.c_[t, np.full_like(t, -0.15), 0 * t]
    back = np.c_[t[::-1], np.full_like(t, 0.15), 0 * t]
    path = np.vstack([there, back])
    m = _measure_on_strip([path], [np.full(len(path), 0.5)])
    # the overlap band is 0.2 of the strip's 1.0 width (the U-turn's share is small)
    assert 0.18 < m["double_coverage"] < 0.23
    assert m["coverage"] > 0.75


def test_a_corner_of_one_path_is_not_double_coverage():
    zig = np.array([[0.0, 0, 0], [5.0, 0, 0], [5.0, 0.001, 0], [10.0, 0.001, 0]])
    path = np.vstack([np.linspace(zig[i], zig[i + 1], 30) for i in range(3)])
    m = _measure_on_strip([path], [np.full(len(path), 0.5)])
    assert m["double_coverage"] == 0.0


def test_the_projection_refines_round_the_region_only():
    # a block's top is fine already; its 30 mm walls and base lie far from a loop on it, and
    # cut into half-millimetre slivers they made a 21,200-face block 896,400 faces (7 s a slice)
    block = shapes.plane()
    phi = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    loop = np.stack([15 * np.cos(phi), 15 * np.sin(phi), np.zeros_like(phi)], 1)
    tp = slice_surface(block, [loop], SliceSettings(strategy="projection"))
    assert tp.report["mesh_intake"]["faces_planned_on"] == len(block.faces)
    assert tp.report["coverage"] > 0.999
    # a coarse top is still refined where the region is, and only there
    coarse = shapes.plane(20.0, 10)      # 4 mm cells
    tp = slice_surface(coarse, [loop], SliceSettings(strategy="projection"))
    planned = tp.report["mesh_intake"]["faces_planned_on"]
    assert len(coarse.faces) * 10 < planned < 40_000, planned
    assert tp.report["coverage"] > 0.999


@pytest.mark.parametrize("one_path", [False, True], ids=["rings own paths", "rings one path"])
def test_a_look_across_after_a_bead_moved_is_the_look_taken_again(one_path):
    """The width solve looks across again after the shifts and keeps what unmoved beads saw far
    from the moved ones: it must answer exactly as looking again from scratch."""
    from slicing.facing import Along, _kept, facing

    def ring(r, n=None):
        phi = np.linspace(0, 2 * np.pi, n or int(60 * r) + 1)
        return np.stack([r * np.cos(phi), r * np.sin(phi), 0.02 * np.sin(3 * phi)], 1)

    radii = [0.5 * k + (0.12 if k == 9 else 0.0) for k in range(1, 20)]   # one ring off its place
    points = [ring(r) for r in radii]
    normals = [np.tile([0.0, 0.0, 1.0], (len(p), 1)) for p in points]
    boundary = [ring(10.0, 800)]

    def along_for(pts):
        arcs = [np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))] for p in pts]
        if one_path:
            offsets = np.cumsum([0.0] + [a[-1] for a in arcs[:-1]])
            return Along(np.zeros(len(pts), dtype=np.int64), np.concatenate([a + o for a, o in zip(arcs, offsets)]), 0.6)
        return Along(np.arange(len(pts)), np.concatenate(arcs), 0.6)

    first = facing(points, normals, boundary, 1.5, along=along_for(points))
    moved = list(points)
    moved[8] = ring(radii[8] - 0.1, 301)   # laid again: moved and resampled
    moved_n = list(normals)
    moved_n[8] = np.tile([0.0, 0.0, 1.0], (301, 1))
    kept = facing(moved, moved_n, boundary, 1.5, along=along_for(moved), before=first)
    fresh = facing(moved, moved_n, boundary, 1.5, along=along_for(moved))
    for name in ("gap", "other", "t", "side"):
        assert np.array_equal(getattr(kept, name), getattr(fresh, name)), name
    assert not np.array_equal(first.gap[:len(fresh.gap)], fresh.gap)   # the move was seen
    # and the look kept what it could (else this compared a full look with itself): most
    # points when each ring is its own path, none when a ring laid again moves the arcs of all
    P = np.vstack(moved)
    sizes = np.array([len(p) for p in moved])
    rows = _kept(first.seen, moved, moved_n, boundary, 1.5, 0.6, along_for(moved), P, sizes,
                 np.repeat(np.arange(len(moved)), sizes))[0]
    assert (len(rows) == 0) if one_path else (len(rows) > 0.6 * len(P))
