"""Zig-zag lines square to the layer below's on a curved surface.

The lines of a zig-zag are geodesic parallels of a reference curve C (the section through the
region's centre along the layer's angle). On a doubly curved surface the parallels of two
curves that cross at 90° do not cross at 90° away from the centre (on the buzzer's dome the
crossings open to 86° at 15 mm). The lines that cross C's parallels at right angles everywhere are
the geodesics normal to C: the level sets of ψ(x) = where along C the point nearest x lies. ψ is
C's arc length extended over the surface by the vector heat method (potpourri3d's
``extend_scalar``, each point taking the value of its geodesically nearest source). Their spacing
follows the surface (closer on a dome away from C); the widths solve shares that out.
"""
from __future__ import annotations

import numpy as np
import potpourri3d as pp3d
from scipy.spatial import cKDTree

from .errors import SliceInputError

SOURCE_STEP = 0.01   # mm between samples of the reference curve
SOURCE_REACH = 0.3   # mm: vertices this near the curve take the arc length of their foot on it


def along_normals(region, turn_deg: float, u: np.ndarray, v: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """ψ on the region's vertices for the reference curve of the layer below, which runs at
    `turn_deg` from this layer's line direction u (v = u turned 90° in the plane)."""
    th = np.radians(turn_deg)
    u_below = np.cos(th) * u + np.sin(th) * v
    v_below = -np.sin(th) * u + np.cos(th) * v
    phi = (region.vertices - centre) @ v_below
    curves = region.iso_lines(phi, 0.0)
    if not curves:
        raise SliceInputError("zig-zag: no reference curve of the layer below crosses the region")
    pts = np.vstack([c[0] for c in curves])
    # arc length along the curve(s), signed from the point nearest the centre, oriented along u_below
    arc = []
    for c in curves:
        p = c[0] if (c[0][-1] - c[0][0]) @ u_below >= 0 else c[0][::-1]
        arc.append(np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))] - 0.0)
        curves[curves.index(c)] = (p,) + c[1:]
    pts = np.vstack([c[0] for c in curves])
    t = np.concatenate(arc)
    t -= t[np.argmin(np.linalg.norm(pts - centre, axis=1))]
    # sources: every vertex within an edge of the curve, with the arc length of its foot on the
    # curve (densely sampled); the nearest vertices alone would give the values in steps
    fine, a, b = _densify_with_arc(pts, t, SOURCE_STEP)
    dist, j = cKDTree(fine).query(region.vertices, distance_upper_bound=SOURCE_REACH)
    vert = np.flatnonzero(np.isfinite(dist))
    solver = pp3d.MeshVectorHeatSolver(region.vertices, region.triangles)
    return np.asarray(solver.extend_scalar(vert.tolist(), a[j[vert]]), dtype=np.float64)


def _densify_with_arc(pts: np.ndarray, t: np.ndarray, step: float):
    """Points every `step` along a polyline whose points have arc length t, with their t."""
    seg = np.diff(t)
    k = np.maximum(1, np.ceil(np.abs(seg) / step).astype(int))
    idx = np.repeat(np.arange(len(seg)), k)
    f = (np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k)) / np.repeat(k, k)
    fine = pts[idx] + f[:, None] * (pts[idx + 1] - pts[idx])
    return np.vstack([fine, pts[-1:]]), np.r_[t[idx] + f * seg[idx], t[-1]], None
