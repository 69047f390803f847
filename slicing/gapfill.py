"""Gap fill found from coverage itself: where the beads, as widened and shifted, still leave a
strand of the region bare, a `gapfill` bead is laid along it.

Looking sideways from every bead point (``facing``) finds the gap between two beads side by
side, but not the spindle ahead of a ring's tip, where a region narrows and the ring count steps
down (a wedge, a teardrop, the ends of a slot): nothing faces it. So the region is sampled, the
bare samples are grouped into connected strands, and each strand long and thick enough to hold
a bead gets one along its middle: its principal direction, in slabs, each slab's centroid.

The samples are a lattice on each face (quality.lattice_samples), not random draws over the
faces in their listed order, so a mesh listed in another order or moved by float noise is
sampled the same; and where a bead goes along a strand is decided by distances (to the beads,
to the boundary), which move as little as the beads do, not by counts of samples.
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
MIN_THICK = 0.5    # of the smallest width: thinner strands (or ends of one) are hairlines, not gaps
EXTEND = 0.5       # of the smallest width: a centreline cut short by a bead runs on into it this far
# ... and one of a notch closed by beads at both ends this far (_reach_beads): a zig-zag's
# notches (line end, next line, perimeter) less far than the spindles between contour rings' tips
NOTCH_EXTEND = {"zigzag": 0.25, "contour": 0.5}
NEAR = 2.0         # of the sample spacing: a centreline point must lie this close to its strand


def bare_strands(region, points: list[np.ndarray], widths: list[np.ndarray], w: float, lo: float,
                 slab: float, pattern: str = "contour") -> list[np.ndarray]:
    """Centrelines (N, 3) of the strands of the region no bead covers."""
    h = SAMPLE * w
    inside, cell = quality.lattice_samples(region, h)
    if not len(inside):
        return []
    beads = SegmentSet(points, widths)
    is_bare = _bare(beads, inside)
    bare, bare_area = inside[is_bare], cell[is_bare]
    if len(bare) < 3:
        return []
    pairs = cKDTree(bare).query_pairs(1.6 * h, output_type="ndarray")
    graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(bare), len(bare)))
    _, label = connected_components(graph, directed=False)
    edge = SegmentSet([np.vstack([b, b[:1]]) for b in region.samples])
    out = []
    for k in np.flatnonzero(np.bincount(label) >= 3):
        pts = bare[label == k]
        thick_on_average = float(bare_area[label == k].sum()) >= MIN_THICK * lo * _length(pts)
        for line in _centreline(pts, w, slab, h):
            # the region's width along it, twice the way to the boundary: continuous in the mesh,
            # as counts of samples are not; and the strand's, to the nearer of the beads and it
            across = 2.0 * edge.nearest(line)[0]
            dist, width, _, _ = beads.candidates(line, k=8)
            thick = np.minimum(across, 2.0 * (dist - 0.5 * width).min(axis=1))
            # a bead where the strand is thick enough to take one: not towards a wedge's tip, where
            # it would spill past the edge more than it covers, nor into a hairline between beads,
            # where it only doubles them; a notch that is thick on average but nowhere as thick
            # across its middle (a triangle between a line's end and the perimeter) is filled where
            # the region is (and run on into the beads that close it less far: _reach_beads)
            runs = [r for r in _runs(thick >= MIN_THICK * lo) if len(r) >= 2]
            notch = not runs and thick_on_average
            if notch:
                runs = [r for r in _runs(across >= MIN_THICK * lo) if len(r) >= 2]
            out += [_reach_beads(line[r], beads, edge, lo, notch and NOTCH_EXTEND[pattern])
                    for r in runs]
    return out


def _bare(beads: SegmentSet, pts: np.ndarray, k: int = 4) -> np.ndarray:
    """Samples none of the segments with the k nearest midpoints covers (the nearest few decide
    it; half the time of 8). A sample the nearest one covers is covered, whatever the rest: only
    the others (a few hundred of the example's 111k) look at all k, the same answer at half the
    time of looking at k for every sample."""
    dist, width, _, _ = beads.candidates(pts, k=1)
    bare = ~(dist[:, 0] <= 0.5 * width[:, 0] + 1e-9)
    rest = np.flatnonzero(bare)
    if len(rest) and k > 1:
        dist, width, _, _ = beads.candidates(pts[rest], k=k)
        bare[rest] = ~(dist <= 0.5 * width + 1e-9).any(axis=1)
    return bare


def _length(pts: np.ndarray) -> float:
    """A strand's length: its extent along its principal direction."""
    centre = pts.mean(axis=0)
    return float(np.ptp((pts - centre) @ _axis(pts - centre)))


def _axis(centred: np.ndarray) -> np.ndarray:
    """The principal direction, pointed one way whatever the SVD's sign."""
    axis = np.linalg.svd(centred, full_matrices=False)[2][0]
    return axis if axis[np.argmax(np.abs(axis))] > 0 else -axis


def _runs(mask: np.ndarray) -> list[np.ndarray]:
    """Index runs where mask holds."""
    runs = np.split(np.arange(len(mask)), np.flatnonzero(np.diff(mask.astype(np.int8)) != 0) + 1)
    return [r for r in runs if len(r) and mask[r[0]]]


def _reach_beads(line: np.ndarray, beads: SegmentSet, edge: SegmentSet, lo: float,
                 notch: float = 0.0) -> np.ndarray:
    """The centreline carried on by EXTEND·lo at either end that a bead (not the boundary) cut
    short: a gap bead ending just short of a ring's tip leaves a notch either side between the two
    round ends; run into the ring's end, its sides meet the ring's. A `notch` (thick on average,
    nowhere across its middle: a triangle between a zig-zag line's end, the next line and the
    perimeter, one along a crease, the spindle between two ring tips) that beads close at both
    ends is run on by `notch`·lo only (NOTCH_EXTEND, by pattern): a zig-zag's corners already
    meet them, and the rest of the way it doubles them (the sliver wall's two such beads at the
    shoulders of its ellipse, 0.8 mm long, 0.61 % of the region doubled: 0.25 lo); not at all,
    the spindles between ring tips go bare (a wedge's, a bowl's layer whose fold is trimmed:
    99.45 % covered at 0.15 lo), and where contour rings of a split projection meet along a
    border less than 0.5 lo doubles there (the lopsided cap: 1.86 % at 0.25 against 1.32 % away
    from the borders, the bar +0.5 %), so contour keeps 0.5 lo."""
    ends = line[[0, -1]]
    dist, width, _, _ = beads.candidates(ends, k=8)
    by_bead = (dist - 0.5 * width).min(axis=1) < edge.nearest(ends)[0]
    by = (notch if notch and by_bead.all() else EXTEND) * lo
    step = ends - line[[1, -2]]
    step *= (by / np.linalg.norm(step, axis=1).clip(1e-12))[:, None]
    head, tail = [ends[0] + step[0]] if by_bead[0] else [], [ends[1] + step[1]] if by_bead[1] else []
    return np.vstack([*head, line, *tail]) if head or tail else line


def _centreline(pts: np.ndarray, w: float, slab: float, h: float):
    centre = pts.mean(axis=0)
    u = (pts - centre) @ _axis(pts - centre)
    if float(u.max() - u.min()) < MIN_LENGTH * w:
        return []
    bins = np.floor((u - u.min()) / slab).astype(np.int64)
    count = np.bincount(bins)
    sums = np.stack([np.bincount(bins, weights=pts[:, c]) for c in range(3)], axis=1)
    used = count > 0
    line = sums[used] / count[used, None]
    # a slab's centroid off its strand (a strand curving round) is no place for a bead
    near = cKDTree(pts).query(line)[0] <= NEAR * h
    return [line[r] for r in _runs(near) if len(r) >= 2]
