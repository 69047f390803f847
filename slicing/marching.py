"""Iso-lines of a vertex field on a triangle mesh (marching triangles), chained into polylines.

Each face the level crosses gives one segment between two edge points; segments are oriented
the same way round every face (the side above the level on their left), so chaining is a
lookup of the segment that starts where this one ends. Vectorised but for the final walk.
"""
from __future__ import annotations

import numpy as np


def iso_lines(vertices: np.ndarray, triangles: np.ndarray, field: np.ndarray, level: float):
    """[(points (N,3), a (N,), b (N,), t (N,), closed)], each point at parameter t on edge a-b."""
    D = field[triangles]
    above = D >= level
    count = above.sum(axis=1)
    crossing = np.flatnonzero((count == 1) | (count == 2))
    if not len(crossing):
        return []
    tri, A = triangles[crossing], above[crossing]
    # the odd vertex: the one alone on its side of the level
    lone_above = count[crossing] == 1
    odd = np.where(lone_above, A.argmax(axis=1), (~A).argmax(axis=1))
    r = np.arange(len(crossing))
    v_odd, v_next, v_prev = tri[r, odd], tri[r, (odd + 1) % 3], tri[r, (odd + 2) % 3]
    # enter across (prev, odd), leave across (odd, next) when the odd vertex is above; else reverse
    e_in = np.where(lone_above[:, None], np.stack([v_prev, v_odd], 1), np.stack([v_odd, v_next], 1))
    e_out = np.where(lone_above[:, None], np.stack([v_odd, v_next], 1), np.stack([v_prev, v_odd], 1))
    n = len(vertices)
    key_in = np.minimum(e_in[:, 0], e_in[:, 1]) * n + np.maximum(e_in[:, 0], e_in[:, 1])
    key_out = np.minimum(e_out[:, 0], e_out[:, 1]) * n + np.maximum(e_out[:, 0], e_out[:, 1])
    order = np.argsort(key_in)
    pos = np.searchsorted(key_in[order], key_out).clip(0, len(order) - 1)
    nxt = np.where(key_in[order][pos] == key_out, order[pos], -1)
    has_prev = np.zeros(len(crossing), dtype=bool)
    has_prev[nxt[nxt >= 0]] = True
    chains = _walk(nxt.tolist(), np.flatnonzero(~has_prev).tolist(), len(crossing))
    out = []
    lo_v, hi_v = np.minimum(e_in[:, 0], e_in[:, 1]), np.maximum(e_in[:, 0], e_in[:, 1])
    lo_o, hi_o = np.minimum(e_out[:, 0], e_out[:, 1]), np.maximum(e_out[:, 0], e_out[:, 1])
    for segs, closed in chains:
        segs = np.asarray(segs)
        a = np.concatenate([lo_v[segs], lo_o[segs[-1:]]])
        b = np.concatenate([hi_v[segs], hi_o[segs[-1:]]])
        fa, fb = field[a], field[b]
        t = np.clip((level - fa) / np.where(fb == fa, 1.0, fb - fa), 0.0, 1.0)
        pts = (1 - t)[:, None] * vertices[a] + t[:, None] * vertices[b]
        out.append((pts, a, b, t, closed))
    return out


def _walk(nxt: list, starts: list, n: int):
    """Chains of segment indices: open ones from their starts, then the remaining cycles."""
    seen = bytearray(n)
    chains = []
    for s in starts:
        chain = []
        while s >= 0 and not seen[s]:
            seen[s] = 1
            chain.append(s)
            s = nxt[s]
        chains.append((chain, False))
    for s0 in range(n):
        if seen[s0]:
            continue
        chain, s = [], s0
        while s >= 0 and not seen[s]:
            seen[s] = 1
            chain.append(s)
            s = nxt[s]
        chains.append((chain, True))
    return chains
