"""Zig-zag lines square to the layer below's on a curved surface.

The lines of a zig-zag are geodesic parallels of a reference curve C (the section through the
region's centre along the layer's angle). On a doubly curved surface the parallels of two
curves that cross at 90° do not cross at 90° away from the centre (on the buzzer's dome the
crossings open to 86° at 15 mm). The lines that cross C's parallels at right angles everywhere are
the geodesics normal to C: the level sets of ψ(x) = where along C the point nearest x lies. ψ is
C's arc length extended over the surface by the vector heat method (potpourri3d's
``extend_scalar``, each point taking the value of its geodesically nearest source), then carried
from the curve along the steepest descent of the very field whose level sets the layer below's
lines are, vertex by vertex through the face the descent runs across, so ψ's level sets are that
field's orthogonal trajectories. The heat estimate alone left 7 % of the buzzer's crossings
outside 90 ± 2°; made square to it face by face by least squares 0.14 / 0.26 % (layers 1/2,
2/3: the faces outnumber the vertices two to one, so the misfit spreads); carried along the
descent 0.09 / 0.19 %; carried, then squared face by face while held near the carried values,
0 / 0.07 % (3 of 8,542, worst 2.1° off). The last of those came from the field below itself and
from the width solve: fast marching's first-order error bends the parallels within a few faces
beside the pole (segments turning by up to 6° within 0.3 mm), differently on each layer's
surface, and the width solve's sideways shifts bent lines by up to 4° in their last 1.5 mm
before the perimeter. So in a crossing skin the parallels and the field below are `smoothed`,
and the crossing layers' lines hold their places in the width solve (pipeline, `_crossing`):
every crossing within 90 ± 2°, worst 0.87 / 1.23° off.
Their spacing follows the surface (closer on a dome away from C); the widths solve shares that out.
"""
from __future__ import annotations

import numpy as np
import potpourri3d as pp3d
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve
from scipy.spatial import cKDTree

from .errors import SliceInputError
from .surface_region import NEAR_EXACT

SOURCE_STEP = 0.01   # mm between samples of the reference curve
SOURCE_REACH = 0.3   # mm: vertices this near the curve take the arc length of their foot on it
# weight (1/mm²) holding ψ to its transported values while its faces are squared to the field
# below (_squared): on the buzzer's 8,542 crossings 0.1 and 0.2 leave 3 and 2 outside 90 ± 2°,
# 0.01 lets ψ drift (11 outside), 0.4 and 1 hold it too hard (8, 7); 12 without squaring
HOLD = 0.1
# 1/mm²: how near `smoothed` keeps the marched field. Worst crossing off 90° (layers 1/2, 2/3) on
# the buzzer's 0°/90°/0° skin and on a sphere cap's (radius 20, region radius 14): 0.1: 1.04/1.23,
# 1.79/1.82°; 0.3: 0.87/1.23, 1.80/1.86°; 1: 0.94/1.23, 1.86/1.95°; 3: 1.05/1.23, 2.02/2.18°
SMOOTH_HOLD = 0.3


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
    # curve, marched as that layer's were (seeded exactly near the curve); ψ carried along that
    # field's descent from the curve (the heat estimate kept where a descent leaves the mesh)
    sources = [region.sources(a_, b_, t_) for _, a_, b_, t_, _ in curves]
    below = smoothed(region, np.sign(phi) * region.distance_from(sources, near=NEAR_EXACT,
                                                                 closed=[c for *_, c in curves]))
    psi = _transport(region, below, psi, vert, a[j[vert]])
    return _squared(region, below, psi, vert)


def _densify_with_arc(pts: np.ndarray, t: np.ndarray, step: float):
    """Points every `step` along a polyline whose points have arc length t, with their t."""
    seg = np.diff(t)
    k = np.maximum(1, np.ceil(np.abs(seg) / step).astype(int))
    idx = np.repeat(np.arange(len(seg)), k)
    f = (np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k)) / np.repeat(k, k)
    fine = pts[idx] + f[:, None] * (pts[idx + 1] - pts[idx])
    return np.vstack([fine, pts[-1:]]), np.r_[t[idx] + f * seg[idx], t[-1]], None


