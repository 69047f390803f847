"""Print order: perimeters first (outside in), then the rest, each next path the nearest one.

Closed loops may start anywhere, so each is rotated to begin at the point nearest the nozzle;
open paths may run either way.
"""
from __future__ import annotations

import numpy as np

GROUPS = ("perimeter", "infill", "gapfill")


def order_paths(paths: list[dict], start: np.ndarray | None = None) -> list[dict]:
    """paths: dicts with 'kind', 'closed' and per-point arrays under ARRAY_KEYS."""
    out = []
    here = start
    for group in GROUPS:
        todo = [p for p in paths if p["kind"] == group]
        while todo:
            if here is None:
                pick, at, flip = 0, 0, False
            else:
                pick, at, flip = _nearest(todo, here)
            p = _start_at(todo.pop(pick), at, flip)
            out.append(p)
            here = p["points"][-1]
    return out


ARRAY_KEYS = ("points", "normals", "widths", "heights", "speeds", "curve")


def _nearest(todo, here):
    best = (np.inf, 0, 0, False)
    for i, p in enumerate(todo):
        pts = p["points"]
        if p["closed"]:
            d = np.einsum("ij,ij->i", pts - here, pts - here)
            j = int(d.argmin())
            cand = (d[j], i, j, False)
        else:
            d0, d1 = np.sum((pts[0] - here) ** 2), np.sum((pts[-1] - here) ** 2)
            cand = (d0, i, 0, False) if d0 <= d1 else (d1, i, 0, True)
        if cand[0] < best[0]:
            best = cand
    return best[1], best[2], best[3]


def _start_at(p: dict, at: int, flip: bool) -> dict:
    q = dict(p)
    for key in ARRAY_KEYS:
        a = p[key]
        if p["closed"] and at:
            body = a[:-1]
            a = np.concatenate([np.roll(body, -at, axis=0), np.roll(body, -at, axis=0)[:1]])
        elif flip:
            a = a[::-1]
        q[key] = a
    return q
