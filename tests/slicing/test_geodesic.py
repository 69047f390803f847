"""The geodesic strategy: beads w apart on the surface at any slope, the region found on the
surface itself, widths chosen together without wide/thin alternation."""
import numpy as np
import pytest
import trimesh

from slicing import SliceSettings, Surface, shapes, slice_surface
from slicing.evaluate import evaluate
from slicing.pipeline import snap_loops
from slicing.polyline import SegmentSet
from slicing.surface_region import build

R = 20.0


@pytest.fixture(scope="module")
def steep_cap():
    mesh = shapes.sphere_cap(R, 85, 60_000)
    loop = shapes.circle(R * np.sin(np.radians(85)), shapes.sphere_height(R), 256)
    return Surface(mesh), [loop]


def test_distance_field_matches_the_sphere(steep_cap):
    surface, loops = steep_cap
    region = build(surface, snap_loops(surface, loops, 0.5))
    theta = np.arccos(np.clip(region.vertices[:, 2] / R, -1, 1))
    exact = R * (np.radians(85) - theta)   # geodesic distance to the boundary circle
    err = np.abs(region.distance - exact)
    near, far = (exact > 0) & (exact < 3), exact >= 3
    # the field starts on the boundary itself: within a few µm near it ...
    assert err[near].max() < 0.02
    # ... and fast marching's first-order error grows to under 1 % at the pole, 29.7 mm away
    assert (err[far] / exact[far]).max() < 0.01
    assert region.area == pytest.approx(2 * np.pi * R * R * (1 - np.cos(np.radians(85))), rel=0.005)


@pytest.mark.slow
def test_spacing_stays_w_at_85_degrees_where_projection_fails(steep_cap):
    surface, loops = steep_cap
    geo = slice_surface(surface, loops, SliceSettings(compensation=False, join_contours=False))  # rings as laid
    rings = sorted((p.points for p in geo.paths), key=lambda p: -np.hypot(p[:, 0], p[:, 1]).mean())
    d = np.concatenate([SegmentSet([a]).nearest(b)[0] for a, b in zip(rings[:-1], rings[1:])
                        if np.hypot(b[:, 0], b[:, 1]).mean() > 3])
    # within 1 % of the level spacing (w fitted to the cap's depth), on the steepest rings too
    spacing = geo.report["settings"]["width"]
    assert np.percentile(np.abs(d - spacing), 99) < 0.01
    proj = slice_surface(surface, loops, SliceSettings(strategy="projection", split_angle=0))  # one direction
    region = build(surface, snap_loops(surface, loops, 0.5))
    m_geo = evaluate(surface, loops, slice_surface(surface, loops, SliceSettings()), 0.5, region)
    m_proj = evaluate(surface, loops, proj, 0.5, region)
    assert m_geo["coverage"] >= 0.995 and m_geo["double_coverage"] <= 0.03 and m_geo["spill"] <= 0.005
    assert m_proj["coverage"] < 0.8   # the thesis's own limit, as its figure 5.5 predicts


def test_global_widths_do_not_alternate_on_the_buzzer():
    surface = Surface(shapes.buzzer(40_000))
    loops = [shapes.circle(19, shapes.buzzer_height(), 256)]
    region = build(surface, snap_loops(surface, loops, 0.5))
    greedy = evaluate(surface, loops, slice_surface(surface, loops, SliceSettings(strategy="projection")), 0.5, region)
    geo_tp = slice_surface(surface, loops, SliceSettings())
    geo = evaluate(surface, loops, geo_tp, 0.5, region)
    assert geo["width_jump_over_w"] <= 0.15 < greedy["width_jump_over_w"]
    assert geo["coverage"] >= 0.995
    assert geo_tp.report["strategy"] == "geodesic" and "default" in geo_tp.report["strategy_reason"]
    assert geo_tp.report["compensation"] == "global"


def test_projection_can_use_global_widths_too():
    surface = Surface(shapes.buzzer(40_000))
    loops = [shapes.circle(19, shapes.buzzer_height(), 256)]
    tp = slice_surface(surface, loops, SliceSettings(strategy="projection", compensation_method="global"))
    assert tp.report["compensation"] == "global"
    assert tp.report["coverage"] >= 0.99
    w = np.concatenate([p.widths for p in tp.paths])
    assert w.min() >= 0.375 - 1e-9 and w.max() <= 0.75 + 1e-9


