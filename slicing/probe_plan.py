"""Where to probe the real part: the probe plan for a job's region (issue 25).

    plan_probes(mesh, loops, max_points=60, beyond_mm=1.0) -> ProbePlan

All in the part (mesh) frame. The points lie on the nominal mesh, closer together where the
surface curves, inset from the boundary, a tenth of them `beyond_mm` outside it; each with its
outward normal (the probe comes down it) and the surface's bending there, which the fit
(``slicing.registration``) measures a touch beside the point against. Ordered as a short tour;
the same inputs give the same plan. Method: docs/calibration.md.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from .errors import RegistrationError

MIN_POINTS = 8          # touches needed: 6 for the pose, and some left to tell a warp from noise
CURVE_WEIGHT = 1.0      # probe spacing shrinks by 1 + this × the angle (rad) the normal turns
                        # over the spacing an even spread would have: more where it curves
PROBE_CLEAR_DEG = 15.0  # a point whose normal turns more than this within PROBE_CLEAR_MM ...
PROBE_CLEAR_MM = 0.75   # ... (a crease, a rim) is no place to touch
INSET = 0.3             # of the probe spacing: inside points keep this far in from the boundary
BEYOND_SHARE = 0.1      # of the probes, placed beyond the boundary


@dataclass
class ProbePlan:
    """Where to touch, in the part frame: on the nominal mesh, with its outward normals."""
    points: np.ndarray    # (n, 3)
    normals: np.ndarray   # (n, 3) unit, outward
    inside: np.ndarray    # (n,) bool: inside the boundary; False for the few beyond it
    # (n, 3, 3) or None: the surface's bending at each point, so a touch a little to one side
    # of it (the part moved) is measured against the surface there, not the tangent plane: at a
    # tangential offset u the surface lies ½ uᵀ H u above the plane along the normal
    hessians: np.ndarray | None = None

    def to_json(self) -> dict:
        out = {"points": self.points.tolist(), "normals": self.normals.tolist(),
               "inside": self.inside.tolist()}
        if self.hessians is not None:
            out["hessians"] = self.hessians.tolist()
        return out

    @classmethod
    def from_json(cls, d: dict) -> "ProbePlan":
        h = d.get("hessians")
        return cls(np.asarray(d["points"], float).reshape(-1, 3),
                   np.asarray(d["normals"], float).reshape(-1, 3),
                   np.asarray(d["inside"], bool).reshape(-1),
                   None if h is None else np.asarray(h, float).reshape(-1, 3, 3))


def plan_probes(mesh: trimesh.Trimesh, loops: list[np.ndarray], max_points: int = 60,
                beyond_mm: float = 1.0) -> ProbePlan:
    """Up to `max_points` probe points over the region inside `loops` (closer together where
    the surface curves) and a few `beyond_mm` outside it, ordered as a short tour. The same
    inputs give the same plan."""
    from . import surface_region
    from .boundary_check import check_point_count
    from .intake import keep_pieces, patch
    from .io import loop_name
    from .pipeline import snap_loops
    from .surface import Surface

    if max_points < MIN_POINTS:
        raise RegistrationError(f"max_points: at least {MIN_POINTS} probe points are needed (got {max_points})")
    loops = [np.asarray(l, dtype=np.float64) for l in loops]
    check_point_count(loops)
    part = patch(mesh, loops, 1.0)
    keep_pieces(part, loops, loop_name)
    surface = Surface(part.mesh)
    snapped = snap_loops(surface, loops, 0.5)
    region = surface_region.build(surface, snapped)
    verts, normals, dist = region.vertices, region.vertex_normals, region.distance
    clear = _clear_to_touch(verts, normals)
    n_beyond = max(0, min(int(round(BEYOND_SHARE * max_points)), max_points - MIN_POINTS)) if beyond_mm > 0 else 0
    n_in = max_points - n_beyond
    spacing = np.sqrt(region.area / n_in)   # an even spread's
    # farthest-point sampling puts a ring on the region's rim; inset, it leaves the rim to the
    # points beyond the boundary, and the field is fitted across the boundary, not up to it
    inset = INSET * spacing if n_beyond else 0.25 * PROBE_CLEAR_MM
    inside = np.flatnonzero((dist > inset) & clear)
    if len(inside) < MIN_POINTS:
        raise RegistrationError(f"boundary: the region has too little surface clear of edges to probe "
                                f"({len(inside)} places)")
    curv = _curvature(verts, normals)
    pick = _spread_points(verts[inside], 1.0 + CURVE_WEIGHT * curv[inside] * spacing, n_in)
    pts, nrm = verts[inside][pick], normals[inside][pick]
    if n_beyond:
        bp, bn = _beyond(surface, region, snapped, beyond_mm, n_beyond)
        pts, nrm = np.vstack([pts, bp]), np.vstack([nrm, bn])
    is_in = np.r_[np.ones(len(pick), bool), np.zeros(len(pts) - len(pick), bool)]
    order = _tour(pts)
    pts, nrm = pts[order], nrm[order]
    return ProbePlan(pts, nrm, is_in[order], _hessians(pts, nrm, np.asarray(surface.mesh.vertices)))


def _hessians(points, normals, verts, k: int = 24):
    """Each point's surface bending: a quadric h = ½ uᵀ H u + (tilt, offset) fitted in its
    tangent frame to its k nearest mesh vertices; H as a (3, 3) tangent tensor."""
    k = min(k, len(verts))
    _, idx = cKDTree(verts).query(points, k=k)
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(normals, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(normals, t1)
    d = verts[idx] - points[:, None, :]
    u, v, h = (np.einsum("nkj,nj->nk", d, a) for a in (t1, t2, normals))
    A = np.stack([0.5 * u * u, u * v, 0.5 * v * v, u, v, np.ones_like(u)], axis=2)
    AtA = np.einsum("nki,nkj->nij", A, A) + 1e-12 * np.eye(6)
    c = np.linalg.solve(AtA, np.einsum("nki,nk->ni", A, h)[..., None])[..., 0]
    T = np.stack([t1, t2], axis=2)                                   # (n, 3, 2)
    H2 = np.stack([np.stack([c[:, 0], c[:, 1]], 1), np.stack([c[:, 1], c[:, 2]], 1)], 1)
    return np.einsum("nia,nab,njb->nij", T, H2, T)


def _clear_to_touch(verts, normals):
    """Vertices where the surface is smooth for a probe tip's reach round them."""
    tree = cKDTree(verts)
    pairs = tree.query_pairs(PROBE_CLEAR_MM, output_type="ndarray")
    ok = np.ones(len(verts), bool)
    if len(pairs):
        bent = np.einsum("ij,ij->i", normals[pairs[:, 0]], normals[pairs[:, 1]]) < np.cos(np.radians(PROBE_CLEAR_DEG))
        ok[pairs[bent].ravel()] = False
    return ok


