"""Checks of boundary loops on the surface itself (no projection): loops that cross themselves
or each other. Loops are polylines of surface points; two of their chords cross when, seen in
the surface's tangent plane where they meet, they intersect."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .errors import SliceInputError
from .io import loop_name


def check_crossings(surface, loops: list[np.ndarray], what: str = "boundary") -> None:
    a = np.vstack(loops)
    b = np.vstack([np.roll(l, -1, axis=0) for l in loops])
    loop_id = np.concatenate([np.full(len(l), k) for k, l in enumerate(loops)])
    index = np.concatenate([np.arange(len(l)) for l in loops])
    size = np.array([len(l) for l in loops])[loop_id]
    mid = 0.5 * (a + b)
    half = 0.5 * np.linalg.norm(b - a, axis=1)
    pairs = cKDTree(mid).query_pairs(2 * half.max() + 1e-9, output_type="ndarray")
    if not len(pairs):
        return
    i, j = pairs[:, 0], pairs[:, 1]
    same = loop_id[i] == loop_id[j]
    gap = np.abs(index[i] - index[j])
    adjacent = same & ((gap == 1) | (gap == size[i] - 1))
    near = np.linalg.norm(mid[i] - mid[j], axis=1) <= half[i] + half[j] + 1e-9
    i, j = i[~adjacent & near], j[~adjacent & near]
    if not len(i):
        return
    _, _, face, bary = surface.snap(0.5 * (mid[i] + mid[j]), 0.1)
    n = surface.normals_at(face, bary)
    e1 = np.cross(n, np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(n, e1)

    def flat(p):
        return np.stack([np.einsum("ij,ij->i", p, e1), np.einsum("ij,ij->i", p, e2)], 1)

    p, r = flat(a[i]), flat(b[i] - a[i])
    q, s = flat(a[j]), flat(b[j] - a[j])
    rxs = r[:, 0] * s[:, 1] - r[:, 1] * s[:, 0]
    qp = q - p
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qp[:, 0] * s[:, 1] - qp[:, 1] * s[:, 0]) / rxs
        u = (qp[:, 0] * r[:, 1] - qp[:, 1] * r[:, 0]) / rxs
    hit = (t > 1e-9) & (t < 1 - 1e-9) & (u > 1e-9) & (u < 1 - 1e-9)
    if not hit.any():
        return
    k = np.flatnonzero(hit)[0]
    li, lj, si, sj = loop_id[i[k]], loop_id[j[k]], index[i[k]], index[j[k]]
    if li == lj:
        n_l = len(loops[li])
        raise SliceInputError(f"{what}: {loop_name(li)} crosses itself (edge {si}-{(si + 1) % n_l} crosses "
                              f"edge {sj}-{(sj + 1) % n_l})")
    if li == 0 or lj == 0:
        hole = lj if li == 0 else li
        raise SliceInputError(f"{what}: {loop_name(hole)} crosses the outer loop, so it is not inside it")
    raise SliceInputError(f"{what}: {loop_name(li)} and {loop_name(lj)} overlap (their edges cross)")
