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
PAIR_BUDGET = 500_000  # (ray, face) pairs: short rays are intersected in numpy with the faces
# near each of them (every snap, drop and join of a slice: 78-2,560 rays, 20-100 faces each), up
# to this many pairs; past it Embree's scene of the whole mesh is cheaper. Embree builds that scene
# anew for every batch (0.045 s on the 150k-face buzzer, seven times a slice, and importing libigl
# 0.1 s more). The exact crossing nearest along each ray is the hit, among equally near ones (a
# ray through an edge) the face it is most inside, then the lowest: what rays.first_hits gives
# with edges=True, whatever faces are looked at, so a hit does not turn on the scene.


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

    @cached_property
    def edge_lengths(self) -> np.ndarray:
        """Length of each edge, once however many faces share it: trimesh's edges_unique_length
        (the same lengths, row_norm's), by one sort of integer keys instead of its row hashing
        (0.06 -> 0.01 s on the buzzer's patch)."""
        f = np.asarray(self.mesh.faces, dtype=np.int64)
        a, b = f.ravel(), np.roll(f, -1, axis=1).ravel()
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        _, first = np.unique(lo * (int(f.max(initial=0)) + 1) + hi, return_index=True)
        v = np.asarray(self.mesh.vertices)
        return trimesh.util.row_norm(v[lo[first]] - v[hi[first]])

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
        reported or not), and the rays are intersected in numpy with the faces near each
        (PAIR_BUDGET); Embree casts the rest on the whole mesh.
        """
        origins = np.asarray(origins, dtype=np.float64)
        dirs = np.broadcast_to(np.asarray(direction, dtype=np.float64), origins.shape)
        pairs = self._pairs_near_rays(origins, dirs, within) if within is not None else None
        if pairs is None:
            face, bary = self._first_hits(origins, dirs)
        else:
            face, bary = rays.first_hits_among(self.mesh.vertices, self.mesh.faces, origins, dirs, *pairs)
        return self._hits(face, bary)

    def _hits(self, face: np.ndarray, bary: np.ndarray):
        hit = face >= 0
        points = np.full((len(face), 3), np.nan)
        if hit.any():
            points[hit] = self.points_at(face[hit], bary[hit])
        face[~hit] = -1
        return hit, points, face, bary

    def cast_along(self, origins: np.ndarray, direction: np.ndarray):
        """cast() of rays that all run one way from anywhere (looking down into a loop), in
        numpy: seen along the direction, the faces' centroids are binned on a grid of cells a
        triangle's reach wide, and each ray is intersected with the faces of the 3 x 3 cells
        round it (a face it crosses has its centroid within reach of it). Hits as
        cast(within=...) gives them (an edge's by rays.first_hits_among's rule); past
        PAIR_BUDGET pairs Embree casts them."""
        origins = np.asarray(origins, dtype=np.float64)
        d = np.asarray(direction, dtype=np.float64)
        _, small, reach, big = self._centroid_index
        across = np.linalg.svd(d[None, :])[2][1:].T      # two unit vectors across d
        seen = self._centroids[small] @ across
        lo = seen.min(axis=0) - reach
        cell = max(reach, 1e-9)
        rows = int((seen[:, 1].max() - lo[1]) // cell) + 3
        key = ((seen - lo) // cell).astype(np.int64) @ np.array([rows, 1])
        order = np.argsort(key, kind="stable")
        key = key[order]
        at = ((origins @ across - lo) // cell).astype(np.int64)
        near = (at[:, None, :] + np.array([(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1)])[None]) @ np.array([rows, 1])
        first, last = np.searchsorted(key, near, "left").ravel(), np.searchsorted(key, near, "right").ravel()
        count = last - first
        if count.sum() + len(big) * len(origins) > PAIR_BUDGET:
            return self.cast(origins, d)
        ray = np.repeat(np.arange(len(origins)), 9)
        offset = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
        pairs = (np.concatenate([np.repeat(ray, count), np.repeat(np.arange(len(origins)), len(big))]),
                 np.concatenate([small[order[np.repeat(first, count) + offset]], np.tile(big, len(origins))]))
        face, bary = rays.first_hits_among(self.mesh.vertices, self.mesh.faces, origins, d, *pairs)
        return self._hits(face, bary)

    def _pairs_near_rays(self, origins, dirs, within: float):
        """(ray, face) pairs: every face a ray could meet within `within` of its origin (the
        ordinary triangles whose centroids lie near the ray's segment, and the long ones whose
        bounding spheres reach it), or None when there are more than PAIR_BUDGET."""
        tree, small, reach, big = self._centroid_index
        half = 0.5 * within * np.linalg.norm(dirs, axis=1)
        mid = origins + 0.5 * within * dirs
        n_big = len(big) * len(origins)
        if n_big > PAIR_BUDGET:
            return None
        balls = tree.query_ball_point(mid, half + reach + 1e-9, return_sorted=False)
        count = np.fromiter((len(b) for b in balls), dtype=np.int64, count=len(balls))
        if count.sum() + n_big > PAIR_BUDGET:
            return None
        ray = [np.repeat(np.arange(len(origins)), count)]
        face = [small[np.fromiter(chain.from_iterable(balls), dtype=np.int64, count=int(count.sum()))]]
        if len(big):
            centres, radii = self._long_spheres
            r, b = np.nonzero(vec3.norm(mid[:, None, :] - centres[None]) - radii[None] <= half[:, None] + 1e-9)
            ray.append(r)
            face.append(big[b])
        return np.concatenate(ray), np.concatenate(face)

    @cached_property
    def _long_spheres(self):
        """Centres and radii of the long triangles' bounding spheres (about their centroids)."""
        big = self._centroid_index[3]
        centres = self.triangles[big].mean(axis=1)
        return centres, np.linalg.norm(self.triangles[big] - centres[:, None, :], axis=2).max(axis=1)

    def _first_hits(self, origins: np.ndarray, dirs: np.ndarray):
        return rays.first_hits(self.mesh.vertices, self.mesh.faces, origins, dirs)

    @cached_property
    def _centroids(self) -> np.ndarray:
        return self.triangles.mean(axis=1)

    @cached_property
    def _centroid_index(self):
        """KD-tree over the centroids of ordinary triangles; the few long ones (fans, slivers)
        are kept apart and always tested, so the tree's reach bound stays tight."""
        centres = self._centroids
        off = self.triangles - centres[:, None, :]
        reach = np.sqrt(np.einsum("fij,fij->fi", off, off).max(axis=1))
        n_big = min(4096, int((reach > 4.0 * np.median(reach)).sum()))
        order = np.argsort(reach)
        small, big = order[:len(order) - n_big], order[len(order) - n_big:]
        # built by sliding midpoints, not medians: half the build (0.05 -> 0.025 s on the
        # buzzer's 100-140k faces, twice a slice) and the same answers, as every query of it is
        # order-free (balls sorted by index or met by an order-free test, nearest sets for a bound)
        tree = cKDTree(centres[small], balanced_tree=False, compact_nodes=False)
        return tree, small, float(reach[small].max()), big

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
            centres, big_reach = self._long_spheres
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
