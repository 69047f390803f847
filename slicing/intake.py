"""Mesh intake: the part's mesh as files hold it, mended into a clean manifold patch around the
region, without asking, as mesh tools do.

Only the faces near the boundary are read (a ball round the loops, grown when the region turns out
to reach its edge), so the work scales with the region, not the file. On that patch: vertices
merged, faces with broken (NaN) corners, zero area or a twin dropped, one-triangle holes closed,
winding made consistent, edges shared by more than two faces and vertices where separate fans meet
cut apart, and pieces that do not carry the boundary (other bodies, a fin) set aside. Every mend
is counted for the report. What cannot be mended is a SliceInputError naming what and where.

Then the patch is refined so that no edge is longer than the given length (`refine`): every long
edge is split at its midpoint, each face split by the edges of it that were, until none is too
long. Midpoints lie on the old edges, so flat facets keep their plane and creases stay where they
were, exactly; the mesh stays conforming (no T-junctions) because an edge is split for both faces.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import trimesh
from scipy.sparse.csgraph import connected_components

from . import vec3
from .errors import SliceInputError

MERGE_DIGITS = 1e-6   # of the patch's size: vertices closer than this are one
ZERO_AREA = 1e-12     # of the patch's size squared: a face smaller than this has no area
MARGIN = 2.0          # mm beyond the loops' reach that the first ball takes in
TIE = 1e-6            # relative: lengths this close count as equal in refinement's choices


@dataclass
class Patch:
    mesh: trimesh.Trimesh
    centre: np.ndarray
    radius: float             # inf: the whole mesh
    mended: dict = field(default_factory=dict)   # what was mended: count per kind
    faces_in: int = 0         # in the file
    faces_read: int = 0       # of them, in the ball round the region
    piece: np.ndarray | None = None   # per face: which connected piece it is on

    def reaches_edge(self, points: np.ndarray) -> bool:
        """Whether points (of the region) lie where the ball cut the mesh: the patch was too small."""
        return bool(np.isfinite(self.radius)
                    and (np.linalg.norm(points - self.centre, axis=1) > self.radius - 1e-9).any())

    def lines(self) -> list[str]:
        m = self.mended
        facts = {"faces": m.get("other_piece_faces", 0), "area": m.get("other_piece_area_mm2", 0.0),
                 "fin_area": m.get("fin_area_mm2", 0.0)}
        return [MENDS[k].format(n=v, **facts) for k, v in m.items() if v and k in MENDS]


MENDS = {
    "broken_vertices": "ignored {n} vertices with NaN or infinite coordinates (and their faces)",
    "merged_vertices": "merged {n} duplicate vertices",
    "zero_area_faces": "dropped {n} zero-area faces",
    "duplicate_faces": "dropped {n} duplicated faces",
    "holes_closed": "closed {n} one-triangle holes",
    "flipped_faces": "flipped {n} faces to a consistent winding",
    "nonmanifold_edges": "cut {n} edges shared by more than two faces apart",
    "split_vertices": "split {n} non-manifold vertices apart",
    "other_pieces": "set aside {n} pieces not connected to the region (other bodies, fins: {faces} faces, "
                    "{area:.3g} mm²)",
    "fin_faces": "dropped {n} faces of fins on edges still shared by three or more faces ({fin_area:.3g} mm²)",
    "refined_faces": "refined the patch to {n} faces",
}


def ball(loops: list[np.ndarray], grow: float = 1.0) -> tuple[np.ndarray, float]:
    """(centre, radius) of the ball round the loops a first patch takes in, `grow` times it."""
    pts = np.vstack(loops)
    centre = pts.mean(axis=0)
    return centre, (1.1 * float(np.linalg.norm(pts - centre, axis=1).max()) + MARGIN) * grow


def patch(mesh: trimesh.Trimesh, loops: list[np.ndarray], grow: float = 1.0) -> Patch:
    """The mended patch of `mesh` round the loops; `grow` scales the ball (inf: the whole mesh)."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    if len(f) == 0:
        raise SliceInputError("mesh: contains no triangles")
    if f.min() < 0 or f.max() >= len(v):
        raise SliceInputError("mesh: a face refers to a vertex that does not exist")
    mended = {}
    finite = np.isfinite(v[:, 0]) & np.isfinite(v[:, 1]) & np.isfinite(v[:, 2])
    mended["broken_vertices"] = int(len(v) - finite.sum())
    centre, radius = ball(loops, grow)
    with np.errstate(invalid="ignore"):
        near = np.einsum("ij,ij->i", v - centre, v - centre) <= radius * radius   # a NaN corner is not
    if near.sum() == finite.sum():
        radius = np.inf
    ok = vec3.all_corners(finite, f)
    keep = vec3.any_corner(near, f) & ok
    if np.isfinite(radius):
        # a big facet can cross the ball with every corner outside it (a CAD face, a coarse
        # plate): faces whose bounding sphere reaches into the ball come along
        rest = np.flatnonzero(ok & ~keep)   # the faces with a corner inside are in already
        t = v[f[rest]]
        c = vec3.corner_mean(t)
        r = np.sqrt(vec3.row_max(np.einsum("fij,fij->fi", t - c[:, None], t - c[:, None])))
        keep[rest[np.linalg.norm(c - centre, axis=1) - r <= radius]] = True
    f = f[keep]
    if not len(f):
        raise _far_away(v[finite], loops)
    faces_read = len(f)
    v, f = _merge(v, f, mended)
    f = _drop_degenerate(v, f, mended)
    f = _drop_twins(f, mended)
    if not len(f):
        raise SliceInputError("mesh: every triangle near the boundary has zero area")
    v, f, piece = _manifold(v, f, mended)
    f, piece = _close_triangle_holes(f, piece, mended)
    v, f, piece = _canonical(v, f, piece)
    out = Patch(trimesh.Trimesh(v, f, process=False), centre, radius, mended, int(len(mesh.faces)), faces_read)
    out.piece = piece
    return out


