"""Judge any tool-path against its region, independently of the strategy that made it.

Uses the intrinsic region (faces inside the boundary, geodesic distance) and area-weighted
samples of it, so the projection and geodesic strategies are measured the same way.
"""
from __future__ import annotations

import numpy as np

from . import quality
from .polyline import SegmentSet
from .surface import Surface
from .surface_region import SurfaceRegion, build
from .facing import facing_pairs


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
