"""Continuous contours: the rings of a contour joined into one extrusion where the region allows,
and where that extrusion (its seam) starts.

Ordered nearest first, each ring starts at the point nearest the end of the ring before, a bead
width away. Where the next ring is that near, the ring before stops JOIN_SHORT·w short of its end
and a step runs on the surface across to the next ring, which then runs the other way round (a
U-turn, as a zig-zag's): no retract, no lift, the width changing linearly between the two rings'
(both within the limits) at the same speed, and the bed's rotation winding back and forth rather
than a turn per ring. Adjacent means within JOIN_REACH of the beads' own spacing there (wide beads
lie up to 1.5 w apart); an open piece (a ring a scan's hole broke) joins by its nearer end.

Then each perimeter left on its own that lies next to a joined path somewhere along it is taken in
as an excursion (an island where the region's middle splits, a broken ring): the path steps
across where they come nearest, runs it, and steps back a little further on. Rings round holes
and pieces wholly apart still start paths of their own. A disc region is one extrusion, or a few
where a scan's holes break its rings.
"""
from __future__ import annotations

import numpy as np

from .ordering import ARRAY_KEYS
from .polyline import densify
from .projection import plane_basis

JOIN_SHORT = 0.5   # of w: how much of a ring's end the step across to the next ring replaces
JOIN_REACH = 1.6   # of the beads' spacing (at least w): the next ring's start must be this near the ring's end to join
WIDEST = 1.5       # of w: the widest spacing of adjacent beads (both at the widest width allowed)
SEAM_SMOOTH = 1.0  # mm: the concave seam looks at the boundary's turn over this much arc either side


def join_rings(paths: list[dict], surface, width: float, max_segment: float) -> tuple[list[dict], int]:
    """Paths with consecutive adjacent perimeter rings joined, then every ring left on its own
    that lies next to a joined path somewhere along it (an island where the region's middle
    splits, a ring broken open by a hole in a scan) taken in as an excursion (`_excursions`);
    and how many joins were made. The steps of all joins are dropped onto the surface in one
    batch per phase (a cast builds the ray scene)."""
    groups: list[list[dict]] = []
    for p in paths:
        last = groups[-1][-1] if groups else None
        if (last is not None and last["kind"] == "perimeter" and p["kind"] == "perimeter"
                and len(last["points"]) > 3 and _adjacent(last, p, width)):
            groups[-1].append(p)
        else:
            groups.append([p])
    pieces, steps = [], []   # per group: [ring, step, ring, step, ...]; the steps' ends
    for g in groups:
        seq = [g[0]]
        for b in g[1:]:
            a = seq.pop()
            cut = _cut_short(a, width)
            b = (_turned(b, cut["points"][-1], cut["points"][-1] - cut["points"][-2]) if b["closed"]
                 else _from_end_near(b, cut["points"][-1]))
            steps.append((cut, 0, b))
            seq += [cut, len(steps) - 1, b]
        pieces.append(seq)
    bodies = _steps(steps, surface, max_segment)
    out = []
    for g, seq in zip(groups, pieces):
        if len(g) == 1:
            out.append(g[0])
            continue
        q = _joined(g[0], [bodies[x] if isinstance(x, int) else x for x in seq])
        out.append(q)
    out, more = _excursions(out, surface, width, max_segment)
    return out, len(steps) + more


def _joined(first: dict, parts: list[dict]) -> dict:
    q = dict(first)
    for key in ARRAY_KEYS:
        q[key] = np.concatenate([part[key] for part in parts])
    q["closed"], q["joined"] = False, True
    return q


def _cut_short(a: dict, width: float) -> dict:
    """Path a without its last JOIN_SHORT·w: the step across to what follows replaces it."""
    pts = a["points"]
    back = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts[::-1], axis=0), axis=1))]
    keep = max(len(pts) - int(np.searchsorted(back, JOIN_SHORT * width)), 2)
    return {key: a[key][:keep] for key in ARRAY_KEYS}


def _steps(steps, surface, max_segment: float) -> list[dict]:
    """The step from the end of a to point j of b for each (a, j, b): straight, dropped onto the
    surface, its width, height and speed changing linearly from a's end to b's point."""
    if not steps:
        return []
    ends = [(a["points"][-1], b["points"][j]) for a, j, b in steps]
    lines = [densify(np.vstack([p, q]), max_segment)[1:-1] for p, q in ends]
    t = [np.linalg.norm(l - p, axis=1) / max(np.linalg.norm(q - p), 1e-12) for l, (p, q) in zip(lines, ends)]
    guess = [(1 - ti)[:, None] * a["normals"][-1] + ti[:, None] * b["normals"][j] for ti, (a, j, b) in zip(t, steps)]
    flat = np.vstack(lines) if any(len(l) for l in lines) else np.zeros((0, 3))
    on, normals = flat, flat
    if len(flat):
        on, face, bary = surface.drop_onto(flat, np.vstack(guess), lift=0.2)
        normals = surface.normals_at(face, bary)
    cuts = np.cumsum([len(l) for l in lines])[:-1]
    bodies = []
    for (a, j, b), ti, pts_, nrm in zip(steps, t, np.split(on, cuts), np.split(normals, cuts)):
        bodies.append({"points": pts_, "normals": nrm,
                       "widths": (1 - ti) * a["widths"][-1] + ti * b["widths"][j],
                       "heights": (1 - ti) * a["heights"][-1] + ti * b["heights"][j],
                       "speeds": (1 - ti) * a["speeds"][-1] + ti * b["speeds"][j],
                       "curve": np.full(len(pts_), a["curve"][-1])})
    return bodies