def bounds(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis min and max of (N, 3) points, a column at a time: numpy's axis-0 reductions over
    rows three wide take 4-9 times as long (0.02-0.05 s each on a 150k-face STL's vertices)."""
    lo = np.array([v[:, c].min() for c in range(v.shape[1])])
    hi = np.array([v[:, c].max() for c in range(v.shape[1])])
    return lo, hi


def _far_away(v, loops) -> SliceInputError:
    """The error for loops nowhere near the mesh, naming the loop point nearest to it."""
    from scipy.spatial import cKDTree
    from .io import loop_name
    if not len(v):
        return SliceInputError("mesh: every vertex coordinate is NaN or infinite")
    d, _ = cKDTree(v).query(loops[0])
    j = int(np.argmin(d))
    return SliceInputError(f"boundary: {loop_name(0)} point {j} is {d[j]:.4g} mm from the mesh, and the rest farther "
                           "or as far: the boundary is not on this part (is it in the mesh's frame and units?)")


def _merge(v, f, mended):
    used = np.zeros(len(v), dtype=bool)
    used[f.ravel()] = True
    old = np.flatnonzero(used)
    index = np.cumsum(used) - 1
    pv = v[old]
    lo, hi = bounds(pv)
    size = float((hi - lo).max()) or 1.0
    q = np.floor((pv - lo) / (MERGE_DIGITS * size) + 0.5).astype(np.int64)
    span = bounds(q)[1] + 1
    key = (q[:, 0] * span[1] + q[:, 1]) * span[2] + q[:, 2]      # < 1e18: one sortable number
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    mended["merged_vertices"] = int(len(pv) - len(first))
    # numbered in the order the faces first use them, as a file lists them: the same part read
    # from an STL soup or held in memory gets the same numbering, whatever its float rounding
    group = inverse.ravel()[index[f.ravel()]]
    _, first_corner = np.unique(group, return_index=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first_corner, kind="stable")] = np.arange(len(first))
    out_v = np.empty_like(pv[first])
    out_v[rank] = pv[first]
    return out_v, rank[group].reshape(-1, 3)


def _canonical(v, f, piece):
    """The patch listed in an order its geometry alone decides: the vertices numbered by their
    rounded coordinates, each face turned to start at its lowest corner (winding kept), the
    faces sorted by their corners. Every later choice that falls to the first or lowest index (a
    ray through an edge, a fast-marching tie, where a ring starts) then falls the same way however
    the file listed the part: the wedge's faces shuffled gave tool-paths 0.02 mm apart and 3-8
    gap-fill beads. Coordinates are rounded for the order only (to MERGE_DIGITS of the patch's
    size on a power-of-two grid, so 1e-12 mm of noise does not reorder them), never moved."""
    lo, hi = bounds(v)
    cell = 2.0 ** np.round(np.log2(MERGE_DIGITS * (float((hi - lo).max()) or 1.0)))
    q = np.floor(v / cell + 0.5).astype(np.int64)
    q -= np.array([c.min() for c in q.T])
    span = np.array([c.max() for c in q.T]) + 1
    by_place = np.argsort((q[:, 0] * span[1] + q[:, 1]) * span[2] + q[:, 2], kind="stable")
    rank = np.empty(len(v), dtype=np.int64)
    rank[by_place] = np.arange(len(v))
    k = rank[f]
    r = np.arange(len(f))[:, None]
    k = k[r, (k.argmin(axis=1)[:, None] + np.arange(3)) % 3]
    n = len(v)
    key = (k[:, 0] * n + k[:, 1]) * n + k[:, 2] if n < 2 ** 21 else None   # one int64 while n^3 fits
    order = np.argsort(key, kind="stable") if key is not None else np.lexsort((k[:, 2], k[:, 1], k[:, 0]))
    return v[by_place], k[order], piece[order]


def _drop_degenerate(v, f, mended):
    t = v[f]
    area2 = vec3.norm(vec3.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]))
    lo, hi = bounds(v)
    size = float((hi - lo).max()) or 1.0
    ok = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0]) & (area2 > ZERO_AREA * size * size)
    mended["zero_area_faces"] = int((~ok).sum())
    return f[ok]


