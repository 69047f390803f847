"""The `geodesic` strategy: plan on the surface itself, with no projection error.

Contour beads are iso-lines of the geodesic distance from all boundary loops (holes included) at
(k + ½)·w. Zig-zag beads are iso-lines of the signed geodesic distance from a reference curve
across the region (the surface's section by the plane through the region's centre along the
requested angle), kept where the boundary distance exceeds N·w + w/2, and joined alternately at
their ends by connectors that follow that iso-line of the boundary distance, so they lie on the
surface and abut the last perimeter. Every iso-line is a geodesic parallel, so neighbouring beads
are w apart on the surface at any slope.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import patterns, vec3
from .errors import SliceInputError
from .patterns import Curve, Pattern
from .polyline import densify, simplify
from .projection import plane_basis
from .surface import Surface
from .surface_region import NEAR_EXACT, SurfaceRegion, build as build_region


EDGE_INSET = 0.15  # of w: the outermost zig-zag lines sit this far inside the core's edge
EXTENT_TRIM = 0.01  # share of the core's edge, at either end across the lines, left out of its extent
LINE_OVERLAP = 0.15  # of w: zig-zag lines reach this far into the last perimeter
# A joined line end (a U-turn's corner) leaves a notch on its far side from the connector, between
# its round end, the next line's and the perimeter; on a slanting line, the side where the line
# meets the perimeter at an obtuse angle, a large one. So the line runs on from its end to a tip
# on the edge the connectors walk (CONNECTOR_OVERLAP deep), moved along it away from the connector
# by TIP_SHIFT (plus TIP_SHIFT_SLANT times the sine of the angle the line meets the edge's normal
# at, over its last TIP_HEADING, towards that obtuse side; 0 to TIP_SHIFT_MAX): the round end then
# covers the notch, and the connector leaves from the tip at its own depth, back along its edge.
# Cheaper than reaching deeper, which doubles the perimeter under the whole end and also under
# the connector's side, where nothing is bare. (A tip at the line's depth made the way back a
# slope out of the perimeter, doubling it; a tip at the connectors' depth that the line's last
# w/2 bent to cost its end the reach into the perimeter, where the notch is.)
TIP_SHIFT, TIP_SHIFT_SLANT, TIP_SHIFT_MAX = 0.05, 0.45, 0.3   # of w
TIP_HEADING = 0.5    # of w
# The way back from the tip runs through the edge's points it passes, kept only where a chord
# would leave the edge by more than TIP_CHORD·w (Douglas-Peucker): the connector stays on its
# edge, and no segment of microns is left beside the tip's corners, where widths change fastest:
# such a move the platter's rotation alone makes (a rotary bed rolls the part under the nozzle),
# each one a stop on Klipper that its joining of such moves (kinematics/rotation_only.py) cannot
# remove at a corner. With every edge point kept, 94 of the buzzer skin's 462 such moves stayed.
TIP_CHORD = 4e-4     # of w
CONNECTOR_OVERLAP = 0.05  # of w: ... and the connectors running along it this far
BRIDGE = 0.25     # of w: a zig-zag line dipping out of the core by less than this is not cut


@dataclass
class SurfacePlan:
    pattern: Pattern
    points: list[np.ndarray]
    normals: list[np.ndarray]
    region: SurfaceRegion
    direction: np.ndarray
    nominal_width: float          # the spacing the beads were laid at


def plan(surface: Surface, loops: list[np.ndarray], settings) -> SurfacePlan:
    region = build_region(surface, loops)
    w = settings.width
    if region.distance.max() < 0.5 * w:
        raise SliceInputError(f"region too small for one bead: the boundary's inner distance reaches only "
                              f"{max(region.distance.max(), 0):.3g} mm, less than half the width {w} mm")
    pattern = Pattern([Curve(np.vstack([s, s[:1]]), True, "boundary") for s in region.samples], [])
    d = _mean_normal(region)
    if settings.pattern == "contour":
        lay_rings(pattern, region, w, None)
        nominal = ring_spacing(region.distance.max(), w)
    else:
        nominal = lay_zigzag(pattern, region, w, settings.angle, settings.perimeters, d,
                             square_to=getattr(settings, "square_to", None),
                             smooth=getattr(settings, "_crossing", False))
    if len(pattern.curves) == len(region.samples):
        raise SliceInputError("region too small for one bead")
    points = [densify(c.points, settings.max_segment) for c in pattern.curves]
    normals = _normals(surface, region, points)
    for c, p in zip(pattern.curves, points):
        c.points = p
    return SurfacePlan(pattern, points, normals, region, d, nominal)


def _mean_normal(region: SurfaceRegion) -> np.ndarray:
    inside = vec3.all_corners(region.distance > 0, region.triangles)
    p = region.vertices[region.triangles[inside]]
    n = vec3.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]).sum(axis=0)
    return n / np.linalg.norm(n)


def ring_spacing(dmax: float, w: float) -> float:
    """Spacing of contour levels: w adjusted so a whole number of beads spans the deepest point.

    With n = round(dmax / w) beads between the boundary and the deepest point, levels at
    (k + ½)·dmax/n leave no sliver at the centre (a long thin region gets exactly n beads a side)
    and stay within w·(1 ± 1/2n) of the requested spacing."""
    n = max(1, int(np.rint(dmax / w)))
    return dmax / n


def lay_rings(pattern: Pattern, region, w: float, levels: int | None) -> list[int]:
    """Contour rings as iso-lines of region.distance (all of them, or the first `levels`) added
    to the pattern; returns the innermost ones. Any region with samples, distance and iso_lines
    will do (the split projection passes its piecewise-flat one)."""
    previous = list(range(len(region.samples)))
    dmax = region.distance.max()
    step = ring_spacing(dmax, w) if levels is None else w
    count = 0   # the levels (k + ½)·step below dmax, marched all at once
    while (levels is None or count < levels) and (count + 0.5) * step < dmax:
        count += 1
    rings = region.iso_lines_at(region.distance, [(k + 0.5) * step for k in range(count)])
    for k in range(count):
        current = []
        for pts, _, _, _, closed in rings[k]:
            if _length(pts) < w:
                continue  # a speck around the deepest point: its area is negligible
            idx = pattern.add(Curve(pts, closed, "perimeter", list(previous)))
            pattern.paths.append(("perimeter", [idx]))
            current.append(idx)
        if not current:
            break
        previous = current
    return previous


def lay_zigzag(pattern, region, w, angle_deg, perimeters, d, square_to: float | None = None,
               smooth: bool = False) -> float:
    """Lay the zig-zag; returns the spacing of its lines. With `square_to` (the angle of the
    layer below) the lines are the geodesics normal to that layer's reference curve, so they cross
    its lines at right angles on the surface (squareness.py). With `smooth` (parallels another
    layer crosses) the marched field's face-scale bends are taken out (squareness.smoothed)."""
    last = lay_rings(pattern, region, w, perimeters) if perimeters else list(range(len(region.samples)))
    limit = (perimeters + 0.5) * w
    if region.distance.max() <= limit:
        return w
    e1, e2 = plane_basis(d)
    th = np.radians(angle_deg)
    u = np.cos(th) * e1 + np.sin(th) * e2
    v = -np.sin(th) * e1 + np.cos(th) * e2
    inside = region.distance > limit
    centre = region.vertices[inside].mean(axis=0)
    phi = (region.vertices - centre) @ v
    reference = region.iso_lines(phi, 0.0)
    if not reference:
        raise SliceInputError("zig-zag: no reference curve crosses the region at this angle")
    if square_to is None:
        sources = [region.sources(a, b, t) for _, a, b, t, _ in reference]
        # seeded exactly near the reference, as the boundary distance is: first-order marching
        # from a curve overestimates the first triangles' distances, crowding the lines beside it
        s = np.sign(phi) * region.distance_from(sources, near=NEAR_EXACT, closed=[c for *_, c in reference])
        if smooth:
            from .squareness import smoothed
            s = smoothed(region, s)
    else:
        from .squareness import along_normals
        s = along_normals(region, square_to - angle_deg, u, v, centre)
    core = region.iso_lines(region.distance, limit)
    # lines run a little past the core's edge, into the last perimeter: a line meeting the
    # perimeter at a slant leaves a notch beside its end that no width can fill. Connectors,
    # which run along the perimeter, only a hair (there more is double coverage and nothing
    # else). With no perimeter both stop at the edge: past it is spill.
    reach = limit - LINE_OVERLAP * w if perimeters else limit
    along = limit - CONNECTOR_OVERLAP * w if perimeters else limit
    edge = region.iso_lines(region.distance, along) if along != limit else core
    # the core's extent across the lines, from its edge (its vertices fall short of the edge by
    # up to an edge length): all but its outermost EXTENT_TRIM of length, so one stray bump
    # of the edge does not set where every line goes
    s_edge = np.concatenate([(1 - t) * s[a] + t * s[b] for _, a, b, t, _ in core])
    lo_s, hi_s = np.percentile(s_edge, [100 * EXTENT_TRIM, 100 * (1 - EXTENT_TRIM)])
    # lines from just inside one edge of the core to just inside the other, spaced as near w
    # as fits a whole number of gaps (as rings are): a thin region gets evenly spaced lines
    # and no wide gap beside its perimeter. Exactly on the edge a line would only graze it.
    lo_s, hi_s = lo_s + EDGE_INSET * w, hi_s - EDGE_INSET * w
    n_gaps = int(np.rint(max(hi_s - lo_s, 0.0) / w))
    spacing = (hi_s - lo_s) / n_gaps if n_gaps else w
    levels = lo_s + np.arange(n_gaps + 1) * spacing if n_gaps else np.array([0.5 * (lo_s + hi_s)])
    pieces, line_of = [], []
    for j, lines in enumerate(region.iso_lines_at(s, levels)):
        for pts, a, b, t, _ in lines:
            f = (1 - t) * region.distance[a] + t * region.distance[b] - reach
            for piece in _runs_above(pts, f, BRIDGE * w):
                if _length(piece) > 1e-6:
                    pieces.append(piece if (piece[-1] - piece[0]) @ u >= 0 else piece[::-1])
                    line_of.append(j)
    if not pieces:
        return w
    line_of = np.array(line_of)
    order = np.lexsort((np.array([p[0] @ u for p in pieces]), line_of))
    pieces = [pieces[i] for i in order]
    line_of = line_of[order]
    piece_ids, by_line = [], {}
    for p, j in zip(pieces, line_of):
        idx = pattern.add(Curve(p, False, "infill", list(last) + by_line.get(j - 1, [])))
        piece_ids.append(idx)
        by_line.setdefault(j, []).append(idx)
    edge = [pts[:-1] if closed else pts for pts, _, _, _, closed in edge]
    links = patterns.connectors(pieces, line_of, edge, w)
    patterns.chain(pattern, pieces, piece_ids, line_of, links, last, tails=bool(perimeters), width=w)
    if perimeters:
        _tips_into_notches(pattern, region, w, edge)
    return spacing


