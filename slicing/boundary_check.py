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
from scipy.spatial import cKDTree

from .errors import SliceInputError
from .io import loop_name

MAX_POINTS = 20_000   # over all loops: a bigger boundary is a sign of an unsimplified export
EPS = 1e-9            # in edge parameter: how far past an end still counts as touching it


def check_point_count(loops: list[np.ndarray], where: str = "boundary", limit: int = MAX_POINTS) -> None:
    total = sum(len(l) for l in loops)
    if total > limit:
        raise SliceInputError(f"{where}: {total} points in {len(loops)} loop(s), more than the "
                              f"{limit} a boundary may have; simplify it (points 0.2 mm apart "
                              f"are plenty)")


def candidate_pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(m, 2) edge index pairs i < j whose edges (a[i], b[i]) and (a[j], b[j]) may touch."""
    d = b - a
    length = np.linalg.norm(d, axis=1)
    n = len(a)
    h = max(float(np.median(length)), float(length.sum()) / (4 * n), 1e-12)
    pieces = np.maximum(1, np.ceil(length / h)).astype(np.int64)
    edge = np.repeat(np.arange(n), pieces)
    k = np.arange(len(edge)) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    mid = a[edge] + ((k + 0.5) / pieces[edge])[:, None] * d[edge]
    # two pieces (each at most h long) that meet have midpoints at most h apart
    pairs = cKDTree(mid).query_pairs(h * (1 + 1e-6) + 1e-12, output_type="ndarray")
    e = np.sort(edge[pairs], axis=1)
    e = e[e[:, 0] != e[:, 1]]
    return np.unique(e, axis=0) if len(e) else e.reshape(0, 2)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]


def contacts_2d(p: np.ndarray, r: np.ndarray, q: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Whether segments p + t·r and q + u·s (t, u in [0, 1]) share a point, per row."""
    rxs, qp = _cross(r, s), q - p
    rr = np.einsum("ij,ij->i", r, r).clip(1e-300)
    ss = np.einsum("ij,ij->i", s, s).clip(1e-300)
    parallel = np.abs(rxs) <= 1e-12 * np.sqrt(rr * ss)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = _cross(qp, s) / rxs
        u = _cross(qp, r) / rxs
    crossing = ~parallel & (t >= -EPS) & (t <= 1 + EPS) & (u >= -EPS) & (u <= 1 + EPS)
    # parallel: on one line (q off p's line by ~0) and overlapping along it
    collinear = parallel & (np.abs(_cross(qp, r)) <= 1e-9 * rr)
    t0 = np.einsum("ij,ij->i", qp, r) / rr
    t1 = t0 + np.einsum("ij,ij->i", s, r) / rr
    overlap = collinear & (np.maximum(t0, t1) >= -EPS) & (np.minimum(t0, t1) <= 1 + EPS)
    return crossing | overlap


def _loop_index(loops: list[np.ndarray]):
    loop_id = np.concatenate([np.full(len(l), k) for k, l in enumerate(loops)])
    index = np.concatenate([np.arange(len(l)) for l in loops])
    size = np.array([len(l) for l in loops])[loop_id]
    return loop_id, index, size


def touching_edges(loops: list[np.ndarray], basis_at=None) -> np.ndarray:
    """(m, 2) pairs of non-adjacent edges (flat indices over all loops, edge i from point i to
    the next) that touch. ``basis_at(points) -> (m, 2, 3)`` gives tangent-plane axes for 3D
    loops; 2D loops are tested as they are."""
    a = np.vstack(loops)
    b = np.vstack([np.roll(l, -1, axis=0) for l in loops])
    pairs = candidate_pairs(a, b)
    loop_id, index, size = _loop_index(loops)
    i, j = pairs[:, 0], pairs[:, 1]
    gap = np.abs(index[i] - index[j])
    adjacent = (loop_id[i] == loop_id[j]) & ((gap == 1) | (gap == size[i] - 1))
    i, j = i[~adjacent], j[~adjacent]
    if not len(i):
        return np.zeros((0, 2), dtype=np.int64)
    if a.shape[1] == 3:
        axes = basis_at(0.25 * (a[i] + b[i] + a[j] + b[j]))

        def flat(v):
            return np.einsum("mkd,md->mk", axes, v)
        hit = contacts_2d(flat(a[i]), flat(b[i] - a[i]), flat(a[j]), flat(b[j] - a[j]))
    else:
        hit = contacts_2d(a[i], b[i] - a[i], a[j], b[j] - a[j])
    return np.stack([i[hit], j[hit]], axis=1)


def first_self_intersection(path: np.ndarray) -> tuple[int, int] | None:
    """Indices (i, j), i < j, of a pair of non-adjacent edges of one flat loop that touch."""
    hits = touching_edges([np.asarray(path, dtype=np.float64)])
    if not len(hits):
        return None
    first = hits[np.lexsort((hits[:, 1], hits[:, 0]))[0]]
    return int(first[0]), int(first[1])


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
    loop_id, index, _ = _loop_index(loops)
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