def _drop_twins(f, mended):
    t = np.sort(f, axis=1)
    n = int(f.max()) + 1
    if n < 2 ** 21:
        _, first = np.unique((t[:, 0] * n + t[:, 1]) * n + t[:, 2], return_index=True)
    else:
        _, first = np.unique(t, axis=0, return_index=True)
    mended["duplicate_faces"] = int(len(f) - len(first))
    return f[np.sort(first)]


def _edges(f):
    """Undirected edges of every face corner-pair: (keys (3F,), face (3F,), corner (3F,)); edge i of
    a face runs from its corner i to corner i+1."""
    a, b = f, np.roll(f, -1, axis=1)
    lo, hi = np.minimum(a, b).ravel(), np.maximum(a, b).ravel()
    n = int(f.max()) + 1
    return lo * n + hi, np.repeat(np.arange(len(f)), 3), np.tile(np.arange(3), len(f))


def face_adjacency(f: np.ndarray) -> np.ndarray:
    """(E, 2) pairs of faces sharing an edge (of an edge-manifold face set): trimesh's
    face_adjacency, by one sort of integer edge keys."""
    key, face, _ = _edges(f)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    pair = np.flatnonzero(ks[1:] == ks[:-1])
    return np.stack([face[order[pair]], face[order[pair + 1]]], axis=1)


