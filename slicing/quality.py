"""The layer's quality report: bead spacing, coverage of the region, widths.

Coverage is estimated on the surface: the flat region is sampled on a jittered grid, each sample
is cast onto the surface and weighted by the surface area it stands for (1 / |n·d|), and a sample
counts as covered when it lies within half the local width of some bead's centreline.
"""
from __future__ import annotations

import numpy as np

from .polyline import SegmentSet


def region_samples(region2d: list[np.ndarray], n_target: int, seed: int = 0):
    """Jittered-grid samples inside the flat region (even-odd over all loops): (uv, cell area)."""
    allpts = np.vstack(region2d)
    lo, hi = allpts.min(axis=0), allpts.max(axis=0)
    area = abs(sum(_signed_area(p) for p in region2d))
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


def _signed_area(p):
    return 0.5 * float(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(np.roll(p[:, 0], -1), p[:, 1]))


def coverage(surface, region2d, basis, d, height, beads: SegmentSet, n_samples: int):
    """Area-weighted share of the surface region covered by beads, and covered more than once."""
    uv, _ = region_samples(region2d, n_samples)
    hit, pts, face, _ = surface.cast(uv @ basis + height * d, -d)
    pts, face = pts[hit], face[hit]
    weight = 1.0 / np.clip(np.abs(surface.face_normals[face] @ d), 1e-3, None)
    dist, width, label, _ = beads.candidates(pts, k=8)
    inside = dist <= 0.5 * width + 1e-9
    covered = inside.any(axis=1)
    lab = np.where(inside, label, -1)
    lab.sort(axis=1)
    distinct = ((np.diff(lab, axis=1) != 0) & (lab[:, 1:] >= 0)).sum(axis=1) + (lab[:, 0] >= 0)
    total = weight.sum()
    return {
        "coverage": float(weight[covered].sum() / total),
        "double_coverage": float(weight[distinct >= 2].sum() / total),
        "samples": int(len(pts)),
        "surface_area_mm2": float(total * (abs(sum(_signed_area(p) for p in region2d)) / max(len(uv), 1))),
    }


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