def _transport(region, field: np.ndarray, guess: np.ndarray, fixed: np.ndarray, values: np.ndarray) -> np.ndarray:
    """ψ carried unchanged along the steepest descent of `field` from every vertex down to the
    vertices held at `values`: each vertex takes ψ where the line from it against field's
    gradient leaves its one-ring (interpolated on the opposite edge of the face it runs
    through), so ψ's level sets are field's orthogonal trajectories of the very triangulated
    field whose level sets the lines below are. Vertices whose line leaves the mesh keep
    `guess`. Solved as a fixed point, all vertices at once: the dependencies run from larger
    |field| to smaller, so it settles in as many rounds as the longest chain of faces."""
    v, f = region.vertices, region.triangles
    basis, area2 = _gradient_basis(region)
    g = sum(field[f[:, k], None] * basis[k] for k in range(3))
    # the descent direction at a vertex: its faces' gradients, area weighted, made tangent
    gv = np.zeros_like(v)
    for k in range(3):
        np.add.at(gv, f[:, k], g * area2[:, None])
    nv = region.vertex_normals
    gv -= np.einsum("ij,ij->i", gv, nv)[:, None] * nv
    d = -np.sign(field)[:, None] * gv          # towards the curve from either side
    # every (vertex, face) corner: does d point into the face's angle at that vertex?
    corner = np.repeat(np.arange(len(f)), 3)
    k = np.tile(np.arange(3), len(f))
    vi = f[corner, k]
    ai, bi = f[corner, (k + 1) % 3], f[corner, (k + 2) % 3]
    ea, eb = v[ai] - v[vi], v[bi] - v[vi]
    dd = d[vi]
    # d = α·ea + β·eb in the face's plane (least squares in 3-D: d is tangent, nearly in plane)
    aa, ab, bb = (ea * ea).sum(1), (ea * eb).sum(1), (eb * eb).sum(1)
    da, db = (dd * ea).sum(1), (dd * eb).sum(1)
    det = (aa * bb - ab * ab).clip(1e-300)
    alpha, beta = (bb * da - ab * db) / det, (aa * db - ab * da) / det
    ok = (alpha >= -1e-12) & (beta >= -1e-12) & (alpha + beta > 1e-300)
    t = np.where(ok, beta / np.where(ok, alpha + beta, 1.0), 0.0)
    # one face per vertex: the first whose angle holds d
    order = np.flatnonzero(ok)
    first = np.full(len(v), -1)
    first[vi[order[::-1]]] = order[::-1]
    held = np.zeros(len(v), dtype=bool)
    held[fixed] = True
    moving = np.flatnonzero((first >= 0) & ~held)
    c = first[moving]
    a_, b_, t_ = ai[c], bi[c], t[c]
    psi = guess.copy()
    psi[fixed] = values
    for _ in range(4 * int(np.sqrt(len(v))) + 10):
        new = (1 - t_) * psi[a_] + t_ * psi[b_]
        change = np.abs(new - psi[moving]).max(initial=0.0)
        psi[moving] = new
        if change < 1e-12:
            break
    return psi


def _gradient_basis(region):
    """Per face, the gradient of each corner's hat function (3 × (F, 3)), and twice its area."""
    p = region.vertices[region.triangles]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    area2 = np.linalg.norm(n, axis=1).clip(1e-300)
    n /= area2[:, None]
    edges = [p[:, 2] - p[:, 1], p[:, 0] - p[:, 2], p[:, 1] - p[:, 0]]
    return [np.cross(n, e) / area2[:, None] for e in edges], area2