def _manifold(v, f, mended):
    """Winding made consistent and the surface cut apart where it is not manifold."""
    key, face, corner = _edges(f)
    order = np.argsort(key, kind="stable")
    k_sorted = key[order]
    starts = np.flatnonzero(np.r_[True, k_sorted[1:] != k_sorted[:-1]])
    counts = np.diff(np.r_[starts, len(key)])
    # each edge joins at most one pair of faces: of three or more, the pair `_surface_pair` picks
    pair_a, pair_b = [], []
    two = starts[counts == 2]
    pair_a.append(order[two]), pair_b.append(order[two + 1])
    many = np.flatnonzero(counts > 2)
    mended["nonmanifold_edges"] = int(len(many))
    if len(many):
        comp, comp_area = _pieces_by_area(v, f, face[order[two]], face[order[two + 1]])
        n = vec3.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        for s, c in zip(starts[many], counts[many]):   # few: the edges of fins and seams
            members = order[s:s + c]
            i, j = _surface_pair(face[members], n, comp, comp_area)
            pair_a.append(members[[i]]), pair_b.append(members[[j]])
    ea, eb = np.concatenate(pair_a), np.concatenate(pair_b)   # half-edge ids (3F indexing)
    fa, fb = face[ea], face[eb]
    # same direction along the shared edge: one of the two faces is the wrong way round
    same = f[fa, corner[ea]] == f[fb, corner[eb]]
    flip = _orientation(len(f), fa, fb, same, v, f) if same.any() else np.zeros(len(f), dtype=bool)
    mended["flipped_faces"] = int(flip.sum())
    if flip.any():
        f = f.copy()
        f[flip] = f[flip][:, ::-1]
    clash = same ^ flip[fa] ^ flip[fb]   # still the same way round: a Möbius-like seam, cut there
    ea, eb, fa, fb = ea[~clash], eb[~clash], fa[~clash], fb[~clash]
    ends_a = _edge_ends(f, fa, corner[ea], flip[fa])
    ends_b = _edge_ends(f, fb, corner[eb], flip[fb])
    f, orig = _split_fans(f, fa, ends_a, fb, ends_b)
    mended["split_vertices"] = int(len(orig) - len(np.unique(orig)))
    n = len(f)
    _, piece = connected_components(sp.coo_matrix((np.ones(len(fa)), (fa, fb)), shape=(n, n)), directed=False)
    return v[orig], f, piece


def _pieces_by_area(v, f, fa, fb):
    """Per face, its piece joined across the given (two-face) edges only, and each piece's area."""
    n = len(f)
    _, comp = connected_components(sp.coo_matrix((np.ones(len(fa)), (fa, fb)), shape=(n, n)), directed=False)
    area = 0.5 * vec3.norm(vec3.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]))
    return comp, np.bincount(comp, weights=area)


def _surface_pair(members, normals, comp, comp_area):
    """Of the faces on an edge shared by three or more, the two that are the surface's: both on
    one piece (joined by their other edges), the piece of most area, and of those the pair lying
    flattest. Flatness alone picks a fin folded down over the surface (a scanner's hole filling
    leaves them lying within a degree of it), cutting the surface's own face off the edge."""
    c = len(members)
    same = comp[members][:, None] == comp[members][None, :]
    area = np.minimum(comp_area[comp[members]][:, None], comp_area[comp[members]][None, :])
    nm = normals[members]
    flat = np.abs(nm @ nm.T)
    score = np.where(np.eye(c, dtype=bool), -np.inf, same * 4.0 * comp_area.max() + area + flat * 1e-9 * comp_area.max())
    i, j = np.unravel_index(np.argmax(score), score.shape)
    return int(i), int(j)


def split_fans(f: np.ndarray):
    """A consistently wound, edge-manifold face set cut apart at vertices where fans of faces
    meet only at the vertex (what picking a subset of a good mesh can leave). Returns the new
    faces and, per new vertex, the old one it copies."""
    key, face, corner = _edges(f)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    pair = np.flatnonzero(ks[1:] == ks[:-1])
    ea, eb = order[pair], order[pair + 1]
    fa, fb = face[ea], face[eb]
    ends_a = np.stack([corner[ea], (corner[ea] + 1) % 3], axis=1)
    ends_b = np.stack([corner[eb], (corner[eb] + 1) % 3], axis=1)
    return _split_fans(f, fa, ends_a, fb, ends_b)


def _split_fans(f, fa, ends_a, fb, ends_b):
    """Corners joined across each shared edge; a vertex gets one copy per fan of faces round it."""
    va = f[fa[:, None], ends_a]                  # (E, 2) vertex ids at the two ends
    vb = f[fb[:, None], ends_b]
    match_b = np.where(va[:, :1] == vb[:, :1], ends_b, ends_b[:, ::-1])
    ca = (3 * fa[:, None] + ends_a).ravel()
    cb = (3 * fb[:, None] + match_b).ravel()
    n_c = 3 * len(f)
    graph = sp.coo_matrix((np.ones(len(ca)), (ca, cb)), shape=(n_c, n_c))
    n_comp, label = connected_components(graph, directed=False)
    orig = np.zeros(n_comp, dtype=np.int64)
    orig[label] = f.ravel()
    return label.reshape(-1, 3), orig


