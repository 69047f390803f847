"""Boundaries that are no region are refused before anything is planned, naming loop and point:
self-crossing loops (figure-8, bow-tie, pentagram; through a shared vertex too), holes crossing or
outside the outer loop, a loop given twice, a region too small for a bead, too many points."""
from __future__ import annotations

import numpy as np
import pytest

from slicing import Surface, shapes
from slicing.boundary_check import MAX_POINTS, check_loops, check_point_count, check_region
from slicing.crossings import candidate_pairs, first_self_intersection
from slicing.errors import SliceInputError
from slicing.pipeline import snap_loops

H = shapes.buzzer_height()


@pytest.fixture(scope="module")
def surface():
    return Surface(shapes.buzzer(40_000))


def on_top(xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy, dtype=float)
    return np.c_[xy, H(np.hypot(xy[:, 0], xy[:, 1]))]


def ring(r: float, n: int, cx: float = 0.0, cy: float = 0.0) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return on_top(np.c_[cx + r * np.cos(a), cy + r * np.sin(a)])


def refused(surface, loops, width=0.5) -> str:
    with pytest.raises(SliceInputError) as err:
        loops = snap_loops(surface, loops, 0.5)
        check_loops(surface, loops)
        check_region(surface, loops, width)
    return str(err.value)


def test_good_boundaries_pass(surface):
    for loops in ([ring(19, 256)], [ring(15, 120), ring(5, 60)], [ring(15, 120), ring(3, 40, 6), ring(3, 40, -6)]):
        loops = snap_loops(surface, loops, 0.5)
        check_loops(surface, loops)
        check_region(surface, loops, 0.5)


def test_figure_eight_is_refused_naming_loop_and_points(surface):
    a = np.linspace(0, 2 * np.pi, 201, endpoint=False)   # odd: the crossing falls mid-edge
    msg = refused(surface, [on_top(np.c_[12 * np.sin(a), 6 * np.sin(2 * a)])])
    assert "loop 0 (outer) crosses itself (edge" in msg and "point" in msg


def test_figure_eight_through_a_shared_vertex_is_refused(surface):
    a = np.linspace(0, 2 * np.pi, 200, endpoint=False)   # even: the loop passes point 0 twice
    msg = refused(surface, [on_top(np.c_[12 * np.sin(a), 6 * np.sin(2 * a)])])
    assert "loop 0 (outer) crosses itself" in msg


@pytest.mark.parametrize("name,xy", [
    ("bow-tie", [[-10, -8], [10, 8], [10, -8], [-10, 8]]),
    ("pentagram", np.c_[12 * np.cos(np.arange(5) * 4 * np.pi / 5), 12 * np.sin(np.arange(5) * 4 * np.pi / 5)]),
])
def test_self_crossing_polygons(surface, name, xy):
    msg = refused(surface, [on_top(xy)])
    assert "loop 0 (outer) crosses itself (edge 0-1 crosses edge 2-3)" in msg, msg


def test_hole_crossing_the_outer_loop(surface):
    msg = refused(surface, [ring(15, 120), ring(5, 60, cx=12)])
    assert "loop 1 (hole 1) crosses the outer loop" in msg and "point" in msg


def test_hole_outside_the_outer_loop(surface):
    msg = refused(surface, [ring(8, 120, cx=-8), ring(3, 60, cx=10)])
    assert "loop 1 (hole 1) is not inside the outer loop" in msg and "point 0" in msg


def test_duplicate_loops(surface):
    msg = refused(surface, [ring(15, 120), ring(15, 120)[::-1]])   # the 378 GiB MemoryError once
    assert "loop 1 (hole 1) repeats loop 0 (outer)" in msg and "point 0" in msg
    msg = refused(surface, [ring(15, 120), ring(4, 40, 6), np.roll(ring(4, 40, 6), 7, axis=0)])
    assert "loop 2 (hole 2) repeats loop 1 (hole 1)" in msg


def test_holes_overlapping_each_other(surface):
    msg = refused(surface, [ring(15, 120), ring(4, 60, 2), ring(4, 60, -2)])
    assert "loop 1 (hole 1) and loop 2 (hole 2) overlap" in msg


def test_tiny_region(surface):
    msg = refused(surface, [ring(0.1, 20)])
    assert "region too small for one bead" in msg and "loop 0 (outer)" in msg and "point 0" in msg


def test_point_count_has_its_own_message():
    loops = [np.zeros((MAX_POINTS - 10, 3)), np.zeros((20, 3))]
    with pytest.raises(SliceInputError, match=f"{MAX_POINTS + 10} points in 2 loop"):
        check_point_count(loops)
    check_point_count([np.zeros((MAX_POINTS, 3))])


def test_candidate_pairs_grow_linearly():
    """What makes the check O(n log n): the pairs tested exactly grow like n, not n²; one very
    long edge among short ones (which a plain radius search would pair with everything) too."""
    counts = []
    for n in (1_000, 10_000, 100_000):
        p = ring(15, n)[:, :2]
        p[0] = [60.0, 0.0]      # one edge 45 mm long, the others about 1/n of the circle
        counts.append(len(candidate_pairs(p, np.roll(p, -1, axis=0))))
    assert counts[2] < 12 * counts[1] < 144 * counts[0], counts
    assert counts[2] < 10 * 100_000


def test_first_self_intersection_on_flat_loops():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert first_self_intersection(square) is None
    assert first_self_intersection(square[[0, 2, 1, 3]]) == (0, 2)
    big = ring(15, 100_000)[:, :2]
    assert first_self_intersection(big) is None
    big[50_000] = big[0] + [0.0, 1e-9]  # one point pulled across to the start: it touches
    assert first_self_intersection(big) is not None
