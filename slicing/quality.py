"""The layer's quality report: bead spacing, coverage of the region, widths.

Coverage is estimated on the surface: the flat region is sampled on a jittered grid, each sample
is cast onto the surface and weighted by the surface area it stands for (1 / |n·d|), and a sample
counts as covered when it lies within half the local width of some bead's centreline.
"""
from __future__ import annotations

import numpy as np
import pyclipper

from . import clip, vec3

from .polyline import SegmentSet

FOLD = 2.0  # of the width: parts of one path this far apart along it are distinct beads


def region_samples(region2d: list[np.ndarray], n_target: int, seed: int = 0):
    """Jittered-grid samples inside the flat region (even-odd over all loops): (uv, cell area)."""
    allpts = np.vstack(region2d)
    lo, hi = allpts.min(axis=0), allpts.max(axis=0)
    area = abs(clip.total_area(region2d))
    h = np.sqrt(area / n_target)
    ys = np.arange(lo[1] + 0.5 * h, hi[1], h)
    a = np.vstack([p for p in region2d])
    b = np.vstack([np.roll(p, -1, axis=0) for p in region2d])
    y0, y1 = a[:, 1][None, :], b[:, 1][None, :]
    yy = ys[:, None]
    crosses = (y0 <= yy) != (y1 <= yy)
    t = (yy - y0) / np.where(y1 == y0, 1.0, y1 - y0)
    x = np.where(crosses, a[:, 0][None, :] + t * (b[:, 0] - a[:, 0])[None, :], np.inf)
    x.sort(axis=1)
    rng = np.random.default_rng(seed)
    out = []
    for row, y in enumerate(ys):
        xs = x[row][np.isfinite(x[row])]
        for x0, x1 in zip(xs[0::2], xs[1::2]):
            n = int(np.floor((x1 - x0) / h + rng.random()))
            if n:
                cx = x0 + (np.arange(n) + rng.random(n)) * (x1 - x0) / n
                out.append(np.stack([cx, np.full(n, y)], 1))
    uv = np.vstack(out) if out else np.zeros((0, 2))
    return uv, area / max(len(uv), 1)


def planar_samples(surface, region2d, basis, d, height, n_samples: int, band: float):
    """Area-weighted surface samples inside the flat region, and in a band just outside it."""
    flat_area = abs(clip.total_area(region2d))
    ring = clip.boolean(clip.offset(region2d, band), region2d, pyclipper.CT_DIFFERENCE)
    ring_area = abs(clip.total_area(ring))
    out = []
    for loops, n in ((region2d, n_samples), (ring, max(1000, int(n_samples * ring_area / flat_area)))):
        uv, cell = region_samples(loops, n)
        hit, pts, face, _ = surface.cast(uv @ basis + height * d, -d)
        weight = cell / np.clip(np.abs(surface.face_normals[face[hit]] @ d), 1e-3, None)
        out += [pts[hit], weight]
    return out


def region_samples_3d(region, n_samples: int, band: float, seed: int = 0, distances: bool = False):
    """Area-weighted random samples of the region's submesh: inside (distance > 0) and the band
    within `band` outside the boundary. Intrinsic: no projection involved. With `distances`, the
    inside samples' distance from the boundary too (a fifth array)."""
    tri = region.vertices[region.triangles]
    area = vec3.norm(vec3.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])) / 2
    total = area.sum()
    n = int(n_samples * total / max(region.area, 1e-9))
    rng = np.random.default_rng(seed)
    face = rng.choice(len(area), size=n, p=area / total)
    r = rng.random((n, 2))
    flip = r.sum(axis=1) > 1
    r[flip] = 1 - r[flip]
    bary = np.column_stack([1 - r.sum(axis=1), r])
    pts = np.einsum("ij,ijk->ik", bary, tri[face])
    dist = np.einsum("ij,ij->i", bary, region.distance[region.triangles[face]])
    each = total / n
    inside = dist > 0
    outside = (dist <= 0) & (dist > -band)
    out = (pts[inside], np.full(inside.sum(), each), pts[outside], np.full(outside.sum(), each))
    return (*out, dist[inside]) if distances else out