def _edge_ends(f, faces, corners, flipped):
    """Corner indices (E, 2) of the two ends of each face's edge `corners` (numbered before any flip)."""
    c0, c1 = corners, (corners + 1) % 3
    c0 = np.where(flipped, 2 - c0, c0)
    c1 = np.where(flipped, 2 - c1, c1)
    return np.stack([c0, c1], axis=1)


def _orientation(n_faces, fa, fb, same, v, f) -> np.ndarray:
    """Which faces to flip so neighbours agree, each connected piece keeping the way most of its
    area already faces. Two copies of each face, one per winding, joined so that a component of
    copies is a consistently wound piece."""
    up, down = np.arange(n_faces), np.arange(n_faces) + n_faces
    src = np.concatenate([np.where(same, fa, fa), np.where(same, fa + n_faces, fa + n_faces)])
    dst = np.concatenate([np.where(same, fb + n_faces, fb), np.where(same, fb, fb + n_faces)])
    g = sp.coo_matrix((np.ones(len(src)), (src, dst)), shape=(2 * n_faces, 2 * n_faces))
    _, label = connected_components(g, directed=False)
    lu, ld = label[up], label[down]
    area = 0.5 * vec3.norm(vec3.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]))
    # per component: the area of faces kept as they are if this component is the one kept
    kept_area = np.bincount(lu, weights=area, minlength=2 * n_faces)
    # a face is flipped when its pair's other component holds more unflipped area (ties: lower label)
    choose_up = (kept_area[lu] > kept_area[ld]) | ((kept_area[lu] == kept_area[ld]) & (lu <= ld))
    return ~choose_up & (lu != ld)


def _close_triangle_holes(f, piece, mended):
    """Holes of three edges (a dropped or missing face) closed by that face."""
    key, face, corner = _edges(f)
    uniq, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    bnd = cnt[inv] == 1
    if not bnd.any():
        mended["holes_closed"] = 0
        return f, piece
    a = f[face[bnd], corner[bnd]]
    b = f[face[bnd], (corner[bnd] + 1) % 3]
    # the hole runs the boundary the other way: b -> a; follow it where each vertex has one way on
    out_deg = np.bincount(b, minlength=int(f.max()) + 1)
    ok = out_deg[b] == 1
    succ = np.full(int(f.max()) + 1, -1)
    succ[b[ok]] = a[ok]
    s1 = succ[b]
    s2 = np.where(s1 >= 0, succ[np.maximum(s1, 0)], -1)
    s3 = np.where(s2 >= 0, succ[np.maximum(s2, 0)], -1)
    tri = (s3 == b) & (s1 != b) & (s2 != b) & ok
    cand = np.stack([b[tri], s1[tri], s2[tri]], axis=1)
    cand_piece = piece[face[bnd][tri]]
    if not len(cand):
        mended["holes_closed"] = 0
        return f, piece
    _, first = np.unique(np.sort(cand, axis=1), axis=0, return_index=True)
    new = cand[first]
    mended["holes_closed"] = int(len(new))
    # a closed hole joins the pieces round it (a hole between two pieces is left as it is: its
    # three edges would belong to one piece only if they do already)
    return np.vstack([f, new]), np.concatenate([piece, cand_piece[first]])


