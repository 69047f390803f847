"""What faces each bead point: across the bead, on both sides, in the surface's tangent plane,
the nearest other bead (its centreline there) or the boundary. Widths are chosen, limited and
judged from it (``widths``, ``evaluate``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from . import vec3


@dataclass
class Facing:
    """For each bead point and each side (0: +m, 1: -m): what lies across, or -1 for nothing."""
    gap: np.ndarray        # (P, 2) centreline-to-centreline (or -edge) distance
    other: np.ndarray      # (P, 2) index of the facing bead point (segment start), -1 none, -2 edge
    t: np.ndarray          # (P, 2) parameter on the facing segment
    side: np.ndarray       # (P, 3) unit side vector m = n x tangent
    seen: Seen | None = None   # what was looked at, for a later look after some beads moved


@dataclass
class Seen:
    """One look across, kept so a look after some beads moved redoes only the points it must."""
    points: list           # the curves' point and normal arrays looked from (compared by identity)
    normals: list
    boundary: list
    reach: float
    cone: float
    fold: float | None
    q: np.ndarray          # (P, 2) what lies across as an index into points then boundary, -1 none
    ball: np.ndarray       # (P,) radius of the neighbours looked at (the k-th's, or reach)
    k: int                 # the most neighbours looked at


@dataclass
class Along:
    """Where each bead point lies along the printed path its curve is part of."""
    path: np.ndarray       # (curves,) path of each curve
    arc: np.ndarray        # (P,) arc length of each point along its path
    fold: float            # points of one path nearer than this along it are one bead


def path_arcs(lengths_of, paths, curves: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """For the given curves (ids into a pattern): the path each is part of and, per point, its
    arc length along that path. `lengths_of(i)` gives curve i's cumulative point arc lengths;
    `paths` is the pattern's [(kind, members)], a negative member -i-1 traversed reversed."""
    where = {}
    for k, (_, members) in enumerate(paths):
        offset = 0.0
        for m in members:
            i = m if m >= 0 else -m - 1
            cum = lengths_of(i)
            where[i] = (k, offset, m < 0, cum[-1])
            offset += cum[-1]
    path = np.array([where.get(i, (-1 - n,))[0] for n, i in enumerate(curves)], dtype=np.int64)
    arcs = []
    for i in curves:
        cum = lengths_of(i)
        _, offset, reverse, total = where.get(i, (0, 0.0, False, cum[-1]))
        arcs.append(offset + (total - cum if reverse else cum))
    return path, np.concatenate(arcs) if arcs else np.zeros(0)


def has_next(sizes: np.ndarray) -> np.ndarray:
    """For curves of these sizes laid end to end: whether each point is followed by another of
    its own curve (segment (i, i+1) lies within a bead)."""
    start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    return (np.arange(int(sizes.sum())) - np.repeat(start, sizes)) < np.repeat(sizes - 1, sizes)


