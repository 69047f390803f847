"""Global extrusion-width optimisation, and gap fill where widths alone cannot close a gap.

Every bead point looks sideways, across the bead, on both sides (in the surface's tangent plane)
and finds what faces it there: another bead (its centreline and width there) or the boundary.
All widths are then chosen together by sparse least squares:

    beads facing each other:  w_p/2 + w_q/2 = g(1+ε) (touch, overlapping by a hair, not gapping)
    a bead facing the edge:   w_p/2 = g              (fill to the boundary, spill nothing)
    along a bead:             w_p = w_p+1            (smooth)
    across to the neighbour:  w_p = w_q              (no wide/thin alternation; weak)
    prior:                    w_p = w                (weak)

bounded to [lo, hi] by clamping and re-solving the free ones (an active set). Where a gap is
still wider than the beads can close, a `gapfill` bead is laid along its middle.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

FIT, ALONG, ACROSS, PRIOR = 1.0, 0.5, 0.6, 0.05
OVERLAP = 0.008  # of the gap: neighbouring beads overlap by this share rather than merely touch
JUMP_REWEIGHT = 3.0


@dataclass
class Facing:
    """For each bead point and each side (0: +m, 1: -m): what lies across, or -1 for nothing."""
    gap: np.ndarray        # (P, 2) centreline-to-centreline (or -edge) distance
    other: np.ndarray      # (P, 2) index of the facing bead point (segment start), -1 none, -2 edge
    t: np.ndarray          # (P, 2) parameter on the facing segment
    side: np.ndarray       # (P, 3) unit side vector m = n x tangent


def facing(points: list[np.ndarray], normals: list[np.ndarray], boundary: list[np.ndarray],
           reach: float, cone: float = 0.6) -> Facing:
    """Look across every bead point, both sides, up to `reach`."""
    sizes = np.array([len(p) for p in points])
    P = np.vstack(points)
    N = np.vstack(normals)
    curve = np.repeat(np.arange(len(points)), sizes)
    start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    idx_in = np.arange(len(P)) - np.repeat(start, sizes)
    last = np.repeat(sizes - 1, sizes)
    prev = np.where(idx_in > 0, np.arange(len(P)) - 1, np.arange(len(P)))
    nxt = np.where(idx_in < last, np.arange(len(P)) + 1, np.arange(len(P)))
    tangent = P[nxt] - P[prev]
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True).clip(1e-12)
    m = np.cross(N, tangent)
    m /= np.linalg.norm(m, axis=1, keepdims=True).clip(1e-12)
    has_next = idx_in < last   # segment (i, i+1) exists

    B = np.vstack(boundary) if boundary else np.zeros((0, 3))
    allpts = np.vstack([P, B])
    is_edge = np.concatenate([np.zeros(len(P), bool), np.ones(len(B), bool)])
    k = min(32, len(allpts))
    dist, nb = cKDTree(allpts).query(P, k=k, distance_upper_bound=reach, workers=-1)
    valid = np.isfinite(dist)
    nb = np.where(valid, nb, 0)
    own = valid & ~is_edge[nb] & (curve[np.minimum(nb, len(P) - 1)] == curve[:, None])
    delta = allpts[nb] - P[:, None, :]
    along_m = np.einsum("pkj,pj->pk", delta, m)
    length = np.sqrt(np.einsum("pkj,pkj->pk", delta, delta)).clip(1e-12)
    gap = np.full((len(P), 2), np.inf)
    other = np.full((len(P), 2), -1, dtype=np.int64)
    tpar = np.zeros((len(P), 2))
    for s, sign in enumerate((1.0, -1.0)):
        ok = valid & (sign * along_m > cone * length)
        # a point on the same bead counts only when it faces us across, not along, the bead
        ok &= ~own | (np.abs(along_m) > 0.9 * length)
        d = np.where(ok, length, np.inf)
        j = d.argmin(axis=1)
        r = np.arange(len(P))
        hit = np.isfinite(d[r, j])
        q = nb[r, j]
        g = d[r, j]
        edge = hit & is_edge[q]
        gap[edge, s] = g[edge]
        other[edge, s] = -2
        bead = hit & ~is_edge[q]
        # refine on the facing bead: exact distance to its segments on either side of q
        qb = q[bead]
        best_g, best_i, best_t = _refine(P[bead], P, qb, prev[qb], has_next[qb], has_next[prev[qb]] & (prev[qb] != qb))
        gap[bead, s], other[bead, s], tpar[bead, s] = best_g, best_i, best_t
    return Facing(gap, other, tpar, m)


def _refine(p, P, q, q_prev, next_ok, prev_ok):
    """Distance from p to the segments (q, q+1) and (q-1, q); returns (gap, seg start, t)."""
    out_g = np.linalg.norm(P[q] - p, axis=1)
    out_i = q.copy()
    out_t = np.zeros(len(q))
    for a, ok in ((q, next_ok), (q_prev, prev_ok)):
        b = np.minimum(a + 1, len(P) - 1)
        d = P[b] - P[a]
        t = np.clip(np.einsum("ij,ij->i", p - P[a], d) / np.einsum("ij,ij->i", d, d).clip(1e-300), 0, 1)
        g = np.linalg.norm(P[a] + t[:, None] * d - p, axis=1)
        better = ok & (g < out_g)
        out_g[better], out_i[better], out_t[better] = g[better], a[better], t[better]
    return out_g, out_i, out_t


def optimise(points, normals, boundary, w: float, lo: float, hi: float, max_jump: float | None = None,
             x0: np.ndarray | None = None):
    """Widths for every bead point (flattened in curve order) and the facing data used.

    With max_jump, neighbouring beads whose widths still differ by more are pulled together
    harder (their across-rows reweighted) for a few rounds: smoothness wins where it must."""
    reach = 2.0 * hi
    f = facing(points, normals, boundary, reach)
    n = sum(len(p) for p in points)
    rows, cols, vals, rhs, wts, across = [], [], [], [], [], []
    r = 0
    P_idx = np.arange(n)
    for s in range(2):
        g, o, t = f.gap[:, s], f.other[:, s], f.t[:, s]
        edge = o == -2
        # w_p/2 = g
        e = P_idx[edge]
        rows += [r + np.arange(len(e))]; cols += [e]; vals += [np.full(len(e), 0.5)]
        rhs += [g[edge]]; wts += [np.full(len(e), FIT)]
        r += len(e)
        bead = (o >= 0) & (g <= reach)
        b = P_idx[bead]
        qa, qt = o[bead], t[bead]
        qb = np.minimum(qa + 1, n - 1)
        m = len(b)
        base = r + np.arange(m)
        rows += [base, base, base]; cols += [b, qa, qb]
        vals += [np.full(m, 0.5), 0.5 * (1 - qt), 0.5 * qt]
        rhs += [g[bead] * (1 + OVERLAP)]; wts += [np.full(m, FIT)]
        r += m
        base = r + np.arange(m)
        rows += [base, base, base]; cols += [b, qa, qb]
        vals += [np.ones(m), -(1 - qt), -qt]
        rhs += [np.zeros(m)]; wts += [np.full(m, ACROSS)]
        across.append(base)
        r += m
    sizes = np.array([len(p) for p in points])
    start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    nxt_ok = (np.arange(n) - np.repeat(start, sizes)) < np.repeat(sizes - 1, sizes)
    a = P_idx[nxt_ok]
    base = r + np.arange(len(a))
    rows += [base, base]; cols += [a, a + 1]; vals += [np.ones(len(a)), -np.ones(len(a))]
    rhs += [np.zeros(len(a))]; wts += [np.full(len(a), ALONG)]
    r += len(a)
    rows += [r + P_idx]; cols += [P_idx]; vals += [np.ones(n)]; rhs += [np.full(n, w)]; wts += [np.full(n, PRIOR)]
    r += n
    W = np.concatenate(wts)
    A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(r, n))
    b = np.concatenate(rhs)
    across = np.concatenate(across) if across else np.zeros(0, dtype=np.int64)
    # a bead never reaches past the boundary it faces: w_p <= 2 g (but never below lo)
    edge_gap = np.where(f.other == -2, f.gap, np.inf).min(axis=1)
    upper = np.clip(2.0 * edge_gap, lo, hi)
    x = (np.full(n, w) if x0 is None else np.asarray(x0, dtype=np.float64)).clip(lo, upper)
    for _ in range(4 if max_jump else 1):
        x = _bounded_lsq(A, b, W, x, lo, upper)
        if not max_jump or not len(across):
            break
        jump = np.abs(A[across] @ x)
        worse = jump > 0.9 * max_jump
        if not worse.any():
            break
        W[across[worse]] *= JUMP_REWEIGHT
    return np.clip(x, lo, upper), f


def _bounded_lsq(A, b, W, x0, lo, upper):
    """min |W (A x - b)|² with lo <= x <= upper, by clamping and re-solving (an active set)."""
    Aw = sp.diags(W) @ A
    M = (Aw.T @ Aw).tocsr()
    y = Aw.T @ (W * b)
    x = x0.copy()
    free = np.ones(len(x), dtype=bool)
    for _ in range(8):
        x = _solve(M, y, x, free)
        low, high = free & (x < lo), free & (x > upper)
        if not (low.any() or high.any()):
            break
        x[low], x[high] = lo, upper[high]
        free &= ~(low | high)
    return x


def _solve(M, y, x, free):
    """Solve M x = y for the free entries with the others held at their values: fixed rows and
    columns become identity rows (cheap diagonal scalings, no sub-matrix slicing)."""
    if not free.any():
        return x
    keep = sp.diags(free.astype(np.float64))
    fixed = np.where(free, 0.0, x)
    Mf = (keep @ M @ keep + sp.diags((~free).astype(np.float64))).tocsr()
    rhs = np.where(free, y - M @ fixed, x)
    sol = _pcg(Mf, rhs, x, 1.0 / Mf.diagonal().clip(1e-12))
    return np.where(free, sol, x)


def _pcg(M, b, x, inv_diag, rtol: float = 1e-7, maxiter: int = 500):
    """Jacobi-preconditioned conjugate gradients. Written out so the vector products are plain
    element-wise sums: BLAS's threaded dot spins badly when the machine is busy (10x slower)."""
    r = b - M @ x
    z = inv_diag * r
    p = z.copy()
    rz = float(np.sum(r * z))
    stop = rtol * float(np.sqrt(np.sum(b * b)))
    for _ in range(maxiter):
        if np.sqrt(np.sum(r * r)) <= stop:
            break
        q = M @ p
        alpha = rz / float(np.sum(p * q))
        x = x + alpha * p
        r = r - alpha * q
        z = inv_diag * r
        rz_new = float(np.sum(r * z))
        p = z + (rz_new / rz) * p
        rz = rz_new
    return x