def keep_pieces(p: Patch, loops: list[np.ndarray], loop_names, tolerance: float = 0.5) -> Patch:
    """Only the connected piece carrying the boundary, made edge-manifold (`_drop_fins`).

    The piece is found by the closest point on the surface, not the nearest vertex: where a fin
    or a three-face edge was cut apart, copies of the surface's vertices sit on it, and an inner
    body's fine vertices can lie nearer a point than the coarse skin's it lies on. The piece
    nearest to most boundary points is the one; a point whose nearest surface is another piece
    belongs to it all the same when that piece is within `tolerance` (the snap tolerance) of it,
    as far as it would be snapped anyway. A point farther is a boundary that truly crosses
    bodies: an error naming the loop and the points."""
    from .surface import Surface
    mesh = p.mesh
    label = p.piece
    if label.max() > 0:
        pts = np.vstack(loops)
        main = _only_piece_near(mesh, label, pts)
        if main is None:
            _, dist, face, _ = Surface(mesh).closest(pts)
            lab = label[face]
            pieces, share = np.unique(lab, return_counts=True)
            main = pieces[np.argmax(share)]
            if len(pieces) > 1:
                off = np.flatnonzero(lab != main)
                sub = Surface(_faces_of(mesh, label == main))
                _, d_main, _, _ = sub.closest(pts[off])
                far = off[d_main > dist[off] + tolerance]
                if len(far):
                    k = int(np.searchsorted(np.cumsum([len(l) for l in loops]), far[0], side="right"))
                    start = sum(len(l) for l in loops[:k])
                    mine = far[far < start + len(loops[k])] - start
                    raise SliceInputError(
                        f"boundary: {loop_names(k)} runs over {len(np.unique(lab[far])) + 1} separate bodies of the mesh "
                        f"(points {mine[0]}..{mine[-1]} lie on another body; point {mine[0]} is "
                        f"{d_main[off == far[0]][0]:.3g} mm from the one the rest is on); a boundary must stay on one surface")
        keep = label == main
        # pieces the ball's cut made are no news; the ones wholly inside it are other bodies, fins
        cut = np.zeros(label.max() + 1, dtype=bool)
        if np.isfinite(p.radius):
            far_v = np.linalg.norm(mesh.vertices - p.centre, axis=1) > p.radius
            cut[label[far_v[mesh.faces].any(axis=1)]] = True
        other = ~keep & ~cut[label]
        p.mended["other_pieces"] = int(len(np.unique(label[other])))
        p.mended["other_piece_faces"] = int(other.sum())
        p.mended["other_piece_area_mm2"] = round(float(mesh.area_faces[other].sum()), 3)
        if (~keep).any():
            p.mesh = _faces_of(mesh, keep)
    if p.mended.get("nonmanifold_edges"):   # else none can be left: cutting faces out makes no three-face edge
        _drop_fins(p)
    return p


def _only_piece_near(mesh: trimesh.Trimesh, label: np.ndarray, pts: np.ndarray):
    """The piece every point's closest surface point lies on, when that is plain without finding
    the closest points (None when it is not): for each point, the pieces whose bounding boxes
    come within its distance to the nearest vertex are the only ones its closest point can lie
    on; when that is one and the same piece for every point, it is that piece (the rest are
    strictly farther: no tie between pieces to break). A ball's cut leaves pieces of the part
    far from the region (the buzzer's wall, 12.5 mm from its top's boundary) and this skips the
    closest-point index over the whole patch (0.09 s on the 150k-face buzzer)."""
    from scipy.spatial import cKDTree
    faces = np.asarray(mesh.faces)
    v = np.asarray(mesh.vertices)
    near, vert = cKDTree(v).query(pts)
    # each vertex's piece (a vertex of faces of two pieces: no plain answer)
    vlab = np.full(len(v), -1, dtype=np.int64)
    vlab[faces.ravel()] = np.repeat(label, 3)
    mixed = np.zeros(len(v), dtype=bool)
    mixed[faces.ravel()] = vlab[faces.ravel()] != np.repeat(label, 3)
    if mixed[vert].any() or (vlab[vert] < 0).any() or len(np.unique(vlab[vert])) != 1:
        return None
    main = int(vlab[vert[0]])
    if len(pts) * int(label.max()) > 2_000_000:   # many bodies (a scan's): the closest points are cheaper
        return None
    # the other pieces' bounding boxes, over their vertices: a lower bound on any of their
    # points' distance (a column at a time: see `bounds`)
    used = np.flatnonzero(vlab >= 0)
    order = used[np.argsort(vlab[used], kind="stable")]
    sl = vlab[order]
    starts = np.flatnonzero(np.r_[True, sl[1:] != sl[:-1]])
    others = sl[starts] != main
    gap2 = np.zeros((len(pts), int(others.sum())))
    for c in range(3):
        col = v[order, c]
        lo = np.minimum.reduceat(col, starts)[others]
        hi = np.maximum.reduceat(col, starts)[others]
        gap2 += np.maximum(0.0, np.maximum(lo[None] - pts[:, c, None], pts[:, c, None] - hi[None])) ** 2
    box = np.sqrt(gap2)
    return main if (box > near[:, None] * (1.0 + 1e-9) + 1e-12).all() else None


