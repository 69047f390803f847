"""Continuous contours: the rings of a contour joined into one extrusion where the region allows,
and where that extrusion (its seam) starts.

Ordered nearest first, each ring starts at the point nearest the end of the ring before, a bead
width away. Where the next ring is that near, the ring before stops JOIN_SHORT·w short of its end
and a step runs on the surface across to the next ring, which then runs the other way round (a
U-turn, as a zig-zag's): no retract, no lift, the width changing linearly between the two rings'
(both within the limits) at the same speed, and the bed's rotation winding back and forth rather
than a turn per ring. Rings that are not adjacent (round holes, where a region splits) start paths of their
own. A region without holes is one extrusion.
"""
from __future__ import annotations

import numpy as np

from .ordering import ARRAY_KEYS
from .polyline import densify
from .projection import plane_basis

JOIN_SHORT = 0.5   # of w: how much of a ring's end the step across to the next ring replaces
JOIN_REACH = 1.6   # of w: the next ring's start must be this near the ring's end to join
SEAM_SMOOTH = 1.0  # mm: the concave seam looks at the boundary's turn over this much arc either side


def join_rings(paths: list[dict], surface, width: float, max_segment: float) -> tuple[list[dict], int]:
    """Paths with consecutive adjacent perimeter rings joined; and how many joins were made. The
    steps of all joins are dropped onto the surface in one batch (a cast builds the ray scene)."""
    groups: list[list[dict]] = []
    for p in paths:
        last = groups[-1][-1] if groups else None
        if (last is not None and last["kind"] == "perimeter" and p["kind"] == "perimeter" and p["closed"]
                and last["closed"] and len(last["points"]) > 3
                and np.linalg.norm(p["points"] - groups[-1][-1]["points"][-1], axis=1).min() <= JOIN_REACH * width):
            groups[-1].append(p)
        else:
            groups.append([p])
    pieces, steps = [], []   # per group: [ring, step, ring, step, ...]; the steps' raw points
    for g in groups:
        seq = [g[0]]
        for b in g[1:]:
            a = seq.pop()
            pts = a["points"]
            back = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts[::-1], axis=0), axis=1))]
            keep = max(len(pts) - int(np.searchsorted(back, JOIN_SHORT * width)), 2)   # of ring a
            b = _turned(b, pts[keep - 1], pts[keep - 1] - pts[keep - 2])
            cut = {key: a[key][:keep] for key in ARRAY_KEYS}
            line = densify(np.vstack([pts[keep - 1], b["points"][0]]), max_segment)[1:-1]
            steps.append((cut, b, line))
            seq += [cut, len(steps) - 1, b]
        pieces.append(seq)
    if steps:
        lines = [st[2] for st in steps]
        t = [np.linalg.norm(l - st[0]["points"][-1], axis=1)
             / max(np.linalg.norm(st[1]["points"][0] - st[0]["points"][-1]), 1e-12) for l, st in zip(lines, steps)]
        guess = [(1 - ti)[:, None] * st[0]["normals"][-1] + ti[:, None] * st[1]["normals"][0] for ti, st in zip(t, steps)]
        flat = np.vstack(lines) if any(len(l) for l in lines) else np.zeros((0, 3))
        if len(flat):
            on, face, bary = surface.drop_onto(flat, np.vstack(guess), lift=0.2)
            normals = surface.normals_at(face, bary)
        cuts = np.cumsum([len(l) for l in lines])[:-1]
        bodies = []
        for (a, b, _), ti, pts_, nrm in zip(steps, t, np.split(on if len(flat) else flat, cuts),
                                            np.split(normals if len(flat) else flat, cuts)):
            bodies.append({"points": pts_, "normals": nrm,
                           "widths": (1 - ti) * a["widths"][-1] + ti * b["widths"][0],
                           "heights": (1 - ti) * a["heights"][-1] + ti * b["heights"][0],
                           "speeds": (1 - ti) * a["speeds"][-1] + ti * b["speeds"][0],
                           "curve": np.full(len(pts_), a["curve"][-1])})
    out = []
    for g, seq in zip(groups, pieces):
        if len(g) == 1:
            out.append(g[0])
            continue
        parts = [bodies[x] if isinstance(x, int) else x for x in seq]
        q = dict(g[0])
        for key in ARRAY_KEYS:
            q[key] = np.concatenate([part[key] for part in parts])
        q["closed"], q["joined"] = False, True
        out.append(q)
    return out, len(steps)


def _turned(ring: dict, near: np.ndarray, heading: np.ndarray) -> dict:
    """A closed ring started at its point nearest `near`, running against `heading`: rings joined
    turn back in turn (as a zig-zag does), so the bed's rotary axis winds one turn forward, one
    back, instead of a turn per ring (more turns than a bounded axis has)."""
    body = {key: ring[key][:-1] for key in ARRAY_KEYS}
    j = int(np.argmin(np.einsum("ij,ij->i", body["points"] - near, body["points"] - near)))
    step = body["points"][(j + 1) % len(body["points"])] - body["points"][j]
    flip = step @ heading > 0
    q = dict(ring)
    for key, a in body.items():
        a = np.roll(a, -j, axis=0)
        if flip:
            a = np.concatenate([a[:1], a[1:][::-1]])
        q[key] = np.concatenate([a, a[:1]])
    return q


def seam_point(paths: list[dict], seam: str, direction: np.ndarray) -> np.ndarray | None:
    """Where the contour starts: None (nearest the nozzle) or a point of the outermost ring, the
    first laid: on the line from the region's centre along the plane's first axis (aligned, the
    same for every layer), or at the boundary ring's sharpest concave turn (hidden there)."""
    rings = [p for p in paths if p["kind"] == "perimeter" and p["closed"]]
    if seam == "nearest" or not rings:
        return None
    outer = rings[int(np.argmin([p["curve"][0] for p in rings]))]["points"][:-1]
    centre = outer.mean(axis=0)
    e1, _ = plane_basis(direction)
    off = outer - centre
    aligned = outer[int(np.argmax(off @ e1 / np.linalg.norm(off, axis=1).clip(1e-12)))]   # on the ray along e1
    if seam == "aligned":
        return aligned
    normals = rings[int(np.argmin([p["curve"][0] for p in rings]))]["normals"][:-1]
    turn = _turning(outer, normals)
    if (turn < 0).any():
        return outer[int(np.argmin(turn))]
    return aligned   # a convex region has no concave place to hide the seam in


def _turning(ring: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Signed turning of a closed ring at each point over ±SEAM_SMOOTH mm of arc, positive where it
    turns towards its inside (convex), negative away from it (concave)."""
    step = np.linalg.norm(np.roll(ring, -1, axis=0) - ring, axis=1)
    k = max(1, int(np.ceil(SEAM_SMOOTH / max(np.median(step), 1e-9))))
    before, after = ring - np.roll(ring, k, axis=0), np.roll(ring, -k, axis=0) - ring
    turn = np.einsum("ij,ij->i", np.cross(before, after), normals)
    return turn * np.sign(turn.sum() or 1.0)   # the ring turns towards its inside overall