def facing(points: list[np.ndarray], normals: list[np.ndarray], boundary: list[np.ndarray],
           reach: float, cone: float = 0.6, along: Along | None = None, before: Facing | None = None) -> Facing:
    """Look across every bead point, both sides, up to `reach`. With `along`, a point of the
    same path less than `along.fold` away along it is the same bead round a corner (a zig-zag
    line and its connector), or a hair beside it (an iso-line's points crowding a vertex), not
    a bead facing this one: it is not seen. So the evaluator tells one bead from two.

    With `before` (a look at the same curves before some of them were laid again: the others'
    point and normal arrays the very same objects), a point whose neighbours looked at then
    are its neighbours now keeps what it saw (`_kept`): the same answer as looking again."""
    sizes = np.array([len(p) for p in points])
    P = np.vstack(points)
    N = np.vstack(normals)
    curve = np.repeat(np.arange(len(points)), sizes)
    start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    idx_in = np.arange(len(P)) - np.repeat(start, sizes)
    last = np.repeat(sizes - 1, sizes)
    first = np.repeat(start, sizes)
    follows = has_next(sizes)
    # a closed curve (its first point repeated last) has no ends: its seam sees both sides
    closed = np.repeat(np.linalg.norm(P[start + sizes - 1] - P[start], axis=1) <= 1e-9, sizes) & (sizes[curve] > 2)
    i = np.arange(len(P))
    prev = np.where(idx_in > 0, i - 1, np.where(closed, first + last - 1, i))
    nxt = np.where(follows, i + 1, np.where(closed, first + 1, i))
    tangent = P[nxt] - P[prev]
    tangent /= vec3.norm(tangent).clip(1e-12)[:, None]
    m = vec3.cross(N, tangent)
    m /= vec3.norm(m).clip(1e-12)[:, None]
    # the segments on either side of each point, by their start, so a facing point found on
    # either copy of a seam is refined the same
    seg_next = np.where(follows, np.arange(len(P)), np.where(closed, first, -1))
    seg_prev = np.where(idx_in > 0, np.arange(len(P)) - 1, np.where(closed, first + last - 1, -1))

    B = np.vstack(boundary) if boundary else np.zeros((0, 3))
    allpts = np.vstack([P, B])
    is_edge = np.concatenate([np.zeros(len(P), bool), np.ones(len(B), bool)])
    pid = along.path[curve] if along is not None else None

    def across(rows, k):
        """Per row and side: the nearest of the row's k nearest points that lies across (its
        index into allpts, -1 none), and whether a farther point could still lie across."""
        dist, nb = tree.query(P[rows], k=k, distance_upper_bound=reach, workers=-1)
        dist, nb = dist.reshape(len(rows), k), nb.reshape(len(rows), k)
        valid = np.isfinite(dist)
        nb = np.where(valid, nb, 0)
        nb_bead = np.minimum(nb, len(P) - 1)
        own = valid & ~is_edge[nb] & (curve[nb_bead] == curve[rows, None])
        if along is not None:
            corner = (valid & ~is_edge[nb] & (pid[nb_bead] == pid[rows, None])
                      & (np.abs(along.arc[nb_bead] - along.arc[rows, None]) < along.fold))
            valid = valid & ~corner
        delta = np.empty(nb.shape + (3,))   # gathered a column at a time: 3x faster, the same numbers
        for c in range(3):
            np.subtract(allpts[:, c][nb], P[rows, c][:, None], out=delta[..., c])
        along_m = np.einsum("pkj,pj->pk", delta, m[rows])
        length = np.sqrt(np.einsum("pkj,pkj->pk", delta, delta)).clip(1e-12)
        r = np.arange(len(rows))
        q = np.full((len(rows), 2), -1, dtype=np.int64)
        for s, sign in enumerate((1.0, -1.0)):
            ok = valid & (sign * along_m > cone * length)
            # a point on the same bead counts only when it faces us across, not along, the bead
            ok &= ~own | (np.abs(along_m) > 0.9 * length)
            d = np.where(ok, length, np.inf)
            j = d.argmin(axis=1)
            q[:, s] = np.where(np.isfinite(d[r, j]), nb[r, j], -1)
        far = np.isfinite(dist[:, -1])
        return q, (q < 0).any(axis=1) & far, np.where(far, dist[:, -1], reach)

    # the k nearest (k = 32) are looked at, but nearly always the nearest 16 hold what lies
    # across on both sides, and anything farther is no nearer: only the rest look at all 32
    tree = cKDTree(allpts)
    k = min(32, len(allpts))
    q = np.full((len(P), 2), -1, dtype=np.int64)
    ball = np.full(len(P), float(reach))
    todo = np.ones(len(P), dtype=bool)
    if before is not None and before.seen is not None and before.seen.k == k == 32:
        kept, q_kept, ball_kept = _kept(before.seen, points, normals, boundary, reach, cone, along, P, sizes, curve)
        q[kept], ball[kept], todo[kept] = q_kept, ball_kept, False
    rows = np.flatnonzero(todo)
    q[rows], more, ball[rows] = across(rows, min(16, k))
    if k > 16 and more.any():
        q[rows[more]], _, ball[rows[more]] = across(rows[more], k)
    gap = np.full((len(P), 2), np.inf)
    other = np.full((len(P), 2), -1, dtype=np.int64)
    tpar = np.zeros((len(P), 2))
    for s in range(2):
        hit = q[:, s] >= 0
        edge = hit & is_edge[np.maximum(q[:, s], 0)]
        delta = allpts[q[edge, s]] - P[edge]
        gap[edge, s] = np.sqrt(np.einsum("pj,pj->p", delta, delta)).clip(1e-12)
        other[edge, s] = -2
        bead = hit & ~edge
        # refine on the facing bead: exact distance to its segments on either side of q
        qb = q[bead, s]
        best_g, best_i, best_t = _refine(P[bead], P, qb, seg_next[qb], seg_prev[qb])
        gap[bead, s], other[bead, s], tpar[bead, s] = best_g, best_i, best_t
    seen = Seen(list(points), list(normals), list(boundary), reach, cone, along.fold if along is not None else None, q, ball, k)
    return Facing(gap, other, tpar, m, seen)