def _faces_of(mesh: trimesh.Trimesh, keep: np.ndarray) -> trimesh.Trimesh:
    sub = mesh.faces[keep]
    used, inv = np.unique(sub, return_inverse=True)
    return trimesh.Trimesh(mesh.vertices[used], inv.reshape(-1, 3), process=False)


def _drop_fins(p: Patch, rounds: int = 4) -> None:
    """Edges still shared by three or more faces after the cut (a fin whose faces the fans round
    its ends joined back to the surface) made two-face again: on each, the faces that are not
    the surface's pair (`_surface_pair`) go, and what that leaves hanging (the rest of the fin)
    with them, as a piece apart from the one carrying the most area. Every solver downstream (the geodesic
    distance's among them) needs each edge to join two faces at most."""
    dropped, area = 0, 0.0
    for _ in range(rounds):
        mesh = p.mesh
        f = np.asarray(mesh.faces)
        key, face, _ = _edges(f)
        order = np.argsort(key, kind="stable")
        ks = key[order]
        starts = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
        counts = np.diff(np.r_[starts, len(ks)])
        many = np.flatnonzero(counts > 2)
        if not len(many):
            break
        two = starts[counts == 2]
        comp, comp_area = _pieces_by_area(mesh.vertices, f, face[order[two]], face[order[two + 1]])
        bad = np.zeros(len(f), dtype=bool)
        for s, c in zip(starts[many], counts[many]):   # few: the edges of fins
            members = face[order[s:s + c]]
            i, j = _surface_pair(members, mesh.face_normals, comp, comp_area)
            bad[np.delete(members, [i, j])] = True
        keep = ~bad
        adj = face_adjacency(f[keep])
        k = int(keep.sum())
        _, comp = connected_components(sp.coo_matrix((np.ones(len(adj)), (adj[:, 0], adj[:, 1])), shape=(k, k)),
                                       directed=False)
        big = np.argmax(np.bincount(comp, weights=mesh.area_faces[keep]))
        keep[np.flatnonzero(keep)[comp != big]] = False
        dropped += int((~keep).sum())
        area += float(mesh.area_faces[~keep].sum())
        sub = _faces_of(mesh, keep)
        faces, orig = split_fans(np.asarray(sub.faces))   # what dropping faces left touching at a vertex
        p.mesh = trimesh.Trimesh(sub.vertices[orig], faces, process=False)
    p.mended["fin_faces"] = dropped
    p.mended["fin_area_mm2"] = round(area, 3)