def _squared(region, field: np.ndarray, psi0: np.ndarray, fixed: np.ndarray) -> np.ndarray:
    """ψ with its gradient square to `field`'s on every face, as near as least squares gets it:
    min Σ_faces area·(∇ψ·∇field/|∇field|)² + HOLD·Σ_vertices area·(ψ − ψ0)², ψ held at ψ0 on
    `fixed`. The transport alone takes each vertex's value from one face along a vertex-averaged
    descent, so where the marched field's level sets bend within a few faces (its first-order
    error beside the pole and on the rim) ψ's do not bend with them: 4 + 8 crossings of 8,542
    were 2.0-2.5° off there, 0 + 3 are after (worst 2.1°)."""
    f = region.triangles
    nv = len(region.vertices)
    basis, area2 = _gradient_basis(region)
    g = sum(field[f[:, k], None] * basis[k] for k in range(3))
    g /= np.linalg.norm(g, axis=1, keepdims=True).clip(1e-300)
    w = np.sqrt(area2 / 2)
    coef = np.stack([w * np.einsum("ij,ij->i", g, basis[k]) for k in range(3)], axis=1)
    m = sp.csr_matrix((coef.ravel(), (np.repeat(np.arange(len(f)), 3), f.ravel())), shape=(len(f), nv))
    area = np.bincount(f.ravel(), np.repeat(area2 / 6, 3), minlength=nv)
    held = np.zeros(nv, dtype=bool)
    held[fixed] = True
    free = np.flatnonzero(~held)
    mf = m[:, free]
    a = (mf.T @ mf + HOLD * sp.diags(area[free])).tocsc()
    b = mf.T @ (-(m[:, held] @ psi0[held])) + HOLD * area[free] * psi0[free]
    psi = psi0.copy()
    psi[free] = spsolve(a, b)
    return psi


def smoothed(region, field: np.ndarray) -> np.ndarray:
    """A marched distance field with its face-scale bends taken out: the field whose gradient
    best fits the field's unit face gradients each averaged over its corners' one-rings, held to
    it by SMOOTH_HOLD. Fast marching's first-order error bends a zig-zag's parallels within a
    few faces, differently on each layer's surface (marched on its own mesh), so a layer
    squared to its own march of the field below does not follow the bends of the lines that
    were laid (2 of 8,542 crossings beside the buzzer's pole 2.1-2.3° off, none after). Only
    crossing skins pay for it (a sparse solve: 0.05-0.07 s on the example buzzer's 6,701-vertex
    region at load 1.7, three in a 0°/90°/0° skin): a single layer's zig-zag is left as marched."""
    f = region.triangles
    nv = len(region.vertices)
    basis, area2 = _gradient_basis(region)
    g = sum(field[f[:, k], None] * basis[k] for k in range(3))
    gv = np.zeros((nv, 3))
    for k in range(3):
        np.add.at(gv, f[:, k], g * area2[:, None])
    x = sum(gv[f[:, k]] for k in range(3))
    # back into each face's plane, unit length: a distance's gradient
    n = np.cross(basis[0], basis[1])
    n /= np.linalg.norm(n, axis=1, keepdims=True).clip(1e-300)
    x -= np.einsum("ij,ij->i", x, n)[:, None] * n
    x /= np.linalg.norm(x, axis=1, keepdims=True).clip(1e-300)
    w = np.sqrt(area2 / 2)
    rows = np.repeat(np.arange(len(f)), 3)
    d = sp.vstack([sp.csr_matrix((np.stack([w * basis[k][:, c] for k in range(3)], axis=1).ravel(),
                                  (rows, f.ravel())), shape=(len(f), nv)) for c in range(3)]).tocsr()
    area = np.bincount(f.ravel(), np.repeat(area2 / 6, 3), minlength=nv)
    a = (d.T @ d + SMOOTH_HOLD * sp.diags(area)).tocsc()
    return spsolve(a, d.T @ np.concatenate([w * x[:, c] for c in range(3)]) + SMOOTH_HOLD * area * field)
