"""Ray casting: the first hit of each ray on a triangle mesh.

    first_hits(vertices, faces, origins, directions) -> (face, bary)
    first_hits_among(vertices, faces, origins, directions, ray, candidate) -> (face, bary)

Arrays in, arrays out: `face` (N,) is the first face each ray meets going forward from its
origin (-1: none), `bary` (N, 3) the barycentric coordinates of the hit on it (zeros on a miss),
in float64. The slicer (`slicing.surface.Surface.cast`) and the G-code check
(`kinematics.verify`) both cast through this one function; short rays, whose few candidate
faces the caller knows, are intersected with those alone in numpy (`first_hits_among`).

Embree 4 does the search, as bundled in libigl's wheel (`igl.embree`), which exists for Linux
x86_64 and aarch64 alike (embreex, used before, has no aarch64 wheel). Its batch call,
`line_mesh_intersection`, is made for projecting points onto a mesh rather than for first hits:
it looks both ways along each line and keeps the nearer hit, and each way is a "beam" of five
rays 10 nm apart of which the nearest hit wins, so the face it names can be a neighbour of the
one the ray meets. So it only finds the place: the ray is then intersected exactly (float64)
with that face, or failing that with the faces around its corners, and the nearest of those
it passes through is the hit. The rare ray with none there (its nearer hit was behind it, or
only a beam ray grazed the mesh) is cast again forward only, one at a time, with Embree's
single-ray call, and placed exactly the same way.
"""
from __future__ import annotations

import numpy as np

from . import vec3

_INSIDE_TOL = 1e-9  # barycentric slack: a ray through an edge or a corner hits either face
EDGE = 1e-7         # barycentric: a hit this near a face's edge is chosen among the faces round it


def first_hits(vertices: np.ndarray, faces: np.ndarray, origins: np.ndarray,
               directions: np.ndarray, edges: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """With `edges`, a ray passing within EDGE of a face's edge takes the face chosen among all
    those round it, not the one Embree named: the answer is then the same whatever the scene
    (the whole mesh or the faces near the rays), at the cost of testing those faces."""
    import igl.embree

    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    origins = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 3)
    dirs = np.ascontiguousarray(np.broadcast_to(directions, origins.shape), dtype=np.float64)
    n = len(origins)
    face = np.full(n, -1, dtype=np.int64)
    bary = np.zeros((n, 3))
    if not n or not len(faces):
        return face, bary
    # given N it casts from o + tol·N along −N and from o − tol·N along +N: N = −d looks ahead first
    near = igl.embree.line_mesh_intersection(origins, -dirs, vertices, faces)[:, 0].astype(np.int64)
    _place(vertices, faces, origins, dirs, np.flatnonzero(near >= 0), near, face, bary, edges)
    lost = np.flatnonzero((near >= 0) & (face < 0))
    if len(lost):
        found, found_bary = _forward_only(vertices, faces, origins[lost], dirs[lost])
        near[lost] = found
        _place(vertices, faces, origins, dirs, lost[found >= 0], near, face, bary, edges)
        # Embree saw a hit that the exact test puts a hair off every face near it (a graze
        # along an edge): keep Embree's answer rather than lose it
        grazed = (found >= 0) & (face[lost] < 0)
        face[lost[grazed]], bary[lost[grazed]] = found[grazed], found_bary[grazed]
    return face, bary


