"""Zig-zag lines square to the layer below's on a curved surface.

The lines of a zig-zag are geodesic parallels of a reference curve C (the section through the
region's centre along the layer's angle). On a doubly curved surface the parallels of two
curves that cross at 90° do not cross at 90° away from the centre (on the buzzer's dome the
crossings open to 86° at 15 mm). The lines that cross C's parallels at right angles everywhere are
the geodesics normal to C: the level sets of ψ(x) = where along C the point nearest x lies. ψ is
C's arc length extended over the surface by the vector heat method (potpourri3d's
``extend_scalar``, each point taking the value of its geodesically nearest source), then made
square, face by face, to the very field whose level sets the layer below's lines are (sparse least
squares: the heat estimate alone left 7 % of the buzzer's crossings outside 90 ± 2°, this 0.3 %).
Their spacing follows the surface (closer on a dome away from C); the widths solve shares that out.
"""
from __future__ import annotations

import numpy as np
import potpourri3d as pp3d
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial import cKDTree

from .errors import SliceInputError

SOURCE_STEP = 0.01   # mm between samples of the reference curve
SOURCE_REACH = 0.3   # mm: vertices this near the curve take the arc length of their foot on it
PIN = 10.0           # weight holding ψ to the arc length near the curve
SMOOTH = 0.01        # weight of the smoothing, per edge (keeps the least squares well posed)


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
    psi = np.asarray(solver.extend_scalar(vert.tolist(), a[j[vert]]), dtype=np.float64)
    # the lines of the layer below are level sets of the signed distance from its reference
    # curve; ψ made square to that field face by face (least squares, from the heat estimate)
    sources = [region.sources(a_, b_, t_) for _, a_, b_, t_, _ in curves]
    below = np.sign(phi) * region.distance_from(sources)
    return _square_to(region, below, psi, vert, a[j[vert]])


def _square_to(region, field: np.ndarray, guess: np.ndarray, fixed: np.ndarray, values: np.ndarray) -> np.ndarray:
    """ψ with ∇ψ·∇field = 0 on every face (weighted by its area), ψ = values at `fixed`, a little
    smoothing, solved as sparse least squares around `guess`."""
    v, f = region.vertices, region.triangles
    p = v[f]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    area2 = np.linalg.norm(n, axis=1).clip(1e-300)
    n /= area2[:, None]
    edges = [p[:, 2] - p[:, 1], p[:, 0] - p[:, 2], p[:, 1] - p[:, 0]]
    basis = np.stack([np.cross(n, e) / area2[:, None] for e in edges], axis=1)   # (F, 3 corners, 3)
    g = np.einsum("fi,fij->fj", field[f], basis)
    g /= np.linalg.norm(g, axis=1, keepdims=True).clip(1e-300)
    coef = np.einsum("fij,fj->fi", basis, g) * np.sqrt(0.5 * area2)[:, None]
    rows = [sp.csr_matrix((coef.ravel(), (np.repeat(np.arange(len(f)), 3), f.ravel())), shape=(len(f), len(v)))]
    rows.append(sp.csr_matrix((np.full(len(fixed), PIN), (np.arange(len(fixed)), fixed)), shape=(len(fixed), len(v))))
    e = np.unique(np.sort(np.vstack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)
    k = np.arange(len(e))
    rows.append(sp.csr_matrix((np.r_[np.full(len(e), SMOOTH), np.full(len(e), -SMOOTH)], (np.r_[k, k], np.r_[e[:, 0], e[:, 1]])),
                              shape=(len(e), len(v))))
    A = sp.vstack(rows).tocsr()
    rhs = np.r_[np.zeros(len(f)), PIN * values, np.zeros(len(e))]
    # solved for the correction to the heat estimate: the normal equations, factorised once
    r = rhs - A @ guess
    return guess + spla.spsolve((A.T @ A).tocsc(), A.T @ r)


def _densify_with_arc(pts: np.ndarray, t: np.ndarray, step: float):
    """Points every `step` along a polyline whose points have arc length t, with their t."""
    seg = np.diff(t)
    k = np.maximum(1, np.ceil(np.abs(seg) / step).astype(int))
    idx = np.repeat(np.arange(len(seg)), k)
    f = (np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k)) / np.repeat(k, k)
    fine = pts[idx] + f[:, None] * (pts[idx + 1] - pts[idx])
    return np.vstack([fine, pts[-1:]]), np.r_[t[idx] + f * seg[idx], t[-1]], None
