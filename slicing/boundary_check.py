"""Is the boundary a region at all? The checks a boundary must pass before anything is planned:
not too many points, no loop given twice, no loop that crosses or touches itself or another,
holes inside the outer loop, and room for one bead. Each error names the loop and a point.

Crossings are found in O(n log n): every edge is cut into pieces no longer than h (about the
typical edge length, and never so short that the pieces outnumber 5n), so two edges can meet
only where two of their pieces' midpoints lie within h of each other; a k-d tree gives those
pairs, and the exact test runs on them alone, all at once. Edges are chords of surface curves,
so a pair is tested in the surface's tangent plane where they meet (in their own plane for flat
loops). Contact counts, not only a proper crossing: a figure-8 through a shared vertex, or a
hole running along the outer loop, is no more a region than a bow-tie (the messages say
"crosses" for both).
"""
from __future__ import annotations

import numpy as np

from .crossings import loop_index, touching_edges
from .errors import SliceInputError
from .io import loop_name

MAX_POINTS = 20_000   # over all loops: a bigger boundary is a sign of an unsimplified export


def check_point_count(loops: list[np.ndarray], where: str = "boundary", limit: int = MAX_POINTS) -> None:
    total = sum(len(l) for l in loops)
    if total > limit:
        raise SliceInputError(f"{where}: {total} points in {len(loops)} loop(s), more than the "
                              f"{limit} a boundary may have; simplify it (points 0.2 mm apart "
                              f"are plenty)")


def tangent_axes(surface):
    """basis_at for loops on ``surface``: two unit axes across its normal at each point."""
    def basis_at(points: np.ndarray) -> np.ndarray:
        _, _, face, bary = surface.snap(points, 0.1)
        n = surface.normals_at(face, bary)
        e1 = np.cross(n, np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
        e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
        return np.stack([e1, np.cross(n, e1)], axis=1)
    return basis_at


def check_duplicates(loops: list[np.ndarray], where: str = "boundary") -> None:
    """A loop given twice (in any direction, from any start): same points, to 1 µm."""
    seen: dict[frozenset, int] = {}
    for k, loop in enumerate(loops):
        key = frozenset(map(tuple, np.round(loop / 1e-3).astype(np.int64).tolist()))
        if key in seen:
            raise SliceInputError(f"{where}: {loop_name(k)} repeats {loop_name(seen[key])} "
                                  f"(the same {len(loop)} points; its point 0 is "
                                  f"{_xyz(loop[0])}): remove one of them")
        seen[key] = k


def check_loops(surface, loops: list[np.ndarray], where: str = "boundary") -> None:
    """Loops given twice, or crossing or touching themselves or each other."""
    check_duplicates(loops, where)
    hits = touching_edges(loops, tangent_axes(surface) if loops[0].shape[1] == 3 else None)
    if not len(hits):
        return
    loop_id, index, _ = loop_index(loops)
    i, j = hits[np.lexsort((hits[:, 1], hits[:, 0]))[0]]
    li, lj, si, sj = int(loop_id[i]), int(loop_id[j]), int(index[i]), int(index[j])
    ni, nj = len(loops[li]), len(loops[lj])
    at = _xyz(np.vstack(loops)[i])
    if li == lj:
        raise SliceInputError(f"{where}: {loop_name(li)} crosses itself (edge {si}-{(si + 1) % ni} "
                              f"crosses edge {sj}-{(sj + 1) % nj}): the edges from point {si} and "
                              f"point {sj} meet, near {at}")
    if li == 0:
        raise SliceInputError(f"{where}: {loop_name(lj)} crosses the outer loop, so it is not inside "
                              f"it: its edge from point {sj} to {(sj + 1) % nj} meets the outer loop's "
                              f"edge from point {si} to {(si + 1) % ni}")
    raise SliceInputError(f"{where}: {loop_name(li)} and {loop_name(lj)} overlap (their edges cross): "
                          f"the edge from point {si} of the first meets the edge from point {sj} of "
                          f"the second")


def check_region(surface, loops: list[np.ndarray], width: float, where: str = "boundary"):
    """The region the loops enclose on the surface: holes inside it, room for one bead.
    Returns the region (surface_region.SurfaceRegion)."""
    from .surface_region import build
    span = float(np.ptp(loops[0], axis=0).max())

    def too_small(detail: str) -> SliceInputError:
        return SliceInputError(
            f"{where}: region too small for one bead of width {width} mm: the points of "
            f"{loop_name(0)} span {span:.3g} mm{detail} (point 0 is at {_xyz(loops[0][0])})")
    if span < width:  # narrower than a bead everywhere: no need to look at the surface
        raise too_small("")
    try:
        region = build(surface, loops)
    except SliceInputError as exc:
        if str(exc).startswith("region too small"):
            raise too_small(", and it holds no whole triangle of the mesh") from None
        raise
    depth = float(region.distance.max())
    if depth < 0.5 * width:
        raise too_small(f" and the farthest point inside is {max(depth, 0):.3g} mm from the boundary")
    return region


def _xyz(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{c:.3f}" for c in p) + ")"