def first_hits_among(vertices: np.ndarray, faces: np.ndarray, origins: np.ndarray, directions: np.ndarray,
                     ray: np.ndarray, candidate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First hits like first_hits(edges=True), with no Embree: each ray is intersected exactly
    with the candidate faces given for it as (ray, candidate) pairs, and the nearest crossing
    ahead of it is the hit. A ray none of its candidates is crossed by misses."""
    origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    dirs = np.broadcast_to(np.asarray(directions, dtype=np.float64), origins.shape)
    face = np.full(len(origins), -1, dtype=np.int64)
    bary = np.zeros((len(origins), 3))
    if len(ray):
        _nearest_crossing(np.asarray(vertices, dtype=np.float64), np.asarray(faces), origins, dirs,
                          ray, candidate, face, bary)
    return face, bary


def _place(vertices, faces, origins, dirs, rays, near, face, bary, edges=False):
    """Exact hits of `rays` near the faces Embree found for them: the face itself, nearly always
    the one the ray passes through; failing that (the beam's winner was a neighbour), or with
    `edges` when the ray passes within EDGE of the face's edge, the faces around its corners.
    Which of the faces round an edge Embree names depends on its scene; the nearest crossing
    among all of them does not."""
    _nearest_crossing(vertices, faces, origins, dirs, rays, near[rays], face, bary)
    redo = face[rays] < 0
    if edges:
        redo |= bary[rays].min(axis=1) < EDGE
    rays = rays[redo]
    if len(rays):
        ray, cand = _corner_neighbours(faces, len(vertices), rays, near[rays])
        face[rays] = -1
        _nearest_crossing(vertices, faces, origins, dirs, ray, cand, face, bary)


def _nearest_crossing(vertices, faces, origins, dirs, ray, cand, face, bary):
    """Intersect each (ray, candidate face) pair exactly and write the nearest crossing ahead of
    each ray into `face` and `bary`; among equally near ones (an edge) the face it is most inside."""
    t, b = _intersect(vertices[faces[cand]], origins[ray], dirs[ray])
    ok = np.isfinite(t) & (t >= 0.0) & (vec3.row_min(b) >= -_INSIDE_TOL)
    ray, cand, t, b = ray[ok], cand[ok], t[ok], b[ok]
    if not len(ray):
        return
    order = np.lexsort((t, ray))
    lead = order[np.unique(ray[order], return_index=True)[1]]
    t_min = np.full(len(face), np.inf)
    t_min[ray[lead]] = t[lead]
    keep = t <= t_min[ray] + 1e-12 * (1.0 + t_min[ray])
    ray, cand, b = ray[keep], cand[keep], b[keep]
    order = np.lexsort((cand, -vec3.row_min(b), ray))   # the lowest face of equals: any scene's
    first = order[np.unique(ray[order], return_index=True)[1]]
    face[ray[first]], bary[ray[first]] = cand[first], b[first]


def _corner_neighbours(faces: np.ndarray, n_vertices: int, rays: np.ndarray, found: np.ndarray):
    """(ray, candidate face) pairs: every face sharing a corner with the face found for the ray."""
    corner_vertex = faces.ravel()
    by_vertex = np.argsort(corner_vertex, kind="stable") // 3  # faces, grouped by vertex
    count = np.bincount(corner_vertex, minlength=n_vertices)
    start = np.cumsum(count) - count
    v = faces[found].ravel()                       # 3 corners per ray
    per = count[v]
    ray = np.repeat(np.repeat(rays, 3), per)
    offset = np.arange(per.sum()) - np.repeat(np.cumsum(per) - per, per)
    return ray, by_vertex[np.repeat(start[v], per) + offset]


def _intersect(tri: np.ndarray, o: np.ndarray, d: np.ndarray):
    """Möller–Trumbore, pairwise: distance t along d (in units of |d|) and barycentric
    coordinates of each ray's crossing of its triangle's plane; t is NaN when parallel."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(det != 0.0, 1.0 / det, np.nan)
        s = o - tri[:, 0]
        u = np.einsum("ij,ij->i", s, p) * inv
        q = np.cross(s, e1)
        v = np.einsum("ij,ij->i", d, q) * inv
        t = np.einsum("ij,ij->i", e2, q) * inv
    return t, np.stack([1.0 - u - v, u, v], axis=1)


def _forward_only(vertices, faces, origins, dirs):
    """First hits strictly ahead, ray by ray, with Embree's single-ray call, in float32 (only
    the few rays the batch call could not place come here)."""
    import igl.embree

    caster = igl.embree.EmbreeIntersector()
    caster.init(np.asfortranarray(vertices, dtype=np.float32), np.asfortranarray(faces, dtype=np.int32))
    o32, d32 = origins.astype(np.float32), dirs.astype(np.float32)
    # each answer is (face, t, u, v), face -1 on a miss
    got = np.array([caster.intersectRay_first(o, d) for o, d in zip(o32, d32)],
                   dtype=np.float64).reshape(-1, 4)
    face = got[:, 0].astype(np.int64)
    bary = np.c_[1.0 - got[:, 2] - got[:, 3], got[:, 2:]]
    bary[face < 0] = 0.0
    face[face < 0] = -1
    return face, bary
