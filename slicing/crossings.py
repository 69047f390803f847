"""Which edges of flat or surface loops touch: candidate pairs from a k-d tree, then an exact test.

Boundary checks and region building both ask it, so it sits below both.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

EPS = 1e-9            # in edge parameter: how far past an end still counts as touching it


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


def loop_index(loops: list[np.ndarray]):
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
    loop_id, index, size = loop_index(loops)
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
