"""The part's surface: ray casting, closest points and smooth normals over one mesh.

Expensive derived data (per-corner normals, the closest-point index) is built once and cached on the
object, trimesh-style. All queries take and return arrays.
"""
from __future__ import annotations

from functools import cached_property
from itertools import chain

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from slicing import rays, vec3

CREASE_DEG = 50.0  # faces meeting at a sharper edge do not share a smooth normal
LOCAL_RAYS = 64  # batches of up to this many short rays are cast on the faces near them ...
# (a join, a gap-fill bead: each saves building the whole mesh's Embree scene, 45 ms on the
# buzzer). Such batches place a ray through an edge among all the faces round it (rays.EDGE), not
# on whichever Embree named, so the faces near the rays and the whole mesh give the same hits
# (the corpus and the buzzer slice bit for bit the same with every batch local). Larger batches
# are not sent that way: with 4,096 the changed hits moved the wedge's gap fill, chaotically
# (6 beads instead of 5, spill 0.43 -> 0.51 %; its test asks for 0.5 %).
LOCAL_SHARE = 0.25  # ... when those are at most this share of the mesh


class Surface:
    def __init__(self, mesh: trimesh.Trimesh, crease_deg: float = CREASE_DEG):
        self.mesh = mesh
        self.crease_cos = float(np.cos(np.radians(crease_deg)))

    @cached_property
    def triangles(self) -> np.ndarray:
        return np.asarray(self.mesh.triangles, dtype=np.float64)

    @cached_property
    def face_normals(self) -> np.ndarray:
        return np.asarray(self.mesh.face_normals, dtype=np.float64)

    @cached_property
    def corner_normals(self) -> np.ndarray:
        """(F, 3, 3): a smooth normal per face corner: the angle-weighted mean of the normals of
        the faces around the corner's vertex, leaving out faces that meet this one across a
        crease (so a cylinder's rim keeps a sharp edge while the dome stays smooth)."""
        mesh = self.mesh
        faces = mesh.faces
        n_corner = faces.size
        weighted = (self.face_normals[:, None, :] * mesh.face_angles[:, :, None]).reshape(-1, 3)
        corner_vertex = faces.ravel()
        vn = np.stack([np.bincount(corner_vertex, weights=weighted[:, k], minlength=len(mesh.vertices))
                       for k in range(3)], axis=1)
        acc = vn[corner_vertex]
        # a crease of angle θ tilts the mean normal θ/2 away from the faces on either side, so a
        # corner whose face leans more than half the crease angle from it marks a crease vertex
        unit = acc / vec3.norm(acc).clip(1e-300)[:, None]
        lean = np.einsum("ij,ij->i", np.repeat(self.face_normals, 3, axis=0), unit)
        half_cos = np.cos(0.5 * np.arccos(self.crease_cos))
        sharp_corner = lean < half_cos
        if sharp_corner.any():
            sharp_vertex = np.zeros(len(mesh.vertices), dtype=bool)
            sharp_vertex[corner_vertex[sharp_corner]] = True
            acc[sharp_vertex[corner_vertex]] = self._crease_corner_sums(sharp_vertex, weighted)
        acc /= vec3.norm(acc).clip(1e-300)[:, None]
        return acc.reshape(-1, 3, 3)

    def _crease_corner_sums(self, sharp_vertex: np.ndarray, weighted: np.ndarray) -> np.ndarray:
        """Normal sums for the corners at crease vertices, over same-side faces only."""
        faces = self.mesh.faces
        corner_vertex = faces.ravel()
        corners = np.flatnonzero(sharp_vertex[corner_vertex])
        cv = corner_vertex[corners]
        order = np.argsort(cv, kind="stable")
        sorted_v = cv[order]
        uniq, starts, counts = np.unique(sorted_v, return_index=True, return_counts=True)
        group = np.searchsorted(uniq, cv)
        deg = counts[group]
        pair_self = np.repeat(np.arange(len(corners)), deg)
        offs = np.arange(len(pair_self)) - np.repeat(np.cumsum(deg) - deg, deg)
        pair_other = order[starts[group[pair_self]] + offs]
        fn = self.face_normals
        f_self, f_other = corners[pair_self] // 3, corners[pair_other] // 3
        keep = np.einsum("ij,ij->i", fn[f_self], fn[f_other]) >= self.crease_cos
        src = weighted[corners[pair_other[keep]]]
        dst = pair_self[keep]
        return np.stack([np.bincount(dst, weights=src[:, k], minlength=len(corners)) for k in range(3)], axis=1)

    def normals_at(self, faces: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """Interpolated unit normals at points given by face index and barycentric coordinates."""
        n = np.einsum("ij,ijk->ik", bary, self.corner_normals[faces])
        return n / vec3.norm(n).clip(1e-300)[:, None]

    def points_at(self, faces: np.ndarray, bary: np.ndarray) -> np.ndarray:
        return np.einsum("ij,ijk->ik", bary, self.triangles[faces])

    def cast(self, origins: np.ndarray, direction: np.ndarray, within: float | None = None):
        """First hits of rays from `origins` along one or many directions.

        Returns (hit mask, points, face index, barycentric); rows without a hit hold NaN / -1.
        Hit points are rebuilt from barycentric coordinates in float64, so embree's float32
        precision affects only which point is hit, not where it is reported. With `within`,
        only hits up to `within` direction-lengths from the origin count (farther ones may be
        reported or not).
        """
        origins = np.asarray(origins, dtype=np.float64)
        dirs = np.broadcast_to(np.asarray(direction, dtype=np.float64), origins.shape)
        n = len(origins)
        # Embree builds its scene anew for every batch: for a few short rays (a snap of the
        # boundary, a join between rings, a gap-fill bead) the faces they can reach are a scene
        # a fraction of the size; such batches place rays through an edge by rays.EDGE's rule,
        # so that scene and the whole mesh give the same hits
        small = within is not None and n <= LOCAL_RAYS
        near = self._faces_near_rays(origins, dirs, within) if small else None
        if near is None:
            face, bary = self._first_hits(origins, dirs, small)
        elif not len(near):  # no face within reach of any ray: nothing to hit
            face, bary = np.full(n, -1), np.full((n, 3), np.nan)
        else:
            face, bary = rays.first_hits(self.mesh.vertices, self.mesh.faces[near], origins, dirs, edges=True)
            face = np.where(face >= 0, near[np.maximum(face, 0)], -1) if len(near) else face
        hit = face >= 0
        points = np.full((n, 3), np.nan)
        if hit.any():
            points[hit] = self.points_at(face[hit], bary[hit])
        face[~hit] = -1
        return hit, points, face, bary

    def _faces_near_rays(self, origins, dirs, within: float) -> np.ndarray | None:
        """Every face a ray could meet within `within` of its origin (the ordinary triangles
        whose centroids lie near the ray's segment, and all the long ones), or None when that
        is no small part of the mesh."""
        tree, small, reach, big = self._centroid_index
        length = within * np.linalg.norm(dirs, axis=1)
        mid = origins + 0.5 * within * dirs
        balls = tree.query_ball_point(mid, 0.5 * length + reach + 1e-9, return_sorted=False)
        near = np.unique(np.concatenate([small[np.fromiter(chain.from_iterable(balls), dtype=np.int64)], big]))
        return near if len(near) <= LOCAL_SHARE * len(self.mesh.faces) else None

    def _first_hits(self, origins: np.ndarray, dirs: np.ndarray, edges: bool = False):
        return rays.first_hits(self.mesh.vertices, self.mesh.faces, origins, dirs, edges)

    @cached_property
    def _centroid_index(self):
        """KD-tree over the centroids of ordinary triangles; the few long ones (fans, slivers)
        are kept apart and always tested, so the tree's reach bound stays tight."""
        centres = self.triangles.mean(axis=1)
        off = self.triangles - centres[:, None, :]
        reach = np.sqrt(np.einsum("fij,fij->fi", off, off).max(axis=1))
        n_big = min(4096, int((reach > 4.0 * np.median(reach)).sum()))
        order = np.argsort(reach)
        small, big = order[:len(order) - n_big], order[len(order) - n_big:]
        return cKDTree(centres[small]), small, float(reach[small].max()), big

    def closest(self, points: np.ndarray, k: int = 8):
        """Closest surface points: (points, distance, face index, barycentric).

        Exact: the k ordinary triangles with the nearest centroids give an upper bound b; every
        ordinary triangle whose centroid lies within b + reach, and every long triangle whose
        bounding sphere comes nearer than b, is then tested.
        """
        points = np.asarray(points, dtype=np.float64)
        tree, small, reach, big = self._centroid_index
        k = min(k, len(small))
        _, idx = tree.query(points, k=k)
        idx = small[idx.reshape(len(points), k)]
        _, bound, _ = self._best_of(points, np.repeat(np.arange(len(points)), k), idx.ravel())
        balls = tree.query_ball_point(points, bound + reach + 1e-9)
        qi = [np.repeat(np.arange(len(points)), [len(b) for b in balls])]
        fi = [small[np.concatenate([np.asarray(b, dtype=np.int64) for b in balls])]]
        if len(big):
            centres = self.triangles[big].mean(axis=1)
            big_reach = np.linalg.norm(self.triangles[big] - centres[:, None, :], axis=2).max(axis=1)
            lower = np.linalg.norm(points[:, None, :] - centres[None], axis=2) - big_reach[None]
            q, b = np.nonzero(lower <= bound[:, None] + 1e-9)
            qi.append(q)
            fi.append(big[b])
        closest, best, face = self._best_of(points, np.concatenate(qi), np.concatenate(fi))
        bary = trimesh.triangles.points_to_barycentric(self.triangles[face], closest)
        return closest, best, face, bary

    @cached_property
    def vertex_normals(self) -> np.ndarray:
        corner = self.corner_normals.reshape(-1, 3)
        faces = self.mesh.faces.ravel()
        vn = np.stack([np.bincount(faces, weights=corner[:, k], minlength=len(self.mesh.vertices))
                       for k in range(3)], axis=1)
        return vn / vec3.norm(vn).clip(1e-300)[:, None]

    @cached_property
    def _vertex_tree(self):
        return cKDTree(np.asarray(self.mesh.vertices))

    def snap(self, points: np.ndarray, reach: float):
        """Points near the surface moved onto it along the local normal (the nearest vertex's),
        by casting from `reach` above: for a smooth surface this is the closest point to first
        order, at the cost of one ray each. Returns (points, distance moved, face, barycentric);
        a point whose ray finds nothing within `reach` gets the exact closest point instead."""
        points = np.asarray(points, dtype=np.float64)
        _, v = self._vertex_tree.query(points)
        normals = self.vertex_normals[v]
        hit, pts, face, bary = self.cast(points + reach * normals, -normals, within=2 * reach)
        dist = np.linalg.norm(pts - points, axis=1)
        good = hit & (dist <= reach)
        if not good.all():
            c, d, f, b = self.closest(points[~good])
            pts[~good], dist[~good], face[~good], bary[~good] = c, d, f, b
        return pts, dist, face, bary

    def drop_onto(self, points: np.ndarray, normals: np.ndarray, lift: float = 0.1):
        """Points just off the surface moved onto it along their (approximate) normals, by casting
        from `lift` above; the few rays that miss fall back to the exact closest point.
        Returns (points, face index, barycentric)."""
        normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
        hit, pts, face, bary = self.cast(points + lift * normals, -normals, within=3 * lift)
        near = hit & (np.linalg.norm(pts - points, axis=1) <= 2 * lift)
        if not near.all():
            c, _, f, b = self.closest(points[~near])
            pts[~near], face[~near], bary[~near] = c, f, b
        return pts, face, bary

    def _best_of(self, points, query_index, faces):
        """Per query point, the nearest of the candidate (query_index, face) pairs; queries with
        no candidate get distance inf."""
        cand = trimesh.triangles.closest_point(self.triangles[faces], points[query_index])
        dist = np.linalg.norm(cand - points[query_index], axis=1)
        order = np.lexsort((dist, query_index))
        first = order[np.unique(query_index[order], return_index=True)[1]]
        closest = np.full((len(points), 3), np.nan)
        best = np.full(len(points), np.inf)
        face = np.zeros(len(points), dtype=np.int64)
        q = query_index[first]
        closest[q], best[q], face[q] = cand[first], dist[first], faces[first]
        return closest, best, face