def _tips_into_notches(pattern: Pattern, region, w: float, edge: list[np.ndarray]) -> None:
    """Every line end a connector leaves from run on to a tip on `edge` (the loops the connectors
    walk), moved along it away from that connector (see TIP_SHIFT); the connector then leaves
    from the tip, back along the edge (see TIP_CHORD)."""
    ends = []   # (curve, its last point (1) or first (0), the connector's direction from there)
    joins = []  # (the connector, its first point (0) or last (1)) at each of those ends
    for kind, members in pattern.paths:
        for k in range(1, len(members) - 1):
            # a negative member is a line run backwards (-i - 1), never a connector: as an index
            # it would pick a curve from the end of the list, often some far connector, and
            # bend that connector's ends and the ends of its neighbours there
            if kind != "infill" or members[k] < 0 or pattern.curves[members[k]].kind != "connector":
                continue
            c = pattern.curves[members[k]].points
            before, after = members[k - 1], members[k + 1]
            ends.append((before if before >= 0 else -before - 1, 1 if before >= 0 else 0, c[-1] - c[0]))
            ends.append((after if after >= 0 else -after - 1, 0 if after >= 0 else 1, c[0] - c[-1]))
            joins += [(members[k], 0), (members[k], 1)]
    if not ends:
        return
    curve = np.array([e[0] for e in ends])
    last = np.array([e[1] for e in ends])
    # each end's line as it runs into the end, and where it is TIP_HEADING·w (at most 0.4 of the
    # line) before it
    runs = [pattern.curves[i].points if j else pattern.curves[i].points[::-1] for i, j in zip(curve, last)]
    tip = np.array([r[-1] for r in runs])
    reach = np.array([min(TIP_HEADING * w, 0.4 * _length(r)) for r in runs])
    back = np.array([_point_back(r, b)[1] for r, b in zip(runs, reach)])
    _, v = region.vertex_tree.query(tip)
    n = region.vertex_normals[v]
    along = np.array([e[2] for e in ends])
    along -= np.einsum("ij,ij->i", along, n)[:, None] * n
    along /= np.linalg.norm(along, axis=1).clip(1e-12)[:, None]
    heading = tip - back
    heading /= np.linalg.norm(heading, axis=1).clip(1e-12)[:, None]
    slant = np.einsum("ij,ij->i", heading, along)   # > 0: the line leans towards its connector
    shift = np.clip(TIP_SHIFT + TIP_SHIFT_SLANT * slant, 0.0, TIP_SHIFT_MAX) * w
    moved, ways = _walk_from(tip, -shift, along, edge)
    new = {}
    for k, (i, j) in enumerate(zip(curve, last)):
        # the line's last TIP_HEADING·w a chord to its end (no segment of microns at the corner),
        # and on from there to the tip
        r = new.get(i, pattern.curves[i].points)
        r = r if j else r[::-1]
        keep, b = _point_back(r, reach[k])
        r = np.vstack([r[:keep], b[None], r[-1:], moved[k][None]])
        new[i] = r if j else r[::-1]
        # the connector leaves from the tip, back along the edge to its old first point and on:
        # that head simplified, the rest as walked
        ci, cj = joins[k]
        c = new.get(ci, pattern.curves[ci].points)
        c = c[::-1] if cj else c
        head = len(ways[k]) + 3          # the tip, the way, the old first point and the next
        c = np.vstack([moved[k][None], ways[k], c])
        c = np.vstack([simplify(c[:head], TIP_CHORD * w), c[head:]])
        new[ci] = c[::-1] if cj else c
    for i, r in new.items():
        pattern.curves[i].points = r