def _curvature(verts, normals, k: int = 12):
    """A per-vertex curvature (1/mm): how fast the normal turns across its nearest vertices."""
    k = min(k, len(verts))
    d, idx = cKDTree(verts).query(verts, k=k)
    dn = np.linalg.norm(normals[idx] - normals[:, None, :], axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(d > 1e-9, dn / np.maximum(d, 1e-9), 0.0)
    return rate[:, 1:].mean(axis=1) if k > 1 else np.zeros(len(verts))


def _spread_points(verts, scale, n):
    """Farthest-point sampling with distances stretched by `scale`, so the points lie closer
    where it is larger; starts at the vertex nearest the centroid (deterministic)."""
    n = min(n, len(verts))
    first = int(np.argmin(np.linalg.norm(verts - verts.mean(axis=0), axis=1)))
    chosen = [first]
    gap = np.linalg.norm(verts - verts[first], axis=1) * scale
    for _ in range(n - 1):   # one pass per probe point (≤ 60), each vectorised over the region
        nxt = int(np.argmax(gap))
        chosen.append(nxt)
        gap = np.minimum(gap, np.linalg.norm(verts - verts[nxt], axis=1) * scale)
    return np.array(chosen)


def _beyond(surface, region, loops, beyond_mm, n):
    """n points about `beyond_mm` outside the boundary, spread along the outer loop: the outer
    loop's samples stepped outward in the tangent plane and dropped onto the surface."""
    from . import surface_region
    samples = surface_region.sample_loops(surface, loops[:1], max(beyond_mm, 0.2))[0]
    pts, face, bary = samples
    nrm = surface.normals_at(face, bary)
    tangent = np.roll(pts, -1, axis=0) - np.roll(pts, 1, axis=0)
    out = np.cross(tangent, nrm)
    out /= np.linalg.norm(out, axis=1, keepdims=True).clip(1e-12)
    # outward is away from the region's inside: test one step each way against the distance field
    probe = pts + out * beyond_mm
    _, near = cKDTree(region.vertices).query(probe)
    flip = region.distance[near] > 0
    out[flip] *= -1
    stepped, face, bary = surface.drop_onto(pts + out * beyond_mm, nrm, lift=beyond_mm)
    sn = surface.normals_at(face, bary)
    verts = surface.mesh.vertices
    ok = _clear_to_touch(np.vstack([stepped, verts]), np.vstack([sn, surface.vertex_normals]))[:len(stepped)]
    stepped, sn = stepped[ok], sn[ok]
    if not len(stepped):
        return np.zeros((0, 3)), np.zeros((0, 3))
    pick = np.linspace(0, len(stepped), n, endpoint=False).astype(int)
    return stepped[pick], sn[pick]


def _tour(pts):
    """A nearest-neighbour tour from the first point: probe moves stay short."""
    left = np.ones(len(pts), bool)
    order = [0]
    left[0] = False
    for _ in range(len(pts) - 1):
        d = np.where(left, np.linalg.norm(pts - pts[order[-1]], axis=1), np.inf)
        order.append(int(np.argmin(d)))
        left[order[-1]] = False
    return np.array(order)
