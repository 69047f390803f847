"""Global extrusion-width optimisation, and gap fill where widths alone cannot close a gap.

Every bead point looks sideways, across the bead, on both sides (in the surface's tangent plane,
``facing``) and finds what faces it there: another bead (its centreline and width there) or the
boundary. All widths are then chosen together by sparse least squares (``lsq``):

    beads facing each other:  w_p/2 + w_q/2 = g(1+ε) (touch, overlapping by a hair, not gapping)
    a bead facing the edge:   w_p/2 = g              (fill to the boundary, spill nothing)
    along a bead:             w_p = w_p+1            (smooth)
    across to the neighbour:  w_p = w_q              (no wide/thin alternation; weak)
    prior:                    w_p = w                (weak)

bounded to [lo, hi] by clamping and re-solving the free ones (an active set). Where beads are
not evenly spaced (a ring facing itself, fronts from different boundaries meeting) widths alone
leave slivers or doubles, so there the beads may also shift sideways, and space is shared out
as well as width (what variable-width engines do by moving and re-counting beads). Where a gap
is still wider than the beads can close, a `gapfill` bead is laid along its middle. Last, the
limit on the width jump between facing beads is made exact by lowering the wider one.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .facing import Along, Facing, coincident, facing, facing_pairs, has_next
from .lsq import bounded_lsq

FIT, ALONG, ACROSS, PRIOR, TIE = 1.0, 0.5, 0.6, 0.05, 10.0
OVERLAP = 0.008  # of the gap: neighbouring beads overlap by this share rather than merely touch
JUMP_REWEIGHT = GAP_REWEIGHT = 3.0
ROUNDS = 5
PRIOR_SHIFT = 0.5  # shifts are a last resort: stiffer than widths, so they stay local
UNEVEN, ZONE = 0.03, 3.0  # shifts are free within ZONE·w of spacing off nominal by UNEVEN·w


def optimise(points, normals, boundary, w: float, lo: float, hi: float, max_jump: float | None = None,
             x0: np.ndarray | None = None, move: float = 0.0, along: Along | None = None,
             before: Facing | None = None, floor: np.ndarray | None = None):
    """Widths for every bead point (flattened in curve order), sideways offsets, and the facing
    data used.

    With move > 0 every bead point may also shift across its bead (along its side vector, in the
    tangent plane) by up to `move`, so beads can share out space as well as width: where a ring
    faces itself or fronts meet, the innermost beads spread or close up instead of leaving a
    sliver or doubling. Points facing the boundary stay put (they hold the edge).

    Gaps are worse than overlaps (a hairline gap shows, a hairline overlap does not), so rows
    left with a gap are reweighted for a few rounds; with max_jump, so are neighbouring beads
    whose widths still differ by more than it: smoothness wins where it must. `along` says which
    points are one bead round a corner (facing.Along), so a zig-zag line does not squeeze its
    own connector. `before`: the facing of an earlier solve of the same curves, some laid
    again since (facing.facing keeps what did not change)."""
    reach = 2.0 * hi
    f = facing(points, normals, boundary, reach, along=along, before=before)
    P = np.vstack(points)
    n = len(P)
    sizes = np.array([len(p) for p in points])
    nxt_ok = has_next(sizes)
    ti, tj = coincident(P)
    free = np.zeros(0, dtype=np.int64)
    if move > 0:
        # a point facing the boundary holds still: it holds the edge; and beads evenly spaced
        # (most of them) have nothing to share out, so only those near uneven spacing move
        held = np.where((f.other == -2).any(axis=1), 0.0, move * _freedom(P, f, w, reach))
        # a joint between two curves holds still too: each would shift it its own way
        curve = np.repeat(np.arange(len(points)), sizes)
        joint = curve[ti] != curve[tj]
        held[ti[joint]] = held[tj[joint]] = 0.0
        free = np.flatnonzero(held > 0)
    # shift unknowns only for the points free to move, after the widths: column scol[i]
    # (a point held still points at a column with a zero coefficient)
    cols_n = n + len(free)
    scol = np.full(n, n)
    scol[free] = n + np.arange(len(free))
    moving = np.zeros(n, dtype=bool)
    moving[free] = True
    rows, cols, vals, rhs, wts, across, fits = [], [], [], [], [], [], []
    r = 0
    P_idx = np.arange(n)

    def add(row_cols, row_vals, b, weight):
        nonlocal r
        m = len(b)
        base = r + np.arange(m)
        for c, v in zip(row_cols, row_vals):
            rows.append(base)
            cols.append(c)
            vals.append(np.broadcast_to(v, (m,)).astype(np.float64))
        rhs.append(b)
        wts.append(np.full(m, weight))
        r += m
        return base

    def shift_pairs(i, j):
        """Rows s_i = s_j where either moves (the held one counts as 0)."""
        k = moving[i] | moving[j]
        i, j = i[k], j[k]
        add([scol[i], scol[j]], [moving[i] * 1.0, moving[j] * -1.0], np.zeros(len(i)), ALONG)

    for s in range(2):
        g, o, t = f.gap[:, s], f.other[:, s], f.t[:, s]
        edge = o == -2
        e = P_idx[edge]
        fits.append(add([e], [0.5], g[edge], FIT))
        bead = (o >= 0) & (g <= reach)
        b = P_idx[bead]
        qa, qt = o[bead], t[bead]
        qb = np.minimum(qa + 1, n - 1)
        fit_cols, fit_vals = [b, qa, qb], [0.5, 0.5 * (1 - qt), 0.5 * qt]
        if len(free):
            # the gap after the shifts, to first order: g + e·(shift of q*) - e·(shift of p)
            q_star = (1 - qt)[:, None] * P[qa] + qt[:, None] * P[qb]
            e_dir = (q_star - P[b]) / g[bead, None].clip(1e-12)
            for i, coef in ((b, 1.0), (qa, -(1 - qt)), (qb, -qt)):
                fit_cols.append(scol[i])
                fit_vals.append(moving[i] * coef * np.einsum("ij,ij->i", e_dir, f.side[i]))
        fits.append(add(fit_cols, fit_vals, g[bead] * (1 + OVERLAP), FIT))
        across.append(add([b, qa, qb], [1.0, -(1 - qt), -qt], np.zeros(len(b)), ACROSS))
    a = P_idx[nxt_ok]
    add([a, a + 1], [1.0, -1.0], np.zeros(len(a)), ALONG)
    add([P_idx], [1.0], np.full(n, w), PRIOR)
    add([ti, tj], [1.0, -1.0], np.zeros(len(ti)), TIE)
    if len(free):
        shift_pairs(a, a + 1)
        add([scol[free]], [1.0], np.zeros(len(free)), PRIOR_SHIFT)
        shift_pairs(ti, tj)
    W = np.concatenate(wts)
    A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(r, cols_n))
    b = np.concatenate(rhs)
    across = np.concatenate(across)
    fits = np.concatenate(fits)
    # a bead never reaches past the boundary it faces: w_p <= 2 g (but never below lo)
    edge_gap = np.where(f.other == -2, f.gap, np.inf).min(axis=1)
    upper = np.concatenate([np.clip(2.0 * edge_gap, lo, hi), held[free] if len(free) else []])
    least = np.full(n, lo) if floor is None else np.minimum(np.maximum(floor, lo), upper[:n])
    lower = np.concatenate([least, -held[free] if len(free) else []])
    x = np.zeros(cols_n)
    x[:n] = w if x0 is None else np.asarray(x0, dtype=np.float64)
    x = x.clip(lower, upper)
    tol = 1e-3 * w
    pairs = (free, n + np.arange(len(free))) if len(free) else None
    for _ in range(1 if move > 0 else ROUNDS):
        x = bounded_lsq(A, b, W, x, lower, upper, pairs)
        gap_rows = fits[(A[fits] @ x - b[fits]) < -tol]
        jump_rows = across[np.abs(A[across] @ x) > 0.9 * max_jump] if max_jump else across[:0]
        if not len(gap_rows) and not len(jump_rows):
            break
        W[gap_rows] *= GAP_REWEIGHT
        W[jump_rows] *= JUMP_REWEIGHT
    x = np.clip(x, lower, upper)
    widths_ = x[:n]
    shift = np.zeros(n)
    shift[free] = x[n:]
    for v in (widths_, shift):
        if len(ti):
            v[ti] = v[tj] = 0.5 * (v[ti] + v[tj])   # one point, one value
    return widths_, shift, f


def _freedom(P, f: Facing, w: float, reach: float) -> np.ndarray:
    """How far each point may shift, as a share of the most: 1 where a neighbour (or the edge)
    is off the nominal spacing by 2·UNEVEN·w or more, fading to 0 at UNEVEN·w and ZONE·w away.
    Continuous, so nearly equal inputs give nearly equal tool-paths."""
    nominal = np.where(f.other == -2, 0.5 * w, w)
    dev = np.where((f.other != -1) & (f.gap <= reach), np.abs(f.gap - nominal), 0.0).max(axis=1)
    strength = np.clip(dev / (UNEVEN * w) - 1.0, 0.0, 1.0)
    out = strength.copy()
    seeds = np.flatnonzero(strength > 0)
    if len(seeds):
        radius = ZONE * w
        near = cKDTree(P[seeds]).sparse_distance_matrix(cKDTree(P), radius, output_type="coo_matrix")
        np.maximum.at(out, near.col, strength[seeds][near.row] * (1.0 - near.data / radius))
    return out


def limit_jumps(points, normals, widths_flat, max_jump: float, hi: float, rate: float,
                sweeps: int = 400) -> np.ndarray:
    """Widths no more than max_jump apart from the bead facing them, and changing along a bead
    by no more than `rate` per mm travelled (an extruder cannot change its flow in a step), by
    lowering (never raising: that could spill past the boundary or over a neighbour) the wider
    side until none is."""
    p, qa, qb, t = facing_pairs(points, normals, hi)
    W = np.array(widths_flat, dtype=np.float64)
    P = np.vstack(points)
    ti, tj = coincident(P)
    a = np.flatnonzero(has_next(np.array([len(q) for q in points])))   # segments (a, a+1) within a bead
    step = rate * np.linalg.norm(P[a + 1] - P[a], axis=1) * (1 - 1e-6)
    J = max_jump * (1 - 1e-6)
    lower_p, lower_a, lower_b = _min_into(p), _min_into(qa[t < 1]), _min_into(qb[t > 0])
    for _ in range(sweeps):
        before = W.copy()
        lower_p(W, (1 - t) * W[qa] + t * W[qb] + J)
        cap = W[p] + J
        lower_a(W, cap[t < 1])
        lower_b(W, cap[t > 0])
        W[ti] = W[tj] = np.minimum(W[ti], W[tj])
        W[a] = np.minimum(W[a], W[a + 1] + step)
        W[a + 1] = np.minimum(W[a + 1], W[a] + step)
        if np.array_equal(W, before):
            break
    return W


def _min_into(index: np.ndarray):
    """np.minimum.at(W, index, values) as a function of (W, values), the grouping by index
    sorted once: the jump limit runs it three times a sweep, for up to 400 sweeps."""
    if not len(index):
        return lambda W, values: None
    order = np.argsort(index, kind="stable")
    sorted_index = index[order]
    starts = np.flatnonzero(np.r_[True, sorted_index[1:] != sorted_index[:-1]])
    targets = sorted_index[starts]

    def lower(W, values):
        W[targets] = np.minimum(W[targets], np.minimum.reduceat(values[order], starts))
    return lower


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
