"""Zig-zag on the real-mesh corpus (issue 11) where it used to fall short, judged by the
strategy-independent evaluator as benchmarks/bench_real_meshes.py judges it."""
import numpy as np
import pytest

from benchmarks import corpus
from slicing import SliceSettings, slice_surface
from slicing.evaluate import evaluate
from slicing.pipeline import prepare, snap_loops

MESHES = {"sliver CAD wall": corpus.sliver_cad, "torus up the tube": corpus.torus}


@pytest.mark.parametrize("name", MESHES)
def test_zigzag_on_the_sliver_wall_and_the_torus_meets_every_bar(name):
    """Before: the sliver wall 99.06 % covered, 4.59 % double; the torus 99.40 %, 3.02 %
    (a line's own connector squeezed it at every turn; connectors doubled the perimeter)."""
    mesh, loops = MESHES[name]()
    s = SliceSettings(pattern="zigzag")
    tp = slice_surface(mesh.copy(), loops, s)
    surface, _ = prepare(mesh.copy(), loops, s, np.inf)
    m = evaluate(surface, snap_loops(surface, loops, s.snap_tolerance), tp, s.width)
    assert m["coverage"] >= 0.995
    assert m["double_coverage"] <= 0.03
    assert m["spill"] <= 0.005
    assert 0.75 - 1e-9 <= m["width_min_over_w"] and m["width_max_over_w"] <= 1.5 + 1e-9
    assert m["width_jump_over_w"] <= 0.15 + 1e-9



def _nudged(mesh, seed):
    import trimesh
    rng = np.random.default_rng(seed)
    return trimesh.Trimesh(mesh.vertices + rng.uniform(-1e-9, 1e-9, mesh.vertices.shape), mesh.faces, process=False)


def test_a_part_moved_by_1e_9_mm_is_refined_into_the_same_triangles():
    """The creased CAD part's edges halve down to exactly w: whether float noise split them once
    more decided between 24,760 and 30,720 faces, and the tool-path moved 0.2 mm with it."""
    mesh, loops = corpus.creased_cad()
    s = SliceSettings()
    base, _ = prepare(mesh, loops, s)
    for seed in (1, 2, 3):
        other, _ = prepare(_nudged(mesh, seed), loops, s)
        assert np.array_equal(base.mesh.faces, other.mesh.faces)
        assert np.abs(base.mesh.vertices - other.mesh.vertices).max() < 1e-8