def lattice_samples(region, spacing: float):
    """Samples of the region's inside (distance > 0) about `spacing` apart, each face cut into
    m x m similar triangles (m from its area) and sampled at their centroids: (points, area each).
    Unlike random samples, which faces the samples fall on and where does not depend on the
    order the faces are listed in, nor on any face but the one sampled, so a mesh moved by float
    noise or listed otherwise is sampled the same where it is the same."""
    tri = region.vertices[region.triangles]
    area = vec3.norm(vec3.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])) / 2
    m = np.maximum(1, np.rint(np.sqrt(area) / spacing)).astype(np.int64)
    pts, each, dist = [], [], []
    for k in np.unique(m):
        faces = np.flatnonzero(m == k)
        bary = _subtriangle_centroids(int(k))
        pts.append(np.einsum("sc,fcj->fsj", bary, tri[faces]).reshape(-1, 3))
        dist.append((region.distance[region.triangles[faces]] @ bary.T).ravel())
        each.append(np.repeat(area[faces] / (k * k), len(bary)))
    pts, each, dist = np.vstack(pts), np.concatenate(each), np.concatenate(dist)
    inside = dist > 0
    return pts[inside], each[inside]


def _subtriangle_centroids(m: int) -> np.ndarray:
    """Barycentric centroids (m², 3) of the m² triangles an m-fold subdivision makes."""
    ij = np.array([(a, b) for a in range(m) for b in range(m - a)], dtype=np.float64).reshape(-1, 2)
    up = (ij + 1.0 / 3.0) / m
    dn = np.array([(a, b) for a in range(m - 1) for b in range(m - 1 - a)], dtype=np.float64).reshape(-1, 2)
    down = (dn + 2.0 / 3.0) / m
    uv = np.vstack([up, down])
    return np.c_[1.0 - uv.sum(axis=1), uv]


def measure(inside, w_in, outside, w_out, beads: SegmentSet, region_area: float | None = None) -> dict:
    """Coverage, double coverage and spill from weighted samples and the beads' footprints."""
    def covering(pts):
        """How many distinct beads cover each point: 0, 1 or 2 (two or more). A path folding
        back over itself (a ring's two sides, a zig-zag over its connector) counts twice;
        neighbouring segments of one path around a corner do not."""
        dist, width, _, idx = beads.candidates(pts, k=8)
        hit = dist <= 0.5 * width + 1e-9
        k = hit.shape[1]
        i, j = np.triu_indices(k, 1)
        # only pairs of segments that both cover the point are told apart (a tenth of the pairs)
        q, pair = np.nonzero(hit[:, i] & hit[:, j])
        i, j = i[pair], j[pair]
        reach = FOLD * np.maximum(width[q, i], width[q, j])
        distinct = np.zeros(len(pts), dtype=bool)
        distinct[q[beads.apart_along(idx[q, i], idx[q, j]) > reach]] = True
        return hit.any(axis=1).astype(np.int64) + distinct

    c_in = covering(inside)
    total = w_in.sum()
    out = {"coverage": float(w_in[c_in >= 1].sum() / total),
           "double_coverage": float(w_in[c_in >= 2].sum() / total),
           "coverage_samples": int(len(inside)),
           "region_area_mm2": float(region_area if region_area is not None else total)}
    if len(outside):
        c_out = covering(outside)
        out["spill"] = float(w_out[c_out >= 1].sum() / out["region_area_mm2"])
    return out


def stats(values: np.ndarray, nominal: float | None = None) -> dict:
    if len(values) == 0:
        return {}
    q = np.percentile(values, [5, 50, 95])
    out = {"min": float(values.min()), "p5": float(q[0]), "median": float(q[1]),
           "p95": float(q[2]), "max": float(values.max()), "mean": float(values.mean())}
    if nominal:
        out["median_over_w"] = float(q[1] / nominal)
        out["max_over_w"] = float(values.max() / nominal)
    return out
