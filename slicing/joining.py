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
    """Paths with consecutive adjacent perimeter rings joined; and how many joins were made."""
    out, joins = [], 0
    for p in paths:
        prev = out[-1] if out else None
        if (prev is not None and prev["kind"] == "perimeter" and p["kind"] == "perimeter" and p["closed"]
                and (prev["closed"] or prev.get("joined")) and len(prev["points"]) > 3
                and np.linalg.norm(p["points"] - prev["points"][-1], axis=1).min() <= JOIN_REACH * width):
            out[-1] = _join(prev, p, surface, width, max_segment)
            joins += 1
        else:
            out.append(p)
    return out, joins


def _join(a: dict, b: dict, surface, width: float, max_segment: float) -> dict:
    pts = a["points"]
    back = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts[::-1], axis=0), axis=1))]
    keep = len(pts) - int(np.searchsorted(back, JOIN_SHORT * width))   # points kept of ring a
    keep = max(keep, 2)
    b = _turned(b, pts[keep - 1], pts[keep - 1] - pts[keep - 2])
    start, end = pts[keep - 1], b["points"][0]
    line = densify(np.vstack([start, end]), max_segment)[1:-1]
    body = {}
    if len(line):
        t = np.linalg.norm(line - start, axis=1) / max(np.linalg.norm(end - start), 1e-12)
        n0, n1 = a["normals"][keep - 1], b["normals"][0]
        guess = (1 - t)[:, None] * n0 + t[:, None] * n1
        on, face, bary = surface.drop_onto(line, guess, lift=0.2)
        body = {"points": on, "normals": surface.normals_at(face, bary),
                "widths": (1 - t) * a["widths"][keep - 1] + t * b["widths"][0],
                "heights": (1 - t) * a["heights"][keep - 1] + t * b["heights"][0],
                "speeds": (1 - t) * a["speeds"][keep - 1] + t * b["speeds"][0],
                "curve": np.full(len(on), a["curve"][keep - 1])}
    q = dict(a)
    for key in ARRAY_KEYS:
        q[key] = np.concatenate([a[key][:keep], *([body[key]] if body else []), b[key]])
    q["closed"], q["joined"] = False, True
    return q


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
