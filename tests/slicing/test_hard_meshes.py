"""Issue 26's hard meshes (benchmarks/corpus.py makes them; the public ones are read from
../shared/meshes and skipped, saying so, when it is absent), judged as
benchmarks/bench_real_meshes.py judges them: a scan of many bodies with fins on three-face edges,
a skin over an inner body, a cap cut 30 µm inside its rim, 60-90° creases, a sculpted bust, a
low-poly solid."""
import numpy as np
import pytest
import trimesh

from benchmarks import corpus
from slicing import SliceSettings, slice_surface
from slicing.errors import SliceInputError
from slicing.evaluate import evaluate
from slicing.intake import Patch, keep_pieces
from slicing.io import loop_name
from slicing.pipeline import prepare, snap_loops
from slicing.surface_region import build


def _edge_face_counts(faces: np.ndarray) -> np.ndarray:
    e = np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0, return_counts=True)[1]


def test_fins_folded_over_the_scan_are_cut_off_and_what_is_kept_has_two_faces_per_edge():
    """Before: the boundary was refused as running over 8 bodies (nearest vertex); with the
    fins folded flat over the surface, the flattest pair on their edges cut the surface's own
    faces off instead (holes in the region, 59 contour paths)."""
    mesh, loops = corpus.scan_of_many_bodies()
    surface, part = prepare(mesh, loops, SliceSettings())
    assert _edge_face_counts(np.asarray(surface.mesh.faces)).max() <= 2
    # the body's faces near the region all stayed: not one hole where a fin stood
    assert len(trimesh.Trimesh(surface.mesh.vertices, surface.mesh.faces).outline().entities) == 1
    lines = part.lines()
    assert any("edges shared by more than two faces" in l for l in lines), lines
    assert any("set aside" in l and "mm²" in l for l in lines), lines