def test_geodesic_zigzag_lines_are_w_apart_on_a_slope():
    mesh = shapes.sphere_cap(R, 60, 40_000)
    loop = shapes.circle(R * np.sin(np.radians(60)), shapes.sphere_height(R), 256)
    tp = slice_surface(mesh, [loop], SliceSettings(pattern="zigzag", angle=0, compensation=False))
    infill = [p for p in tp.paths if p.kind == "infill"]
    assert infill and tp.report["coverage"] > 0.97
    # across the scan-lines, on the surface, the next line is w away, even on the 60° flanks
    from slicing.facing import facing
    f = facing([p.points for p in infill], [p.normals for p in infill], [], 0.75)
    gaps = f.gap[(f.other >= 0) & (f.gap < 0.75)]
    assert len(gaps) > 1000
    assert np.median(gaps) == pytest.approx(0.5, abs=0.005)
    assert np.percentile(np.abs(gaps - 0.5), 90) < 0.02


def test_region_side_and_holes_found_on_the_surface():
    surface = Surface(shapes.buzzer(40_000))
    h = shapes.buzzer_height()
    loops = [shapes.circle(19, h, 256), shapes.circle(4, h, 128, centre=(7.0, 0.0))]
    region = build(surface, snap_loops(surface, loops, 0.5))
    inside = region.vertices[region.distance > 0.3]
    r_hole = np.hypot(inside[:, 0] - 7, inside[:, 1])
    assert (r_hole > 4.0).all() and (np.hypot(inside[:, 0], inside[:, 1]) < 19).all()


@pytest.mark.slow
def test_skinny_triangles_crowding_a_pole_still_give_a_full_layer():
    """A plain polar grid (as CAD exports often are) has slivers a few µm wide at the pole;
    fast marching errs most on such triangles, so the layer is judged on it too."""
    surface = Surface(shapes.polar_buzzer(40_000))
    loops = [shapes.circle(19, shapes.buzzer_height(), 256)]
    tp = slice_surface(surface, loops, SliceSettings())
    m = evaluate(surface, loops, tp, 0.5)
    assert m["coverage"] >= 0.995 and m["double_coverage"] <= 0.03 and m["spill"] <= 0.005
    assert m["width_jump_over_w"] <= 0.15


def _stadium_on_buzzer(half_length=12.0, radius=1.6):
    h = shapes.buzzer_height()
    t = np.linspace(-np.pi / 2, np.pi / 2, 64)
    xy = np.vstack([np.c_[half_length + radius * np.cos(t), radius * np.sin(t)],
                    np.c_[-half_length - radius * np.cos(t), -radius * np.sin(t)]])
    return np.c_[xy, h(np.hypot(xy[:, 0], xy[:, 1]))]


@pytest.mark.slow
@pytest.mark.parametrize("pattern", ["contour", "zigzag"])
@pytest.mark.parametrize("case", ["two holes", "long thin"])
def test_where_fronts_meet_or_a_ring_faces_itself_the_layer_still_meets_every_bar(case, pattern):
    """The two cases where iso-lines alone leave slivers: beads share out the space there by
    shifting sideways as well as widening, and no width jumps beside its neighbour."""
    surface = Surface(shapes.buzzer(60_000))
    h = shapes.buzzer_height()
    if case == "two holes":
        loops = [shapes.circle(19, h, 256), shapes.circle(4, h, 128, centre=(7.0, 0.0)),
                 shapes.circle(3, h, 128, centre=(-6.0, 5.0))]
    else:
        loops = [_stadium_on_buzzer()]
    tp = slice_surface(surface, loops, SliceSettings(pattern=pattern))
    m = evaluate(surface, loops, tp, 0.5)
    assert m["coverage"] >= 0.995 and m["double_coverage"] <= 0.03 and m["spill"] <= 0.005
    assert 0.75 - 1e-9 <= m["width_min_over_w"] and m["width_max_over_w"] <= 1.5 + 1e-9
    assert m["width_jump_over_w"] <= 0.15
    # the report the user reads says the same
    assert tp.report["coverage"] >= 0.995 and tp.report["double_coverage"] <= 0.03


def test_the_width_jump_limit_lowers_the_wider_bead_and_never_raises_one():
    from slicing.widths import limit_jumps
    x = np.linspace(0, 10, 51)
    lines = [np.c_[x, np.full_like(x, 0.5 * k), 0 * x] for k in range(3)]
    normals = [np.tile([0.0, 0, 1], (len(x), 1)) for _ in lines]
    w = np.concatenate([np.full(51, 0.5), np.full(51, 0.7), np.full(51, 0.5)])
    w[51 + 20:51 + 30] = 0.45   # a thin stretch in the middle line
    out = limit_jumps(lines, normals, w, 0.075, 0.75, rate=10.0)
    assert (out <= w + 1e-12).all()
    assert out[51:102].max() <= 0.575 + 1e-9          # the wide middle line came down to 0.5 + 0.075
    assert out[51 + 20:51 + 30] == pytest.approx(0.45)  # the thin stretch was left as it was
    assert out[:51] == pytest.approx(0.5) and out[102:] == pytest.approx(0.5)


