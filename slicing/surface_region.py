"""The region on the surface itself: which faces lie inside the boundary, and the geodesic
(signed) distance from the boundary to every vertex there.

The boundary loops are sampled densely on the surface; the faces they cross, dilated by one ring
of faces, form a band that splits the mesh. The side of the outer loop that holds the holes (or,
with no holes, the smaller side) is the region. Distances come from fast marching
(potpourri3d) started on the boundary samples themselves, so the field starts exactly on the
boundary rather than at the nearest vertices. Inside is positive.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import potpourri3d as pp3d
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from . import marching, vec3
from .errors import SliceInputError
from .intake import face_adjacency, split_fans
from .io import loop_name
from .polyline import SegmentSet, densify
from .surface import Surface


NEAR_EXACT = 1.5  # mm from the boundary where the straight-line distance seeds fast marching


@dataclass
class SurfaceRegion:
    surface: Surface
    faces: np.ndarray           # region faces of the full mesh (inside + boundary band)
    vertices: np.ndarray        # (V, 3) submesh vertices
    triangles: np.ndarray       # (F, 3) submesh faces, indexing `vertices`
    vertex_normals: np.ndarray  # (V, 3) smooth unit normals
    distance: np.ndarray        # (V,) signed geodesic distance to the boundary, inside > 0
    samples: list[np.ndarray]   # dense boundary samples per loop (on the surface)
    area: float                 # area of the inside (distance > 0), mm²

    @cached_property
    def fmm(self):
        return pp3d.MeshFastMarchingDistanceSolver(self.vertices, self.triangles)

    def to_submesh(self, face: np.ndarray, bary: np.ndarray):
        """Full-mesh (face, barycentric) to submesh ones; points off the region are dropped."""
        pos = np.searchsorted(self.faces, face).clip(0, len(self.faces) - 1)
        ok = self.faces[pos] == face
        return pos[ok], bary[ok], ok

    def distance_from(self, curves: list[tuple[np.ndarray, np.ndarray]], near: float = 0.0,
                      closed: list[bool] | None = None) -> np.ndarray:
        """Unsigned geodesic distance on the submesh from curves given as full-mesh
        (face, barycentric) samples.

        With `near` > 0, vertices within that distance of the curves are seeded with their exact
        (straight-line) distance to the curves' polylines, and fast marching carries on from
        there: first-order marching error then starts `near` away instead of at the curve, where
        converging fronts (a concave boundary, a hole's rim) are most sensitive to it. `closed`
        says per curve whether it is a loop (the default) or an open curve."""
        sub_curves, polylines, loops = [], [], []
        for k, (face, bary) in enumerate(curves):
            f, b, _ = self.to_submesh(face, bary)
            if len(f):
                sub_curves.append(list(zip(f.tolist(), b.tolist())))   # potpourri3d's [(face, bary)]
                polylines.append(np.einsum("ij,ijk->ik", b, self.vertices[self.triangles[f]]))
                loops.append(True if closed is None else closed[k])
        if not sub_curves:
            raise SliceInputError("boundary: no part of the distance source lies inside the region")
        distances = [[0.0] * len(c) for c in sub_curves]
        if near > 0:
            seeds, d_seed = self._near_seeds(polylines, near, loops)
            # each seed given as the corner of a face whose corners are all seeds: fast marching
            # starts a seed's face's other corners at the seed's value plus their distance from
            # it, and keeps that; a corner beyond the seeded band then stays too far (0.25 mm on
            # the buzzer's pole, a kink in every zig-zag line across it)
            seeded = np.zeros(len(self.vertices), dtype=bool)
            seeded[seeds] = True
            whole = np.flatnonzero(vec3.all_corners(seeded, self.triangles))
            face_of = np.full(len(self.vertices), -1)
            face_of[self.triangles[whole].ravel()] = np.repeat(whole, 3)
            keep = face_of[seeds] >= 0
            seeds, d_seed = seeds[keep], d_seed[keep]
            if len(seeds):
                corner_face = face_of[seeds]
                corner = (self.triangles[corner_face] == seeds[:, None]).astype(np.float64)
                sub_curves.append(list(zip(corner_face.tolist(), corner.tolist())))
                distances.append(d_seed.tolist())
        return np.asarray(self.fmm.compute_distance(sub_curves, distances), dtype=np.float64)

    def _near_seeds(self, polylines, near: float, closed: list[bool]):
        segs = SegmentSet([np.vstack([p, p[:1]]) if c else p for p, c in zip(polylines, closed)])
        tree = cKDTree(np.vstack(polylines))
        d0, _ = tree.query(self.vertices, distance_upper_bound=near + 0.5)
        cand = np.flatnonzero(np.isfinite(d0))
        if not len(cand):
            return cand, np.zeros(0)
        d, _ = segs.nearest(self.vertices[cand])
        keep = d < near
        return cand[keep], d[keep]

    @cached_property
    def vertex_tree(self) -> cKDTree:
        return cKDTree(self.vertices)

    @cached_property
    def _faces_round(self):
        """The submesh faces round each vertex, CSR-style: (start per vertex, faces)."""
        corner_vertex = self.triangles.ravel()
        faces = np.argsort(corner_vertex, kind="stable") // 3
        start = np.concatenate([[0], np.cumsum(np.bincount(corner_vertex, minlength=len(self.vertices)))])
        return start, faces

    def locate(self, points: np.ndarray, tol: float = 1e-6):
        """Full-mesh (face, barycentric) of points lying on the submesh (iso-line points and the
        chords between them), found among the faces round each point's nearest vertex, with
        no ray cast; `found` is False for a point none of them holds within tol mm (a point in a
        sliver whose corners all lie farther than some other vertex)."""
        _, v = self.vertex_tree.query(points)
        start, round_v = self._faces_round
        count = start[v + 1] - start[v]
        q = np.repeat(np.arange(len(points)), count)
        f = round_v[np.repeat(start[v], count) + np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)]
        tri = self.vertices[self.triangles[f]]
        e1, e2, r = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], points[q] - tri[:, 0]
        n = vec3.cross(e1, e2)
        nn = np.einsum("ij,ij->i", n, n).clip(1e-300)
        # barycentrics of the point's projection on the face's plane (Cramer, via cross products)
        b1 = np.einsum("ij,ij->i", vec3.cross(r, e2), n) / nn
        b2 = np.einsum("ij,ij->i", vec3.cross(e1, r), n) / nn
        bary = np.stack([1.0 - b1 - b2, b1, b2], axis=1)
        off = np.abs(np.einsum("ij,ij->i", r, n)) / np.sqrt(nn)
        inside = bary.min(axis=1)
        ok = (inside >= -1e-9) & (off <= tol)
        q, f, bary, inside = q[ok], f[ok], bary[ok], inside[ok]
        order = np.lexsort((f, -inside, q))         # the face it is most inside; then the lowest
        first = order[np.unique(q[order], return_index=True)[1]]
        face = np.full(len(points), -1, dtype=np.int64)
        out = np.zeros((len(points), 3))
        face[q[first]], out[q[first]] = self.faces[f[first]], bary[first]
        return face, out, face >= 0

    def iso_lines(self, field: np.ndarray, level: float):
        """Iso-lines of a vertex field: list of (points (N,3), a, b, t, closed), each point lying
        on the submesh edge from vertex a[i] to b[i] at parameter t[i]."""
        return self.iso_lines_at(field, [level])[0]

    def iso_lines_at(self, field: np.ndarray, levels) -> list[list]:
        """iso_lines at each of the levels: the field's range over each face is found once, and
        each level marches over the faces it crosses only (a ring crosses a few % of them)."""
        d = field[self.triangles]
        lo, hi = vec3.row_min(d), vec3.row_max(d)
        out = []
        for level in levels:
            level = float(level)
            faces = np.flatnonzero((lo < level) & (hi >= level))   # marching's own test, in face order
            lines = []
            for pts, a, b, t, closed in marching.iso_lines(self.vertices, self.triangles[faces], field, level):
                keep = np.ones(len(pts), dtype=bool)
                keep[1:] = np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9
                if closed:
                    keep[-1] = True  # closed curves end on their first point
                pts, a, b, t = pts[keep], a[keep], b[keep], t[keep]
                if len(pts) >= 2:
                    lines.append((pts, a, b, t, bool(closed)))
            out.append(lines)
        return out

    def edge_faces(self, a: np.ndarray, b: np.ndarray, t: np.ndarray):
        """(face, barycentric) in the submesh of points at parameter t on edges (a, b)."""
        tri = self.triangles
        n = len(self.vertices)
        key = np.concatenate([np.minimum(tri[:, i], tri[:, (i + 1) % 3]) * n + np.maximum(tri[:, i], tri[:, (i + 1) % 3])
                              for i in range(3)])
        face_of = np.tile(np.arange(len(tri)), 3)
        order = np.argsort(key)
        q = np.minimum(a, b) * n + np.maximum(a, b)
        face = face_of[order[np.searchsorted(key[order], q)]]
        corners = tri[face]
        bary = (corners == a[:, None]) * (1 - t)[:, None] + (corners == b[:, None]) * t[:, None]
        return face, bary

    def sources(self, a, b, t):
        """FMM source curve in full-mesh terms, from points on submesh edges."""
        face, bary = self.edge_faces(a, b, t)
        return self.faces[face], bary


def sample_loops(surface: Surface, loops: list[np.ndarray], spacing: float):
    """Dense samples of each (snapped) loop dropped onto the surface: [(points, face, bary)]."""
    out = []
    for loop in loops:
        _, _, f, b = surface.snap(loop, 0.05)
        n = surface.normals_at(f, b)
        closed = np.vstack([loop, loop[:1]])
        seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
        k = np.maximum(1, np.ceil(seg / spacing)).astype(int)
        dense = densify(closed, spacing)[:-1]
        out.append(surface.drop_onto(dense, _spread(n, k)))
    return out


def _spread(values: np.ndarray, pieces: np.ndarray) -> np.ndarray:
    """Per-vertex values linearly interpolated onto a closed loop densified into `pieces`."""
    nxt = np.roll(values, -1, axis=0)
    first = np.repeat(np.cumsum(pieces) - pieces, pieces)
    t = ((np.arange(pieces.sum()) - first) / np.repeat(pieces, pieces))[:, None]
    idx = np.repeat(np.arange(len(values)), pieces)
    return (1 - t) * values[idx] + t * nxt[idx]


def build(surface: Surface, loops: list[np.ndarray], spacing: float | None = None) -> SurfaceRegion:
    mesh = surface.mesh
    if spacing is None:
        spacing = float(min(0.05, 0.25 * np.median(surface.edge_lengths)))
    dropped = sample_loops(surface, loops, spacing)
    samples = [d[0] for d in dropped]
    loop_of = np.concatenate([np.full(len(s), k) for k, s in enumerate(samples)])
    sample_face = np.concatenate([d[1] for d in dropped])
    sample_normal = surface.normals_at(sample_face, np.vstack([d[2] for d in dropped]))
    n_faces = len(mesh.faces)
    # the band: faces holding a sample, plus every face sharing a vertex with one
    crossed = np.zeros(n_faces, dtype=bool)
    crossed[sample_face] = True
    touched = np.zeros(len(mesh.vertices), dtype=bool)
    touched[mesh.faces[crossed].ravel()] = True
    band = vec3.any_corner(touched, mesh.faces)
    adj = face_adjacency(np.asarray(mesh.faces))
    keep = ~band[adj[:, 0]] & ~band[adj[:, 1]]
    graph = sp.coo_matrix((np.ones(keep.sum()), (adj[keep, 0], adj[keep, 1])), shape=(n_faces, n_faces))
    _, label = connected_components(graph, directed=False)
    label[band] = -1
    inside_label = _pick_inside(surface, loops, label, band, adj, sample_face, loop_of, len(loops))
    inside_faces = label == inside_label
    region_faces = np.flatnonzero(inside_faces | band)
    sub_f = mesh.faces[region_faces]
    used, inverse = np.unique(sub_f.ravel(), return_inverse=True)
    tri = inverse.reshape(-1, 3)
    verts = np.asarray(mesh.vertices)[used]
    corner = surface.corner_normals[region_faces].reshape(-1, 3)
    vn = np.stack([np.bincount(inverse, weights=corner[:, k], minlength=len(used)) for k in range(3)], axis=1)
    vn /= np.linalg.norm(vn, axis=1, keepdims=True).clip(1e-300)
    sign = _vertex_signs(mesh, used, inside_faces, band, samples, sample_normal)
    # a subset of a manifold mesh can pinch: two fans meeting at one vertex, which fast marching
    # cannot take; each fan gets its own copy of the vertex
    tri, orig = split_fans(tri)
    verts, vn, sign = verts[orig], vn[orig], sign[orig]
    region = SurfaceRegion(surface, region_faces, verts, tri, vn, np.zeros(len(used)), samples, 0.0)
    region.distance = sign * region.distance_from([(d[1], d[2]) for d in dropped], near=NEAR_EXACT)
    region.area = _inside_area(verts, tri, region.distance)
    return region


def _pick_inside(surface, loops, label, band, adj, sample_face, loop_of, n_loops) -> int:
    mesh = surface.mesh
    """The side of the outer loop seen looking down into it (else the smaller side), checked to
    border every hole."""
    face_loop = np.full(len(mesh.faces), -1)
    face_loop[sample_face] = loop_of
    # spread loop ids over the band so components next to it can read them
    band_faces = np.flatnonzero(band)
    centres = mesh.triangles_center
    tree = cKDTree(centres[sample_face])
    _, nearest = tree.query(centres[band_faces])
    face_loop[band_faces] = loop_of[nearest]
    a, b = adj[:, 0], adj[:, 1]
    borders = {}
    for x, y in ((a, b), (b, a)):
        m = (label[x] >= 0) & band[y]
        for comp, lp in set(zip(label[x][m].tolist(), face_loop[y][m].tolist())):
            borders.setdefault(comp, set()).add(lp)
    candidates = [c for c, lps in borders.items() if 0 in lps]
    if not candidates:
        raise SliceInputError("boundary: the outer loop does not divide the surface into an inside and an outside")
    if len(candidates) < 2:
        # one side only: the loop runs within a band of the mesh's rim (or a hole's), so all
        # that lies outside it is band; or the loop encloses no whole triangle. Looking down
        # into the loop tells which: the inside is whatever the loop encloses, and the band's
        # triangles are split by the loop's distance field like any other band's
        seen = _side_seen_from_above(surface, loops, label, set(candidates), share=0.5)
        if seen is None:
            raise SliceInputError("region too small for one bead, or the mesh is too coarse to resolve it: "
                                  "the outer loop encloses no whole triangle of the surface")
        candidates = [seen]
    inside = _side_seen_from_above(surface, loops, label, set(candidates))
    if inside is None:  # nothing decisive seen: take the smaller side
        areas = mesh.area_faces
        inside = min(candidates, key=lambda c: float(areas[label == c].sum()))
    missing = sorted(set(range(1, n_loops)) - borders[inside])
    if missing:
        raise SliceInputError(f"boundary: {loop_name(missing[0])} is not inside the outer loop "
                              "(or lies inside another hole): its point 0 is outside the region")
    return inside


def _side_seen_from_above(surface, loops, label, candidates, share: float = 0.0) -> int | None:
    """The side of the outer loop one sees looking down the boundary's mean normal into the
    loop: rays cast through points inside the flattened loops hit that side first. With
    `share`, only a side more than that share of all the rays hit first (the band's faces
    included) counts."""
    from .projection import boundary_direction, plane_basis
    from .quality import region_samples
    from .region import build_region
    try:
        d = boundary_direction(surface, loops[0], 1.0)
        basis = plane_basis(d)
        flat = build_region([l @ basis.T for l in loops])
    except SliceInputError:
        return None
    uv, _ = region_samples(flat, 400)
    if not len(uv):
        return None
    # from just above the surface round the loop (the ball round it that intake reads), not above
    # the whole part: on a closed scan a head or a leg overhanging the region is hit first, and
    # the outside was taken for the inside (the horse's disc judged as the rest of the horse)
    v = np.asarray(surface.mesh.vertices)
    centre = loops[0].mean(axis=0)
    reach = float(np.linalg.norm(loops[0] - centre, axis=1).max())
    near = np.einsum("ij,ij->i", v - centre, v - centre) <= (1.1 * reach + 1.0) ** 2
    height = float((v[near] @ d).max() if near.any() else (v @ d).max()) + 1.0
    hit, _, face, _ = surface.cast_along(uv @ basis + height * d, -d)
    votes = label[face[hit]]
    n_hits = len(votes)
    votes = votes[np.isin(votes, list(candidates))]
    if not len(votes):
        return None
    values, counts = np.unique(votes, return_counts=True)
    if counts.max() <= share * n_hits:
        return None
    return int(values[counts.argmax()])


def _vertex_signs(mesh, used, inside_faces, band, samples, sample_normal) -> np.ndarray:
    """+1 inside, -1 outside for each submesh vertex."""
    n_v = len(mesh.vertices)
    inside_v = np.zeros(n_v, dtype=bool)
    inside_v[mesh.faces[inside_faces].ravel()] = True
    outside_v = np.zeros(n_v, dtype=bool)
    outside_v[mesh.faces[~inside_faces & ~band].ravel()] = True
    sign = np.where(inside_v, 1.0, np.where(outside_v, -1.0, 0.0))
    band_v = np.zeros(n_v, dtype=bool)
    band_v[mesh.faces[band].ravel()] = True
    unknown = np.flatnonzero(band_v & (sign == 0))
    if len(unknown):
        known = np.flatnonzero(band_v & (sign != 0))
        sign[unknown] = _local_side(np.asarray(mesh.vertices), unknown, known, sign, samples, sample_normal)
    return sign[used]


def _local_side(verts, unknown, known, sign, samples, sample_normal) -> np.ndarray:
    """Side of the boundary for band vertices no clear face vouches for, from the loop's tangent
    and the surface normal, each loop oriented by the band vertices whose side is known."""
    pts = np.vstack(samples)
    tang = np.vstack([np.roll(s, -1, axis=0) - np.roll(s, 1, axis=0) for s in samples])
    loop_id = np.concatenate([np.full(len(s), k) for k, s in enumerate(samples)])
    tree = cKDTree(pts)

    def side(idx):
        _, j = tree.query(verts[idx])
        return np.sign(np.einsum("ij,ij->i", np.cross(verts[idx] - pts[j], tang[j]), sample_normal[j])), loop_id[j]

    s_known, l_known = side(known)
    orient = np.ones(len(samples))
    for k in range(len(samples)):
        m = l_known == k
        if m.any():
            orient[k] = 1.0 if np.sum(s_known[m] * sign[known][m]) >= 0 else -1.0
    s_unk, l_unk = side(unknown)
    out = s_unk * orient[l_unk]
    out[out == 0] = 1.0
    return out


def _inside_area(verts, tri, dist) -> float:
    """Area of {dist > 0}, clipping each triangle linearly."""
    p = verts[tri]
    d = dist[tri]
    pos = (d > 0)
    full = pos[:, 0] & pos[:, 1] & pos[:, 2]
    area = vec3.norm(vec3.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])) / 2
    total = area[full].sum()
    mixed = ~full & (pos[:, 0] | pos[:, 1] | pos[:, 2])
    # sub-sample mixed triangles (a thin band along the boundary): exact enough at 64 samples
    if mixed.any():
        rng = np.random.default_rng(0)
        r = rng.random((64, 2))
        flip = r.sum(axis=1) > 1
        r[flip] = 1 - r[flip]
        bary = np.column_stack([1 - r.sum(axis=1), r])
        share = ((d[mixed] @ bary.T) > 0).mean(axis=1)
        total += (area[mixed] * share).sum()
    return float(total)