def _kept(seen: Seen, points, normals, boundary, reach, cone, along, P, sizes, curve):
    """The points whose look across can be kept from `seen`: (rows, their q, their ball radius).

    A point's answer depends only on its own curve (its side vector), the points within its ball
    (the k nearest it looked at) and, with `along`, its path's arc lengths. So it is kept when its
    curve is the same arrays as then, no curve of its path was laid again, and no point of a
    curve laid again, where it lay then or lies now, is within its ball: its neighbours are the
    same points, in the same order, and it sees the same one across."""
    none = np.zeros(0, dtype=np.int64)
    if (len(seen.points) != len(points) or seen.reach != reach or seen.cone != cone
            or seen.fold != (along.fold if along is not None else None)
            or len(seen.boundary) != len(boundary) or any(a is not b for a, b in zip(seen.boundary, boundary))):
        return none, none.reshape(0, 2), np.zeros(0)
    same = np.array([a is b and c is d for a, b, c, d in zip(seen.points, points, seen.normals, normals)], dtype=bool)
    old_sizes = np.array([len(p) for p in seen.points])
    n_old, n_new = int(old_sizes.sum()), len(P)
    ok = same[curve]
    if along is not None:
        ok &= ~np.isin(along.path[curve], along.path[~same])
    new_start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    old_start = np.concatenate([[0], np.cumsum(old_sizes)[:-1]])
    rows = np.flatnonzero(ok)
    if not len(rows):   # a zig-zag is one path: a line laid again moves the arcs of all
        return none, none.reshape(0, 2), np.zeros(0)
    old_rows = rows - new_start[curve[rows]] + old_start[curve[rows]]
    ball = seen.ball[old_rows]
    changed = np.flatnonzero(~same)
    if len(changed):
        moved = np.vstack([seen.points[c] for c in changed] + [points[c] for c in changed])
        d, _ = cKDTree(moved).query(P[rows])
        clear = d > ball * (1.0 + 1e-9) + 1e-12
        rows, old_rows, ball = rows[clear], old_rows[clear], ball[clear]
    # old index -> new: the same curves' points moved along by the curves laid again before
    # them, the boundary's by the change in the number of bead points
    old_curve = np.repeat(np.arange(len(old_sizes)), old_sizes)
    remap = np.arange(n_old) - old_start[old_curve] + new_start[old_curve]
    q = seen.q[old_rows]
    bead = (q >= 0) & (q < n_old)
    q = np.where(bead, remap[np.clip(q, 0, max(n_old - 1, 0))], np.where(q >= n_old, q - n_old + n_new, q))
    return rows, q, ball


def _refine(p, P, q, seg_next, seg_prev):
    """Distance from p to the segments starting at seg_next and seg_prev (-1: none) around
    point q; returns (gap, segment start, t)."""
    out_g = vec3.norm(P[q] - p)
    out_i = np.where(seg_next >= 0, seg_next, np.maximum(seg_prev, 0))
    out_t = np.where(seg_next >= 0, 0.0, 1.0)
    for a in (seg_next, seg_prev):
        ok = a >= 0
        a = np.maximum(a, 0)
        b = np.minimum(a + 1, len(P) - 1)
        d = P[b] - P[a]
        t = np.clip(np.einsum("ij,ij->i", p - P[a], d) / np.einsum("ij,ij->i", d, d).clip(1e-300), 0, 1)
        g = vec3.norm(P[a] + t[:, None] * d - p)
        better = ok & (g < out_g)
        out_g[better], out_i[better], out_t[better] = g[better], a[better], t[better]
    return out_g, out_i, out_t


def facing_pairs(points, normals, hi: float):
    """Every bead point and the bead facing it within hi (no boundary): (p, qa, qb, t), the
    facing point lying at t between bead points qa and qb. What the width-jump limit is
    about, measured and enforced alike."""
    f = facing(points, normals, [], 2.0 * hi)
    n = len(f.gap)
    out = [[], [], [], []]
    for s in range(2):
        o, t, g = f.other[:, s], f.t[:, s], f.gap[:, s]
        ok = (o >= 0) & (g <= hi)
        for lst, v in zip(out, (np.flatnonzero(ok), o[ok], np.minimum(o[ok] + 1, n - 1), t[ok])):
            lst.append(v)
    return tuple(np.concatenate(v) for v in out)


def coincident(P: np.ndarray, tol: float = 1e-7):
    """Pairs of bead points at the same place (a closed curve's ends, a joint between curves)."""
    pairs = cKDTree(P).query_pairs(tol, output_type="ndarray")
    return pairs[:, 0], pairs[:, 1]
