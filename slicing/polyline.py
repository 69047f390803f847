"""Polylines as arrays: lengths, densifying, and nearest points on many segments at once."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from . import vec3

PARALLEL = 4096   # queries: a batch at least this big is shared among the cores


def segment_lengths(points: np.ndarray) -> np.ndarray:
    return vec3.norm(np.diff(points, axis=0))


def densify(points: np.ndarray, max_len: float) -> np.ndarray:
    """Insert points so no segment is longer than max_len (the original points are kept)."""
    return points if len(points) < 2 else resample(points, max_len)[0]


def resample(points: np.ndarray, max_len: float):
    """densify, and where each new point lies: (points, segment start, t), so values carried by
    the old points can be interpolated onto the new ones."""
    seg = segment_lengths(points)
    n = np.maximum(1, np.ceil(seg / max_len).astype(int))
    t = _fractions(n)
    start = np.repeat(np.arange(len(seg)), n)
    out = points[start] + t[:, None] * (points[start + 1] - points[start])
    return np.vstack([out, points[-1:]]), np.append(start, len(seg) - 1), np.append(t, 1.0)


def simplify(points: np.ndarray, tol: float) -> np.ndarray:
    """Douglas-Peucker: the fewest of the points (both ends kept) with every point left out
    within tol of the segment kept over it, so the kept segments lie within tol of the polyline."""
    if len(points) < 3:
        return points
    keep = np.zeros(len(points), dtype=bool)
    keep[[0, -1]] = True
    stack = [(0, len(points) - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        ab = points[b] - points[a]
        q = points[a + 1:b] - points[a]
        t = np.clip(q @ ab / max(ab @ ab, 1e-300), 0.0, 1.0)
        off = np.linalg.norm(q - t[:, None] * ab, axis=1)
        k = int(off.argmax())
        if off[k] > tol:
            keep[a + 1 + k] = True
            stack += [(a, a + 1 + k), (a + 1 + k, b)]
    return points[keep]


def _fractions(n: np.ndarray) -> np.ndarray:
    total = int(n.sum())
    first = np.repeat(np.cumsum(n) - n, n)
    return (np.arange(total) - first) / np.repeat(n, n)


class SegmentSet:
    """Many polylines' segments, for nearest-point queries with per-vertex values (widths)."""

    def __init__(self, polylines: list[np.ndarray], values: list[np.ndarray] | None = None):
        a, b, va, vb, lab, arc, loop = [], [], [], [], [], [], []
        for i, p in enumerate(polylines):
            if len(p) < 2:
                continue
            a.append(p[:-1])
            b.append(p[1:])
            seg = segment_lengths(p)
            arc.append(np.cumsum(seg) - 0.5 * seg)
            closed = np.linalg.norm(p[-1] - p[0]) <= 1e-9
            loop.append(np.full(len(p) - 1, seg.sum() if closed else np.inf))
            v = values[i] if values is not None else np.zeros(len(p))
            va.append(v[:-1])
            vb.append(v[1:])
            lab.append(np.full(len(p) - 1, i))
        self.empty = not a
        if self.empty:
            return
        self.a, self.b = np.vstack(a), np.vstack(b)
        self.va, self.vb = np.concatenate(va), np.concatenate(vb)
        self.label = np.concatenate(lab)
        self.arc = np.concatenate(arc)      # arc length along its polyline at each segment's middle
        self.loop = np.concatenate(loop)    # the polyline's length when closed, else inf
        self.tree = cKDTree(0.5 * (self.a + self.b))
        # per segment once, not per (query, candidate) pair: the same numbers, bit for bit
        self.d = self.b - self.a
        self.dd = np.maximum(np.einsum("sj,sj->s", self.d, self.d), 1e-300)
        self.dv = self.vb - self.va

    def candidates(self, query: np.ndarray, k: int = 8):
        """Distances, parameters and values on the k segments nearest (by midpoint) to each query."""
        k = min(k, len(self.a))
        # both cores for a big batch; a small one (the report's spacing: a ring against the one
        # outside it, 40 a slice) costs more in starting threads than it saves
        _, idx = self.tree.query(query, k=k, workers=-1 if len(query) >= PARALLEL else 1)
        idx = idx.reshape(len(query), k)
        a, d = self.a[idx], self.d[idx]
        t = np.einsum("qkj,qkj->qk", query[:, None, :] - a, d) / self.dd[idx]
        t = np.clip(t, 0.0, 1.0)
        foot = a + t[..., None] * d
        dist = vec3.norm(query[:, None, :] - foot)
        value = self.va[idx] + t * self.dv[idx]
        return dist, value, self.label[idx], idx

    def apart_along(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Distance along their polyline between segments i and j (inf on different polylines),
        the short way round a closed one."""
        d = np.abs(self.arc[i] - self.arc[j])
        d = np.minimum(d, self.loop[i] - d)
        return np.where(self.label[i] == self.label[j], d, np.inf)

    def nearest(self, query: np.ndarray, k: int = 8):
        """Distance to the nearest segment and the value interpolated there."""
        dist, value, _, _ = self.candidates(query, k)
        j = dist.argmin(axis=1)
        r = np.arange(len(query))
        return dist[r, j], value[r, j]