def test_a_fin_left_on_the_kept_piece_is_dropped_and_its_area_reported():
    """A piece whose fin shares its vertices with the surface (as a three-face edge left after
    the cut does): the fin's two faces go, 0.5 mm² said in the report, every edge two-faced."""
    n = 10
    xs = np.linspace(0.0, 10.0, n + 1)
    x, y = np.meshgrid(xs, xs, indexing="ij")
    v = np.c_[x.ravel(), y.ravel(), np.zeros(x.size)]
    idx = np.arange(v.shape[0]).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[:-1, 1:], idx[1:, 1:]
    f = np.vstack([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    e0, e1 = idx[5, 5], idx[6, 5]                     # an edge in the middle, 1 mm long
    v = np.vstack([v, [[5.5, 5.0, 1.0], [6.0, 5.0, 1.0]]])
    f = np.vstack([f, [[e0, e1, len(v) - 2], [e1, len(v) - 1, len(v) - 2]]])
    mesh = trimesh.Trimesh(v, f, process=False)
    p = Patch(mesh, np.array([5.0, 5.0, 0.0]), np.inf, {"nonmanifold_edges": 1})   # as intake counted it
    p.piece = np.zeros(len(f), dtype=np.int64)
    loop = np.c_[5 + 3 * np.cos(np.linspace(0, 6.28, 64)), 5 + 3 * np.sin(np.linspace(0, 6.28, 64)), np.zeros(64)]
    keep_pieces(p, [loop], loop_name)
    assert _edge_face_counts(np.asarray(p.mesh.faces)).max() <= 2
    assert len(p.mesh.faces) == 2 * n * n
    assert p.mended["fin_faces"] == 2 and p.mended["fin_area_mm2"] == pytest.approx(0.5 + 0.25, abs=1e-6)
    assert any("fins" in l and "0.75 mm²" in l for l in p.lines()), p.lines()


def test_the_boundary_is_on_the_skin_not_on_the_finer_body_under_it():
    """Before: refused, "runs over 2 separate bodies" (the inner body's vertices were nearer)."""
    mesh, loops = corpus.skin_over_inner_body()
    surface, _ = prepare(mesh, loops, SliceSettings())
    r = np.linalg.norm(surface.mesh.vertices, axis=1)
    assert r.min() > 29.9       # the skin (radius 30 and up), none of the inner body's (29.7 and up)


def test_a_boundary_that_truly_crosses_two_bodies_is_refused_naming_its_points():
    mesh, loops = corpus.skin_over_inner_body()
    inner = loops[0] * (29.7 / 30.0)                    # the second half of the loop on the inner body
    half = len(loops[0]) // 2
    crossing = np.vstack([loops[0][:half], trimesh.proximity.closest_point(mesh, inner[half:])[0]])
    from slicing import intake
    part = intake.patch(mesh, [crossing])
    with pytest.raises(SliceInputError, match=r"loop 0 \(outer\) runs over 2 separate bodies .*points \d+\.\.\d+"):
        intake.keep_pieces(part, [crossing], loop_name, 0.1)


def _judge(mesh, loops, pattern, judged_on=None):
    """The evaluator's figures for the mesh sliced with ``pattern``, and its paths but gap fill.
    ``judged_on``: what it is judged on, made once for both patterns (``_judged_on``)."""
    s = SliceSettings(pattern=pattern)
    tp = slice_surface(mesh.copy(), loops, s)
    surface, snapped, region = judged_on or _judgement_surface(mesh, loops)
    m = evaluate(surface, snapped, tp, s.width, region)
    return m, sum(1 for p in tp.paths if p.kind != "gapfill")


def _judgement_surface(mesh, loops):
    """What a tool-path is judged on, whatever its pattern: the whole mesh mended and refined
    (the width and snap tolerance are the pattern's defaults either way), the boundary snapped
    to it, the region found on it."""
    s = SliceSettings()
    surface, _ = prepare(mesh.copy(), loops, s, np.inf)
    snapped = snap_loops(surface, loops, s.snap_tolerance)
    return surface, snapped, build(surface, snapped)


_JUDGED_ON: dict = {}


def _judged_on(name, make):
    """The mesh ``make()`` reads, its loops and its ``_judgement_surface``, once for the two
    patterns of a mesh (12-14 s of CPU on beast.obj, of its 25 s a pattern): their tests run
    one after the other on one worker (``_by_mesh``'s group). One mesh held at a time."""
    if name not in _JUDGED_ON:
        _JUDGED_ON.clear()
        mesh, loops = make()
        _JUDGED_ON[name] = mesh, loops, _judgement_surface(mesh, loops)
    return _JUDGED_ON[name]


def _by_mesh(names):
    """The mesh names as parameters, each mesh's tests in a worker group of their own."""
    return [pytest.param(n, marks=pytest.mark.xdist_group(f"hard mesh {n}")) for n in names]


def _check(m, paths, pattern):
    assert m["coverage"] >= 0.995, m["coverage"]
    assert m["double_coverage"] <= 0.03, m["double_coverage"]
    assert m["spill"] <= 0.005, m["spill"]
    if pattern == "contour":
        assert paths <= 3, paths


# (the pattern varies first: a mesh's two tests are next to each other)
@pytest.mark.slow
@pytest.mark.parametrize("pattern", ["contour", "zigzag"])
@pytest.mark.parametrize("name", _by_mesh(corpus.HARD))
def test_every_hard_mesh_meets_the_bars(name, pattern):
    mesh, loops, judged_on = _judged_on(name, corpus.HARD[name])
    _check(*_judge(mesh, loops, pattern, judged_on), pattern)


@pytest.mark.slow
@pytest.mark.parametrize("pattern", ["contour", "zigzag"])
@pytest.mark.parametrize("name", _by_mesh(corpus.PUBLIC))
def test_every_public_mesh_meets_the_bars(name, pattern):
    file, make = corpus.PUBLIC[name]
    if not (corpus.SHARED_MESHES / file).is_file():
        pytest.skip(f"{corpus.SHARED_MESHES / file} is absent: the public test meshes are read from there")
    mesh, loops, judged_on = _judged_on(name, make)
    _check(*_judge(mesh, loops, pattern, judged_on), pattern)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["creased_cad", "torus", "scan"])
def test_a_disc_region_of_the_first_corpus_is_a_contour_of_at_most_three_paths(name):
    """Before: the creased part 5 paths, the torus 4 (its middle split into dots), the scan 6
    (rings broken open by its holes)."""
    mesh, loops = getattr(corpus, name)()
    _check(*_judge(mesh, loops, "contour"), "contour")


@pytest.mark.slow
def test_zigzag_reaches_the_edge_of_the_creased_part():
    """Issue 26's zig-zag to the edge, as one looking at the print checks it: the bare slivers
    within 1 mm of the boundary (the notches beside each U-turn's round corner, on the side away
    from its connector, where the line ends meet the perimeter) come to under 0.18 % of the region
    on the part with 60-90° creases. Before the line ends bent their tips into those notches and
    held their width: 0.22 % (0.99 mm²), after 0.16 % (0.72 mm²)."""
    from slicing.evaluate import misses
    mesh, loops = corpus.steep_creases()
    s = SliceSettings(pattern="zigzag")
    tp = slice_surface(mesh.copy(), loops, s)
    surface, _ = prepare(mesh.copy(), loops, s, np.inf)
    snapped = snap_loops(surface, loops, s.snap_tolerance)
    m = misses(surface, snapped, tp)
    assert m["miss_near_edge"] < 0.0018, m
    _check(evaluate(surface, snapped, tp, s.width), 1, "zigzag")