def test_zigzag_fills_a_thin_strip_with_evenly_spaced_lines():
    surface = Surface(shapes.buzzer(60_000))
    loops = [_stadium_on_buzzer()]
    tp = slice_surface(surface, loops, SliceSettings(pattern="zigzag", angle=0))
    m = evaluate(surface, loops, tp, 0.5)
    assert m["coverage"] >= 0.98 and m["double_coverage"] <= 0.03 and m["width_jump_over_w"] <= 0.15
    # across the middle of the strip: the perimeter's two sides and the lines between, evenly
    pts = np.vstack([p.points for p in tp.paths])
    y = np.sort(pts[np.abs(pts[:, 0] - 3.0) < 0.08, 1])
    rows = np.split(y, np.flatnonzero(np.diff(y) > 0.2) + 1)
    centres = np.array([r.mean() for r in rows])
    gaps = np.diff(centres)
    assert len(centres) == 6      # perimeter, four lines, perimeter: none lost to the thin core
    # neighbours between w and 1.25 w apart: no line squeezed in, no wide gap by the perimeter
    assert 0.5 * 0.98 < gaps.min() and gaps.max() < 0.5 * 1.25


@pytest.mark.parametrize("pattern", ["contour", "zigzag"])
def test_widths_change_gradually_along_every_bead(pattern):
    """An extruder cannot change its flow in a step: along a bead the width changes by at most
    0.3 mm per mm (WIDTH_RATE), the line ends and joints of a zig-zag included."""
    from slicing.pipeline import WIDTH_RATE
    surface = Surface(shapes.buzzer(40_000))
    tp = slice_surface(surface, [shapes.circle(19, shapes.buzzer_height(), 256)], SliceSettings(pattern=pattern))
    for p in tp.paths:
        seg = np.linalg.norm(np.diff(p.points, axis=0), axis=1)
        assert (np.abs(np.diff(p.widths)) <= WIDTH_RATE * seg + 1e-9).all(), p.kind


def _wedge_plane(mode: str = "as listed", seed: int = 0) -> Surface:
    """The plane the wedge lies on (its tip on the plane's grid), as listed, with its faces
    shuffled (each face's corners turned too), or with 1e-12 mm of noise on every vertex."""
    mesh = shapes.plane(20, 200)
    v, f = mesh.vertices.copy(), mesh.faces.copy()
    rng = np.random.default_rng(seed)
    if mode == "shuffled":
        f = np.roll(f[rng.permutation(len(f))], int(rng.integers(3)), axis=1)
    elif mode == "noise":
        v += rng.normal(scale=1e-12, size=v.shape)
    return Surface(trimesh.Trimesh(v, f, process=False))


WEDGE = np.array([[-15.0, -3.0], [15.0, 0.0], [-15.0, 3.0]])   # 30 mm long, 6 mm at its base


@pytest.fixture(scope="module")
def wedge():
    xy = np.vstack([np.linspace(WEDGE[i], WEDGE[(i + 1) % 3], 60, endpoint=False) for i in range(3)])
    loops = [np.c_[xy, np.zeros(len(xy))]]
    plane = _wedge_plane()
    return plane, loops, slice_surface(plane, loops, SliceSettings())


def _wedge_bars(m):
    """The wedge's bars: a region narrowing to a tip is covered, with the tip's spill held."""
    assert 0.99 <= m["coverage"] and m["spill"] <= 0.005 and m["width_jump_over_w"] <= 0.15
    assert m["double_coverage"] <= 0.05   # gap beads no narrower than 0.75 w overlap thin spindles


@pytest.mark.slow
def test_where_a_region_narrows_gap_fill_beads_take_the_spindles_ahead_of_ring_tips(wedge):
    """A wedge: each ring ends in a tip where the region gets too thin for it, and the strand
    ahead of the tip faces no bead sideways; it is found bare and gets a gap-fill bead."""
    plane, loops, tp = wedge
    without = evaluate(plane, loops, slice_surface(plane, loops, SliceSettings(gap_fill=False)), 0.5)
    m = evaluate(plane, loops, tp, 0.5)
    assert tp.report["gapfill_paths"] >= 2
    # the last 1.9 mm of the tip is thinner than the narrowest bead: 0.4 % of the wedge stays bare
    assert without["coverage"] < 0.98 < 0.99 <= m["coverage"]
    _wedge_bars(m)


