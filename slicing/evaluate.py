"""Judge any tool-path against its region, independently of the strategy that made it.

Uses the intrinsic region (faces inside the boundary, geodesic distance) and area-weighted
samples of it, so the projection and geodesic strategies are measured the same way.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from . import quality
from .polyline import SegmentSet
from .surface import Surface
from .surface_region import SurfaceRegion, build
from .facing import facing_pairs

NEAR_EDGE = 1.0    # mm: a miss this close to the boundary is where the perimeter meets the infill
CREASE_DEG = 30.0  # a mesh edge whose faces meet at more than this is a crease


def evaluate(surface: Surface, loops, toolpath, width: float, region: SurfaceRegion | None = None,
             samples: int = 100_000, max_width_factor: float = 1.5) -> dict:
    region = region or build(surface, loops)
    paths = toolpath.paths
    beads = SegmentSet([p.points for p in paths], [p.widths for p in paths])
    inside, w_in, outside, w_out = quality.region_samples_3d(region, samples, max_width_factor * width)
    out = quality.measure(inside, w_in, outside, w_out, beads, region.area)
    all_w = np.concatenate([p.widths for p in paths])
    out["width_min_over_w"] = float(all_w.min() / width)
    out["width_max_over_w"] = float(all_w.max() / width)
    out["width_jump_over_w"] = width_jump(paths, max_width_factor * width) / width
    return out


def width_jump(paths, hi: float) -> float:
    """Largest width difference between a bead point and the neighbouring bead facing it."""
    p, qa, qb, t = facing_pairs([q.points for q in paths], [q.normals for q in paths], hi)
    W = np.concatenate([q.widths for q in paths])
    return float(np.abs(W[p] - (1 - t) * W[qa] - t * W[qb]).max(initial=0.0))


def misses(surface: Surface, loops, toolpath, region: SurfaceRegion | None = None, samples: int = 400_000,
           near: float = NEAR_EDGE, crease_deg: float = CREASE_DEG, seed: int = 0) -> dict:
    """Where the layer is bare, as one looking at the print sees it: the bare share of the region,
    how much of it lies within `near` mm of the boundary and of a crease, and the bare strands
    (bare samples a few sample spacings apart are one strand) with their widths: twice the
    farthest any of a strand's samples lies from every bead's edge and from the boundary, so a
    sliver's width across its thickest point. Denser samples than `evaluate` takes: the slivers
    where zig-zag lines meet the perimeter are hundredths of a millimetre wide."""
    region = region or build(surface, loops)
    paths = toolpath.paths
    beads = SegmentSet([p.points for p in paths], [p.widths for p in paths])
    inside, w_in, _, _, dist = quality.region_samples_3d(region, samples, 0.0, seed=seed, distances=True)
    total = float(w_in.sum())
    gap, width, _, _ = beads.candidates(inside, k=8)
    depth = (gap - 0.5 * width).min(axis=1)
    bare = depth > 1e-9                       # as quality.measure counts a sample covered
    pts, area, half = inside[bare], w_in[bare], np.minimum(depth[bare], dist[bare])
    out = {"coverage": 1.0 - float(area.sum()) / total, "region_area_mm2": total,
           "miss_mm2": float(area.sum()), "miss_near_edge_mm2": float(area[dist[bare] <= near].sum()),
           "miss_near_crease_mm2": float(area[_near_creases(surface, pts, crease_deg, near)].sum()),
           "strands": 0, "strand_width_median_mm": 0.0, "strand_width_max_mm": 0.0}
    out["miss_near_edge"] = out["miss_near_edge_mm2"] / total     # of the region
    if len(pts) >= 2:
        link = 2.5 * np.sqrt(total / len(inside))                  # a few sample spacings
        pairs = cKDTree(pts).query_pairs(link, output_type="ndarray")
        graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(pts), len(pts)))
        n, label = connected_components(graph, directed=False)
        widest = np.zeros(n)
        np.maximum.at(widest, label, 2.0 * half)
        out.update(strands=int(n), strand_width_median_mm=float(np.median(widest)),
                   strand_width_max_mm=float(widest.max()))
    elif len(pts):
        out.update(strands=1, strand_width_median_mm=float(2 * half[0]), strand_width_max_mm=float(2 * half[0]))
    return out


def _near_creases(surface: Surface, pts: np.ndarray, crease_deg: float, near: float, step: float = 0.05) -> np.ndarray:
    """Which points lie within `near` of a crease of the surface's mesh (its edges sampled
    `step` apart)."""
    mesh = surface.mesh
    sharp = mesh.face_adjacency_angles > np.radians(crease_deg)
    if not sharp.any() or not len(pts):
        return np.zeros(len(pts), dtype=bool)
    ends = mesh.vertices[mesh.face_adjacency_edges[sharp]]
    n = np.maximum(1, np.ceil(np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1) / step)).astype(np.int64)
    edge = np.repeat(np.arange(len(n)), n)
    t = (np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n) + 0.5) / np.repeat(n, n)
    on = ends[edge, 0] + t[:, None] * (ends[edge, 1] - ends[edge, 0])
    d, _ = cKDTree(on).query(pts, distance_upper_bound=near + step)
    return d <= near
