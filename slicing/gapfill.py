"""Gap fill found from coverage itself: where the beads, as widened and shifted, still leave a
strand of the region bare, a `gapfill` bead is laid along it.

Looking sideways from every bead point (``facing``) finds the gap between two beads side by
side, but not the spindle ahead of a ring's tip, where a region narrows and the ring count steps
down (a wedge, a teardrop, the ends of a slot): nothing faces it. So the region is sampled, the
bare samples are grouped into connected strands, and each strand long and thick enough to hold
a bead gets one along its middle: its principal direction, in slabs, each slab's centroid.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from . import quality
from .polyline import SegmentSet

SAMPLE = 0.25      # of w: sample spacing over the region
MIN_LENGTH = 0.4   # of w: shorter strands are specks a neighbour's width covers
MIN_THICK = 0.5    # of the smallest width: thinner strands are hairlines, not gaps
NEAR = 2.0         # of the sample spacing: a centreline point must lie this close to its strand


def bare_strands(region, points: list[np.ndarray], widths: list[np.ndarray], w: float, lo: float,
                 slab: float) -> list[np.ndarray]:
    """Centrelines (N, 3) of the strands of the region no bead covers."""
    h = SAMPLE * w
    n = int(region.area / (h * h))
    inside, cell, _, _ = quality.region_samples_3d(region, n, 0.0, seed=1)
    if not len(inside):
        return []
    beads = SegmentSet(points, widths)
    dist, width, _, _ = beads.candidates(inside, k=4)   # the nearest few decide it; half the time of 8
    bare = inside[~(dist <= 0.5 * width + 1e-9).any(axis=1)]
    if len(bare) < 3:
        return []
    pairs = cKDTree(bare).query_pairs(1.6 * h, output_type="ndarray")
    graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(bare), len(bare)))
    _, label = connected_components(graph, directed=False)
    area_each = float(cell[0]) if len(cell) else h * h
    out = []
    for k in np.flatnonzero(np.bincount(label) >= 3):
        out += _centreline(bare[label == k], area_each, w, lo, slab, h)
    return out


def _centreline(pts: np.ndarray, area_each: float, w: float, lo: float, slab: float, h: float):
    centre = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centre, full_matrices=False)
    u = (pts - centre) @ vt[0]
    length = float(u.max() - u.min())
    if length < MIN_LENGTH * w or len(pts) * area_each / max(length, 1e-9) < MIN_THICK * lo:
        return []
    bins = np.floor((u - u.min()) / slab).astype(np.int64)
    count = np.bincount(bins)
    sums = np.stack([np.bincount(bins, weights=pts[:, c]) for c in range(3)], axis=1)
    used = count > 0
    line = sums[used] / count[used, None]
    # a slab's centroid off its strand (a strand curving round) is no place for a bead
    near = cKDTree(pts).query(line)[0] <= NEAR * h
    runs = np.split(np.arange(len(line)), np.flatnonzero(np.diff(near.astype(np.int8)) != 0) + 1)
    return [line[r] for r in runs if near[r[0]] and len(r) >= 2]