@pytest.mark.slow
@pytest.mark.parametrize("mode, seed", [("shuffled", 1), ("noise", 0)])
def test_the_wedge_slices_alike_listed_in_any_order_or_moved_by_float_noise(wedge, mode, seed):
    """The same part with its faces listed in another order gives the same tool-path, bit for bit;
    moved by 1e-12 mm of noise it still meets the wedge's bars. Before, the gap fill turned on the
    listing (ties fell to the lowest face, its samples were drawn in face order) and on the noise:
    this shuffle covered 98.68 % and this noise 98.80 %, under the bar, the listing 99.13 %."""
    _, loops, listed = wedge
    plane = _wedge_plane(mode, seed)
    tp = slice_surface(plane, loops, SliceSettings())
    if mode == "shuffled":
        assert len(tp.paths) == len(listed.paths)
        for a, b in zip(tp.paths, listed.paths):
            assert a.kind == b.kind and np.array_equal(a.points, b.points) and np.array_equal(a.widths, b.widths)
    _wedge_bars(evaluate(plane, loops, tp, 0.5))


def test_a_field_seeded_near_its_curve_stays_true_past_the_seeded_band():
    """The zig-zag's reference field on the example buzzer's dome (radius ~50 mm, a polar mesh
    with a pole vertex): distances from the section y = 0, carried by fast marching from the
    straight-line seeds within NEAR_EXACT of it, just past that band (up to 4 mm, where the
    dome's curvature puts the distance to the curve under 0.01 mm off the geodesic one) stay
    within 0.15 mm of it, 90 % of them within 0.03 mm (first-order marching's own error). Before,
    a seed's face reaching past the band started its outer corners too far and held them: 0.25 mm
    off beside the pole, a kink in every zig-zag line across it."""
    from pathlib import Path
    from slicing import load_boundary, load_mesh
    from slicing.surface_region import NEAR_EXACT
    example = Path(__file__).resolve().parents[2] / "examples" / "buzzer"
    surface = Surface(load_mesh(str(example / "buzzer.stl")))
    region = build(surface, snap_loops(surface, load_boundary(str(example / "boundary.json")), 0.5))
    curves = region.iso_lines(region.vertices[:, 1], 0.0)
    field = region.distance_from([region.sources(a, b, t) for _, a, b, t, _ in curves], near=NEAR_EXACT,
                                 closed=[c for *_, c in curves])
    exact, _ = SegmentSet([c[0] for c in curves]).nearest(region.vertices)
    band = (exact > NEAR_EXACT) & (exact < 4.0) & (np.hypot(*region.vertices[:, :2].T) < 6.0)
    assert band.sum() > 50
    err = np.abs(field[band] - exact[band])
    assert err.max() < 0.15 and np.percentile(err, 90) < 0.03, np.percentile(err, [90, 100])


def test_a_zigzag_turns_along_the_edge_and_bends_only_its_line_tips():
    """Each U-turn of the example buzzer's zig-zag: the connector runs from one line's tip
    along the edge it was walked on to the next line's, and every point of it but its two ends
    lies on that edge. A line run backwards in a path (the member -i - 1) was once taken for a
    connector by indexing the curves from the end: each of the 39 bent the ends of the two real
    connectors beside it (so one end of every one of the 78) along some far curve's direction,
    up to 57 µm off the edge (corners of 20-50° and segments of microns there, where Klipper
    stops at each move the platter's turn alone makes)."""
    from pathlib import Path
    from slicing import geodesic, load_boundary, load_mesh
    example = Path(__file__).resolve().parents[2] / "examples" / "buzzer"
    s = SliceSettings(pattern="zigzag")
    surface = Surface(load_mesh(str(example / "buzzer.stl")))
    plan = geodesic.plan(surface, snap_loops(surface, load_boundary(str(example / "boundary.json")), 0.5), s)
    w = s.width
    edge = [pts for pts, *_ in plan.region.iso_lines(plan.region.distance,
                                                        (s.perimeters + 0.5 - geodesic.CONNECTOR_OVERLAP) * w)]
    curves = plan.pattern.curves
    turns = [(m[k - 1], m[k], m[k + 1]) for kind, m in plan.pattern.paths if kind == "infill"
             for k in range(1, len(m) - 1) if m[k] >= 0 and curves[m[k]].kind == "connector"]
    assert len(turns) > 50
    for before, c, after in turns:
        line_end = curves[before].points[-1] if before >= 0 else curves[-before - 1].points[0]
        line_start = curves[after].points[0] if after >= 0 else curves[-after - 1].points[-1]
        p = curves[c].points
        assert np.array_equal(p[0], line_end) and np.array_equal(p[-1], line_start)
        off, _ = SegmentSet(edge).nearest(p[1:-1])
        assert off.max(initial=0.0) < 1e-3 * w, (c, off.max())
