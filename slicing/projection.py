"""The `projection` strategy (the seed thesis, ch. 4): flatten, fill in the plane, project back.

The projection direction is the mean of the surface normals along the outer boundary; the loops
are flattened onto a plane above the part, filled there, and the pattern is cast back onto the
surface along that direction in one batch of rays.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import patterns
from .errors import SliceInputError
from .polyline import densify, segment_lengths
from .region import build_region
from .surface import Surface


@dataclass
class SurfaceCurves:
    """Pattern curves lying on the surface, with the pattern's structure carried over."""
    pattern: patterns.Pattern
    points: list[np.ndarray]      # per curve (N, 3); closed curves repeat their first point
    normals: list[np.ndarray]
    direction: np.ndarray
    plane_basis: np.ndarray       # (2, 3): e1, e2 of the projection plane
    plane_height: float
    region2d: list[np.ndarray]
    nominal_width: float = 0.0    # the flat pattern's spacing


def boundary_direction(surface: Surface, outer: np.ndarray, spacing: float) -> np.ndarray:
    """Mean unit normal of the surface sampled evenly along the outer loop."""
    loop = np.vstack([outer, outer[:1]])
    samples = densify(loop, spacing)[:-1]
    _, _, face, bary = surface.snap(samples, 0.05)
    n = surface.normals_at(face, bary).mean(axis=0)
    norm = np.linalg.norm(n)
    if norm < 1e-3:
        raise SliceInputError("boundary: the surface normals along the outer loop cancel out, "
                              "so no projection direction fits this region")
    return n / norm


def plane_basis(d: np.ndarray) -> np.ndarray:
    """Orthonormal e1, e2 across d; e1 is machine X flattened onto the plane (Y if X is along d),
    so a zig-zag angle of 0 means "along X" for a top-down projection."""
    axis = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.99 else np.array([0.0, 1.0, 0.0])
    e1 = axis - d * (axis @ d)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(d, e1)])


def plan(surface: Surface, loops: list[np.ndarray], pattern_fn, max_segment: float, width: float) -> SurfaceCurves:
    d = boundary_direction(surface, loops[0], max_segment)
    basis = plane_basis(d)
    height = float((surface.mesh.vertices @ d).max()) + 1.0
    region = build_region([loop @ basis.T for loop in loops])
    pattern = pattern_fn(region)
    flat = [np.vstack([c.points, c.points[:1]]) if c.closed else c.points for c in pattern.curves]
    pts, nrm = project_curves(surface, flat, d, basis, height, max_segment)
    return SurfaceCurves(pattern, pts, nrm, d, basis, height, region, width)


def project_curves(surface, flat, d, basis, height, max_segment, passes: int = 3):
    """Cast flat polylines onto the surface, refining until no surface segment exceeds max_segment."""
    curves2d = [densify(c, max_segment) for c in flat]
    hits = [None] * len(curves2d)
    todo = list(range(len(curves2d)))
    for _ in range(passes):
        if not todo:
            break
        sizes = [len(curves2d[i]) for i in todo]
        uv = np.vstack([curves2d[i] for i in todo])
        origins = uv @ basis + height * d
        hit, p, face, bary = surface.cast(origins, -d)
        front = hit.copy()
        front[hit] = surface.face_normals[face[hit]] @ d > 0.0
        n = np.full_like(p, np.nan)
        n[front] = surface.normals_at(face[front], bary[front])
        p[~front] = np.nan
        next_todo = []
        for i, (pp, nn) in zip(todo, zip(np.split(p, np.cumsum(sizes)[:-1]), np.split(n, np.cumsum(sizes)[:-1]))):
            hits[i] = (pp, nn)
            seg = segment_lengths(pp)
            long = np.nan_to_num(seg, nan=0.0) > max_segment * (1 + 1e-9)
            if long.any():
                k = np.maximum(1, np.ceil(np.nan_to_num(seg, nan=0.0) / max_segment)).astype(int)
                curves2d[i] = _subdivide(curves2d[i], k)
                next_todo.append(i)
        todo = next_todo
    missed = sum(int((~np.isfinite(pp[:, 0])).sum()) for pp, _ in hits)
    if missed:
        raise SliceInputError(
            f"boundary: {missed} points of the fill pattern miss the surface when projected along "
            f"({d[0]:.3f}, {d[1]:.3f}, {d[2]:.3f}): the region has holes in the mesh or is not "
            "visible from one direction")
    return [h[0] for h in hits], [h[1] for h in hits]


def _subdivide(points2d: np.ndarray, pieces: np.ndarray) -> np.ndarray:
    total = int(pieces.sum())
    first = np.repeat(np.cumsum(pieces) - pieces, pieces)
    t = (np.arange(total) - first) / np.repeat(pieces, pieces)
    s = np.repeat(np.arange(len(pieces)), pieces)
    out = points2d[s] + t[:, None] * (points2d[s + 1] - points2d[s])
    return np.vstack([out, points2d[-1:]])