def refine(mesh: trimesh.Trimesh, max_edge: float, keep_below: float | None = None,
           max_rounds: int = 64, within: tuple[np.ndarray, float] | None = None) -> trimesh.Trimesh:
    """Split every edge longer than max_edge at its midpoint, each face by those of its edges
    that were split (into 2, 3 or 4), until none is longer. Conforming and exact: no vertex moves.
    The file's own edges up to `keep_below` are left whole (a fine mesh is planned on as it is);
    the edges that splitting makes are split down to max_edge all the same. With `within`
    (centre, radius) only edges whose midpoint lies in that ball are split: the rest of a whole
    mesh kept for what it hides (the projection's rays) stays as the file has it, rather than
    a block's 30 mm walls and base cut into half-millimetre slivers (a 21k-face height field
    became 896k faces, 3 s to refine and 0.6 s each ray cast)."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    n0 = len(v)
    # lengths a hair either side of a bar count as on it: CAD parts have round sizes, so an edge
    # halved down to exactly max_edge is common, and whether 1e-9 mm of noise split it again
    # (four times the faces there) must not be up to the noise
    max_edge, keep_below = max_edge * (1 + TIE), (keep_below or 0.0) * (1 + TIE)
    a, b = f, np.roll(f, -1, axis=1)
    length = np.linalg.norm(v[a] - v[b], axis=2)
    if length.max() <= max(max_edge, keep_below):
        return mesh
    fine = np.unique((np.minimum(a, b) * n0 + np.maximum(a, b))[length <= keep_below])
    for _ in range(max_rounds):
        a, b = f, np.roll(f, -1, axis=1)                       # edge i: corner i -> i+1
        length = np.linalg.norm(v[a] - v[b], axis=2)
        n = len(v)
        lo_v, hi_v = np.minimum(a, b), np.maximum(a, b)
        # every long edge at once, not only each face's longest: bisecting near-equilateral
        # triangles by their longest edge turns on float rounding (a file's float32 against the
        # same part in memory gave tool-paths 0.03 mm apart), splitting all of them does not
        too_long = length > max_edge
        if within is not None:
            mid = 0.5 * (v[a] + v[b]) - within[0]
            too_long &= np.einsum("fij,fij->fi", mid, mid) <= within[1] ** 2
        if len(fine) and too_long.any():
            old = (hi_v < n0) & too_long
            too_long[old] = ~np.isin(lo_v[old] * n0 + hi_v[old], fine)
        if not too_long.any():
            break
        key = lo_v * n + hi_v
        long_keys = np.unique(key[too_long])
        mid_id = n + np.arange(len(long_keys))
        lo, hi = long_keys // n, long_keys % n
        v = np.vstack([v, 0.5 * (v[lo] + v[hi])])
        pos = np.searchsorted(long_keys, key).clip(0, len(long_keys) - 1)
        split = long_keys[pos] == key
        m = np.where(split, mid_id[pos], -1)                   # (F, 3) midpoint of edge i or -1
        f = _split_faces(f, m, split, v)
    return trimesh.Trimesh(v, f, process=False)


def _split_faces(f, m, split, v):
    count = split.sum(axis=1)
    out = [f[count == 0]]
    # one edge split: the face halves through its midpoint and the opposite corner
    one = count == 1
    if one.any():
        i = split[one].argmax(axis=1)
        r = np.arange(one.sum())
        ff, mm = f[one], m[one]
        c0, c1, c2 = ff[r, i], ff[r, (i + 1) % 3], ff[r, (i + 2) % 3]
        mid = mm[r, i]
        out += [np.c_[c0, mid, c2], np.c_[mid, c1, c2]]
    # two split: the unsplit edge's corners fan from the split midpoints, the longer diagonal cut
    two = count == 2
    if two.any():
        j = (~split[two]).argmax(axis=1)                       # the edge not split: corner j -> j+1
        r = np.arange(two.sum())
        ff, mm = f[two], m[two]
        cj, cj1, cj2 = ff[r, j], ff[r, (j + 1) % 3], ff[r, (j + 2) % 3]
        m1, m2 = mm[r, (j + 1) % 3], mm[r, (j + 2) % 3]        # on edges j+1 -> j+2 and j+2 -> j
        out.append(np.c_[m1, cj2, m2])                          # the corner between both midpoints
        # the quad cj, cj1, m1, m2: cut along its shorter diagonal
        d1 = np.linalg.norm(v[cj] - v[m1], axis=1)
        d2 = np.linalg.norm(v[cj1] - v[m2], axis=1)
        short1 = d1 <= d2
        out += [np.where(short1[:, None], np.c_[cj, cj1, m1], np.c_[cj, cj1, m2]),
                np.where(short1[:, None], np.c_[cj, m1, m2], np.c_[cj1, m1, m2])]
    three = count == 3
    if three.any():
        ff, mm = f[three], m[three]
        out += [np.c_[ff[:, 0], mm[:, 0], mm[:, 2]], np.c_[ff[:, 1], mm[:, 1], mm[:, 0]],
                np.c_[ff[:, 2], mm[:, 2], mm[:, 1]], mm]
    return np.vstack(out)