def _walk_from(points: np.ndarray, by: np.ndarray, towards: np.ndarray, loops: list[np.ndarray]):
    """Each point's nearest place on the loops (closed, as patterns.connectors walks them), walked
    on along its loop by `by` (signed: > 0 the way `towards` points there); and the loop's points
    passed on the way, in order back from there to the nearest place."""
    lid, param, seg = patterns._locate_on_loops(points, loops)
    out = np.empty_like(points)
    ways = [np.zeros((0, points.shape[1]))] * len(points)
    for k, (loop, length) in enumerate(zip(loops, seg)):
        on = np.flatnonzero(lid == k)
        if not len(on):
            continue
        cum = np.concatenate([[0.0], np.cumsum(length)])
        i = np.clip(np.searchsorted(cum, param[on], side="right") - 1, 0, len(length) - 1)
        tangent = loop[(i + 1) % len(loop)] - loop[i]
        sign = np.where(np.einsum("ij,ij->i", tangent, towards[on]) >= 0, 1.0, -1.0)
        at = (param[on] + sign * by[on]) % cum[-1]
        ring = np.vstack([loop, loop[:1]])
        out[on] = np.stack([np.interp(at, cum, ring[:, d]) for d in range(ring.shape[1])], axis=1)
        for q, a, b, fwd in zip(on, param[on], at, sign * by[on] > 0):
            way = patterns._walk(loop, length, a, b)[::-1] if fwd else patterns._walk(loop, length, b, a)
            ways[q] = way[1:-1]
    return out, ways