def _excursions(paths: list[dict], surface, width: float, max_segment: float) -> tuple[list[dict], int]:
    """Perimeter rings on their own taken into a perimeter path they lie next to, where they come
    nearest it: the path steps across, runs the ring round (against the path's heading, as a
    join's U-turn does) and steps back a little further on. Where the region's middle splits
    into islands (the torus's last rings, four separate dots) or a scan's hole breaks a ring
    open, each was a path of its own: a retract, a travel and a seam apiece. An open piece
    whose ends are not both next to the path stays on its own."""
    from scipy.spatial import cKDTree
    perimeters = [i for i, p in enumerate(paths) if p["kind"] == "perimeter" and len(p["points"]) > 3]
    trees = {i: cKDTree(paths[i]["points"]) for i in perimeters if paths[i].get("joined")}
    if not trees:
        return paths, 0
    taken: dict[int, list[tuple[int, int, dict]]] = {}
    gone: set[int] = set()
    # the short ones first: a path taken in is not a host, and a host is not taken in
    for i in sorted(perimeters, key=lambda i: len(paths[i]["points"])):
        b = paths[i]
        ends = slice(None) if b["closed"] else [0, -1]
        best = None
        for h, tree in trees.items():
            if h == i or h in gone:
                continue
            d, near = tree.query(b["points"][ends])
            k = int(np.argmin(d))
            kb = int(np.arange(len(b["points"]))[ends][k])
            spacing = 0.5 * (float(b["widths"][kb]) + float(paths[h]["widths"][near[k]]))
            if d[k] <= JOIN_REACH * max(width, spacing) and (best is None or d[k] < best[0]):
                best = (float(d[k]), h, int(near[k]))
        if best is None or i in taken:
            continue
        _, h, at = best
        n = len(paths[h]["points"])
        at = min(at, n - 3)
        if at < 1:
            continue
        host_pts = paths[h]["points"]
        if b["closed"]:
            ring = _turned(b, host_pts[at], host_pts[at + 1] - host_pts[at])
        else:
            ring = _from_end_near(b, host_pts[at])
        taken.setdefault(h, []).append((at, i, ring))
        gone.add(i)
    if not taken:
        return paths, 0
    steps, gone = [], set()
    for h, visits in taken.items():
        p = paths[h]
        n = len(p["points"])
        visits.sort(key=lambda x: x[0])
        tree = trees[h]
        arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p["points"], axis=0), axis=1))]
        cursor, seq = 0, []
        for at, i, ring in visits:
            if at < cursor + 1:
                continue
            cut = _cut_short({key: ring[key][:-1] for key in ARRAY_KEYS}, width) if ring["closed"] else ring
            back = int(tree.query(cut["points"][-1])[1])
            back = min(max(back, at + 1), n - 1)
            if np.linalg.norm(p["points"][back] - cut["points"][-1]) > JOIN_REACH * WIDEST * width:
                continue   # an open piece whose far end lies away from the path: a path of its own
            if arc[back] - arc[at] > JOIN_REACH * WIDEST * width:
                # the path resumes at `back`, so all of it between is left unprinted: a piece
                # whose ends lie next to the path far apart along it (the wedge's inner joined
                # rings, ending at its tip) stays a path of its own (taking it in lost 18 % of
                # the wedge's coverage, the outer rings' run beside it)
                continue
            before = {key: p[key][cursor:at + 1] for key in ARRAY_KEYS}
            seq += [before, len(steps), cut, len(steps) + 1]
            steps += [(before, 0, cut), (cut, back, p)]
            cursor = back
            gone.add(i)
        seq.append({key: p[key][cursor:] for key in ARRAY_KEYS})
        taken[h] = seq
    bodies = _steps(steps, surface, max_segment)
    out = []
    for idx, p in enumerate(paths):
        if idx in gone:
            continue
        if idx in taken:
            p = _joined(p, [bodies[x] if isinstance(x, int) else x for x in taken[idx]])
        out.append(p)
    return out, len(steps)


def _adjacent(a: dict, b: dict, width: float) -> bool:
    """Whether ring b lies next to ring a's end: within JOIN_REACH of the beads' own spacing
    there (half of each one's width), not of the nominal width's. Where the widths were made
    wide to fill a region's last rings (a crease, a narrowing) adjacent rings lie up to 1.5 w
    apart, and a reach of 1.6 w left them as paths of their own, each with a retract and a seam."""
    ends = slice(None) if b["closed"] else [0, -1]   # an open piece (a ring a hole broke) starts at an end
    d = np.linalg.norm(b["points"][ends] - a["points"][-1], axis=1)
    j = int(np.arange(len(b["points"]))[ends][int(np.argmin(d))])
    d = d.min()
    spacing = 0.5 * (float(a["widths"][-1]) + float(b["widths"][j]))
    return bool(d <= JOIN_REACH * max(width, spacing))


def _from_end_near(b: dict, near: np.ndarray) -> dict:
    """Open path b run from whichever of its ends lies nearer `near`."""
    if np.linalg.norm(b["points"][0] - near) <= np.linalg.norm(b["points"][-1] - near):
        return b
    return {key: (v[::-1] if key in ARRAY_KEYS else v) for key, v in b.items()}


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