def gaps(points, widths_flat, f: Facing, lo: float, hi: float, min_gap: float):
    """Gap-fill beads: runs of bead points whose residual gap on one side exceeds min_gap.

    Returns a list of (centreline points (N,3), widths (N,)) lying midway in each gap."""
    P = np.vstack(points)
    sizes = np.array([len(p) for p in points])
    curve = np.repeat(np.arange(len(points)), sizes)
    out = []
    for s, sign in enumerate((1.0, -1.0)):
        o, g, t = f.other[:, s], f.gap[:, s], f.t[:, s]
        w_other = np.where(o >= 0, (1 - t) * widths_flat[np.maximum(o, 0)] + t * widths_flat[np.minimum(np.maximum(o, 0) + 1, len(P) - 1)], 0.0)
        residual = np.where(o != -1, g - 0.5 * widths_flat - 0.5 * w_other, 0.0)
        # each gap between two beads is seen from both; keep the side of the lower curve index
        o_curve = np.where(o >= 0, curve[np.maximum(o, 0)], -1)
        owner = (o == -2) | (o_curve > curve) | ((o_curve == curve) & (np.maximum(o, 0) > np.arange(len(P))))
        want = (residual > min_gap) & owner
        width = np.clip(residual, lo, hi)
        # midway in a gap between beads; against the boundary, flush with it, never past it
        offset = np.where(o == -2, g - 0.5 * width, 0.5 * widths_flat + 0.5 * residual)
        centre = P + sign * f.side * offset[:, None]
        for run in _runs(want, curve):
            if len(run) >= 2:
                out.append((centre[run], width[run]))
    return out


def _runs(mask, curve):
    idx = np.flatnonzero(mask)
    if not len(idx):
        return []
    breaks = np.flatnonzero((np.diff(idx) != 1) | (np.diff(curve[idx]) != 0)) + 1
    return np.split(idx, breaks)