def _point_back(p: np.ndarray, back: float) -> tuple[int, np.ndarray]:
    """The point `back` along the polyline from its last point, and how many of its points lie
    before it."""
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    at = s[-1] - back
    k = int(np.clip(np.searchsorted(s, at, side="right"), 1, len(p) - 1))
    t = float(np.clip((at - s[k - 1]) / max(seg[k - 1], 1e-12), 0.0, 1.0))
    return (k - 1 if t < 1e-9 else k), p[k - 1] + t * (p[k] - p[k - 1])


def _runs_above(points: np.ndarray, f: np.ndarray, slack: float = 0.0) -> list[np.ndarray]:
    """Pieces of a polyline where f >= 0, cut exactly where f crosses zero (f linear per segment).
    A dip below zero by less than slack between two pieces does not cut them apart: a line
    running along the edge of the core would otherwise fray into fragments on every wiggle."""
    if slack > 0:
        f = _bridge_dips(f, slack)
    above = f >= 0
    if above.all():
        return [points]
    if not above.any():
        return []
    runs = []
    change = np.flatnonzero(above[1:] != above[:-1])
    tau = f[change] / (f[change] - f[change + 1])
    cross = points[change] + tau[:, None] * (points[change + 1] - points[change])
    bounds = np.concatenate([[0], change + 1, [len(points)]])
    for r in range(len(bounds) - 1):
        lo, hi = bounds[r], bounds[r + 1]
        if not above[lo]:
            continue
        seg = [points[lo:hi]]
        if r > 0:
            seg.insert(0, cross[r - 1][None])
        if r < len(change):
            seg.append(cross[r][None])
        runs.append(np.vstack(seg))
    return runs


def _bridge_dips(f: np.ndarray, slack: float) -> np.ndarray:
    """f with its interior runs of negative values lifted above zero where they stay above -slack."""
    below = f < 0
    if not below.any() or below.all():
        return f
    edges = np.flatnonzero(np.diff(below.astype(np.int8)))
    starts, ends = edges[below[edges + 1]] + 1, edges[~below[edges + 1]] + 1   # dips as [start, end)
    if len(ends) and (not len(starts) or ends[0] <= starts[0]):
        ends = ends[1:]               # a dip at the very start is an end, not a dip
    starts = starts[:len(ends)]       # likewise one running to the end
    out = f.copy()
    for a, b in zip(starts, ends):
        if f[a:b].min() > -slack:
            out[a:b] = slack          # lifted: no crossing inside, the piece runs on through
    return out


def _length(p: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def _normals(surface: Surface, region: SurfaceRegion, points: list[np.ndarray]) -> list[np.ndarray]:
    """Interpolated surface normals at points lying on the surface: found on the faces round
    them (casting 26,000 rays cost the 150k-face buzzer 0.15 s); the rare point none holds is
    dropped onto the surface along the normal of its nearest vertex."""
    allpts = np.vstack(points)
    face, bary, found = region.locate(allpts)
    if not found.all():
        lost = np.flatnonzero(~found)
        _, nearest = region.vertex_tree.query(allpts[lost])
        _, face[lost], bary[lost] = surface.drop_onto(allpts[lost], region.vertex_normals[nearest], lift=0.05)
    n = surface.normals_at(face, bary)
    return np.split(n, np.cumsum([len(p) for p in points])[:-1])
