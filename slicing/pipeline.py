"""The slicing pipeline: mesh + boundary + settings -> tool-path with its quality report."""
from __future__ import annotations

import time
from dataclasses import dataclass
from functools import partial
from typing import Callable

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from . import compensation, gapfill, geodesic, intake, joining, patterns, projection, quality, split, widths
from .boundary_check import check_loops
from .errors import SliceInputError
from .facing import Along, path_arcs
from .io import loop_name
from .ordering import order_paths
from .patterns import Curve
from .polyline import SegmentSet, densify, resample
from .settings import SliceSettings
from .surface import Surface
from .toolpath import Path, Toolpath

GAP_FILL_MIN = 0.2  # of w: narrower gaps are left to the width optimisation
GAP_PASSES = 2      # rounds of gap fill found from coverage
SHIFT_MAX = 0.5     # of w: how far a bead point may move sideways to share out space
TIP_FLOOR = 0.5     # of w: a zig-zag line's ends this long are at least w wide
WIDTH_RATE = 0.3    # most a bead's width changes per mm along it (0.15 w over half a width)
REFINE = 1.0        # of w: the longest edge of the patch planned on ...
REFINE_FROM = 1.5   # of w: ... where the file's edges are longer than this (finer ones are kept)
GROW = (1.0, 2.0, 4.0, np.inf)   # the intake ball's sizes, tried in turn while the region reaches its edge

STRATEGY_REASONS = {
    "geodesic": "plans on the surface itself: beads are geodesic parallels, w apart at any slope, "
                "with no projection error to compensate",
    "projection": "the seed thesis's method: a flat pattern projected along the boundary's mean normal",
}


def snap_loops(surface: Surface, loops: list[np.ndarray], tolerance: float) -> list[np.ndarray]:
    """Move every boundary point to its nearest surface point; too far is an error naming it."""
    cuts = np.cumsum([len(l) for l in loops])[:-1]
    closest, dist, _, _ = surface.snap(np.vstack(loops), tolerance)
    for k, dd in enumerate(np.split(dist, cuts)):
        far = np.flatnonzero(dd > tolerance)
        if len(far):
            j = int(far[0])
            raise SliceInputError(
                f"boundary: {loop_name(k)} point {j} is {dd[j]:.3f} mm from the surface "
                f"(tolerance {tolerance} mm){f'; {len(far) - 1} more points too' if len(far) > 1 else ''}")
    return np.split(closest, cuts)


@dataclass
class Layer:
    """One layer sliced: its tool-path, the surface it was planned on, and the patch cut out."""
    toolpath: Toolpath
    surface: Surface
    part: object
    paths: list[dict]


def slice_layer(raw, given: list[np.ndarray], s: SliceSettings, progress: Progress | None = None,
                prepared=None, start: np.ndarray | None = None) -> Layer:
    """One layer on the mesh (or on `prepared`, a (surface, patch) already mended and refined:
    a layer above the first), its paths ordered from `start` (where the nozzle is)."""
    report_progress = progress or (lambda fraction, stage: None)
    timing = {}
    t = time.perf_counter()
    w = s.width
    size, unit_warnings = _size_check(raw)
    try:
        surface, part, plan, extra = _plan(raw, given, s, timing, t, prepared)
    except SliceInputError as exc:
        if unit_warnings:   # a part too small to slice may just be drawn in another unit
            raise SliceInputError(f"{exc}; {unit_warnings[0]}") from None
        raise
    extra["mesh_intake"] = _intake_report(part, surface, size, unit_warnings)
    timing["plan"] = time.perf_counter() - t - timing["intake"]
    report_progress(0.55, "bead centrelines planned")

    t = time.perf_counter()
    curves = plan.pattern.curves
    is_boundary = np.array([c.kind == "boundary" for c in curves])
    bead_w = [np.full(len(p), 0.0 if b else plan.nominal_width) for p, b in zip(plan.points, is_boundary)]
    lo, hi = s.min_width_factor * w, s.max_width_factor * w
    method = s.width_method
    if extra.get("projection_split", {}).get("split") and s.compensation_method == "auto" and s.compensation:
        method = "global"   # greedy widths alternate wide and thin where sub-regions meet
    if method == "greedy":
        bead_w = compensation.greedy(plan.points, [c.neighbours for c in curves], bead_w, lo, hi)
    elif method == "global":
        bead_w = _global_widths(surface, plan, is_boundary, bead_w, s, lo, hi)
        is_boundary = np.array([c.kind == "boundary" for c in plan.pattern.curves])
    timing["widths"] = time.perf_counter() - t
    report_progress(0.8, "widths chosen")

    t = time.perf_counter()
    assembled = _assemble(plan, bead_w, s)
    if s.pattern == "contour" and s.join_contours:
        start = joining.seam_point(assembled, s.seam, plan.direction) if s.seam != "nearest" else start
    paths = order_paths(assembled, start)
    joins = 0
    if s.pattern == "contour" and s.join_contours:
        paths, joins = joining.join_rings(paths, surface, s.width, s.max_segment)
    if method == "global":
        _limit_jumps(paths, s)   # on the joined paths: a step between rings faces beads too
    timing["assemble"] = time.perf_counter() - t
    report_progress(0.85, "paths ordered")

    t = time.perf_counter()
    report = _report(surface, plan, bead_w, is_boundary, paths, s, method)
    report.update(extra)
    report["contour_joins"] = joins
    report["travels"] = max(len(paths) - 1, 0)   # between paths; the first path's approach aside
    timing["report"] = time.perf_counter() - t
    report["timing_s"] = {k: round(v, 4) for k, v in timing.items()}
    report_progress(1.0, "quality measured")
    out = [Path(p["kind"], p["points"], p["normals"], p["widths"], p["heights"], p["speeds"]) for p in paths]
    return Layer(Toolpath(out, report), surface, part, paths)


Progress = Callable[[float, str], None]


def _plan(raw, given, s: SliceSettings, timing: dict, t: float, prepared=None):
    """Intake and the plan, on a patch grown until the region lies wholly inside it (or on the
    prepared surface as it is)."""
    w = s.width
    for grow in GROW if prepared is None else (np.inf,):
        surface, part = prepare(raw, given, s, grow) if prepared is None else prepared
        timing["intake"] = time.perf_counter() - t
        loops = snap_loops(surface, given, s.snap_tolerance)
        check_loops(surface, loops)
        extra = {}
        if s.strategy == "projection":
            if s.pattern == "contour":
                fill = partial(patterns.contour, width=w)
            else:
                fill = partial(patterns.zigzag, width=w, angle_deg=s.angle, perimeters=s.perimeters)
            plan = projection.plan(surface, loops, fill, s.max_segment, w)
            plan, extra["projection_split"] = split.plan(surface, loops, s, plan)
            break
        plan = geodesic.plan(surface, loops, s)
        region = plan.region
        if not part.reaches_edge(region.vertices[region.distance > 0]):
            break
    return surface, part, plan, extra


def prepare(mesh: trimesh.Trimesh, loops: list[np.ndarray], s: SliceSettings, grow: float = 1.0):
    """The surface planned on: the mended patch of the mesh round the boundary, refined to edges
    no longer than REFINE·w; and the patch (what was mended, where it was cut from the mesh)."""
    part = intake.patch(mesh, loops, np.inf if s.strategy == "projection" else grow)
    intake.keep_pieces(part, loops, loop_name, s.snap_tolerance)
    # the projection keeps the whole mesh (what lies over the region hides it from the rays),
    # but plans only on the region: finer faces are needed round it alone. (A geodesic plan on
    # the whole mesh is one whose region outgrew every ball: all of it is refined.)
    within = intake.ball(loops) if s.strategy == "projection" else None
    refined = intake.refine(part.mesh, REFINE * s.width, REFINE_FROM * s.width, within=within)
    part.mended["refined_faces"] = len(refined.faces) if len(refined.faces) > len(part.mesh.faces) else 0
    return Surface(refined), part


def _size_check(mesh) -> tuple[float, list[str]]:
    """The part's size, and a warning when it suggests the file is not in the unit read."""
    v = np.asarray(mesh.vertices)
    if not np.isfinite(v.sum()):   # one pass tells a file with no NaN (nearly all) from one with
        v = v[np.isfinite(v).all(axis=1)]
    lo, hi = intake.bounds(v) if len(v) else (np.zeros(3), np.zeros(3))
    size = float((hi - lo).max())
    warnings = []
    if size < 5.0:
        warnings.append(f"the mesh is only {size:.3g} mm across: if it was drawn in inches or metres, "
                        "set units to inch or m")
    elif size > 2000.0:
        warnings.append(f"the mesh is {size:.4g} mm across, larger than any printer: check its units "
                        "(setting units: mm, inch or m)")
    return size, warnings


def _intake_report(part, surface, size, warnings) -> dict:
    return {"faces_in_file": part.faces_in, "faces_read": part.faces_read, "faces_near_region": int(len(part.mesh.faces)),
            "faces_planned_on": int(len(surface.mesh.faces)), "size_mm": round(size, 3),
            "mended": part.lines(), "counts": {k: v for k, v in part.mended.items() if v},
            "warnings": warnings}


def _span(progress: Progress | None, lo: float, hi: float) -> Progress | None:
    """A progress callback whose 0..1 maps onto lo..hi of the outer one."""
    if progress is None:
        return None
    return lambda fraction, stage: progress(lo + (hi - lo) * fraction, stage)


def _global_widths(surface, plan, is_boundary, bead_w, s, lo, hi):
    """Widths and sideways shifts chosen together; gaps they cannot close get gap-fill beads, and
    then all of them, the gap-fill beads' included, are chosen together once more so none jumps
    beside another. After each shift the widths are solved again where the beads now lie."""
    boundary = [plan.points[i] for i in np.flatnonzero(is_boundary)]
    printed = list(np.flatnonzero(~is_boundary))
    flat, facing = _widths_and_shifts(surface, plan, printed, boundary, s, lo, hi, None)

    def fill(centres):
        """Gap-fill beads along these centrelines, and every width solved again with them."""
        nonlocal flat
        added = _add_gapfill(surface, plan, centres, bead_w, lo, s)
        if added:
            warm = np.concatenate([flat, *[bead_w[i] for i in added]])
            printed.extend(added)
            flat, _ = _widths_and_shifts(surface, plan, printed, boundary, s, lo, hi, warm)
        return added

    if s.gap_fill:
        pts = [plan.points[i] for i in printed]
        fill([centre for centre, _ in widths.gaps(pts, flat, facing, lo, hi, min_gap=GAP_FILL_MIN * s.width)])
    if s.gap_fill and isinstance(plan, geodesic.SurfacePlan):
        # what no bead faces: the spindle ahead of a ring's tip where a region narrows, and the
        # notch a zig-zag leaves where two lines' ends are staggered along a slanting edge and
        # no connector joins them there (every other gap, at either side)
        # again once: widths solved anew round the first pass's beads can open what they closed
        for _ in range(GAP_PASSES):
            if not fill(gapfill.bare_strands(plan.region, [plan.points[i] for i in printed],
                                             _per_curve(flat, plan, printed), s.width, lo, s.max_segment,
                                             s.pattern)):
                break
    for i, wi in zip(printed, _per_curve(flat, plan, printed)):
        bead_w[i] = wi
    return bead_w


def _per_curve(flat, plan, curves):
    """A flat array over the given curves' points, split back per curve."""
    return np.split(flat, np.cumsum([len(plan.points[i]) for i in curves])[:-1])


def _add_gapfill(surface, plan, centres, bead_w, lo, s) -> list[int]:
    """Gap-fill beads along the given centrelines, dropped onto the surface; their curve ids."""
    if not centres:
        return []
    bead_points, bead_normals = np.vstack(plan.points), np.vstack(plan.normals)
    tree = cKDTree(bead_points)
    added = []
    for centre in centres:
        dense = densify(centre, s.max_segment)
        on, face, bary = surface.drop_onto(dense, bead_normals[tree.query(dense)[1]], lift=0.2)
        idx = plan.pattern.add(Curve(on, False, "gapfill", []))
        plan.pattern.paths.append(("gapfill", [idx]))
        plan.points.append(on)
        plan.normals.append(surface.normals_at(face, bary))
        bead_w.append(np.full(len(on), lo))
        added.append(idx)
    return added


def _widths_and_shifts(surface, plan, printed, boundary, s, lo, hi, warm):
    """One joint solve of widths and shifts, the beads moved onto their shifted places on the
    surface, and the widths solved again there (the shifts were chosen to first order)."""
    def solve(x0, move, before=None):
        path, arc = path_arcs(lambda i: _cumulative(plan.points[i]), plan.pattern.paths, printed)
        along = Along(path, arc, quality.FOLD * s.width)   # as the evaluator tells one bead from two
        return widths.optimise([plan.points[i] for i in printed], [plan.normals[i] for i in printed], boundary,
                               plan.nominal_width, lo, hi, s.max_width_jump * s.width, x0=x0, move=move,
                               along=along, before=before,
                               floor=_tip_floor(plan, printed, s.width))
    # lines crossing another layer's square hold their places: a shift bends them off square
    flat, shift, facing = solve(warm, 0.0 if getattr(s, "_crossing", False) else SHIFT_MAX * s.width)
    if np.abs(shift).max(initial=0.0) > 1e-6:
        cuts = np.cumsum([len(plan.points[i]) for i in printed])[:-1]
        # only the beads a point of which moved are laid again (on the buzzer 5 of 40, 410 of
        # 24,095 points): the rest keep their points, normals and widths as they are
        warm_w = np.split(flat, cuts)
        moved = [k for k, sh in enumerate(np.split(shift, cuts)) if np.abs(sh).max(initial=0.0) > 0.0]
        pieces = []
        for k in moved:
            i = printed[k]
            p = plan.points[i] + np.split(shift, cuts)[k][:, None] * np.split(facing.side, cuts)[k]
            n, wi = plan.normals[i], warm_w[k]
            dense, a, t = resample(p, s.max_segment)   # a bead shifted outwards grows longer
            b = np.minimum(a + 1, len(p) - 1)
            pieces.append((dense, (1 - t)[:, None] * n[a] + t[:, None] * n[b], (1 - t) * wi[a] + t * wi[b]))
        on, face, bary = _onto(surface, plan, np.vstack([q[0] for q in pieces]), np.vstack([q[1] for q in pieces]))
        nrm = surface.normals_at(face, bary)
        at = np.cumsum([len(q[0]) for q in pieces])[:-1]
        for k, p, q, piece in zip(moved, np.split(on, at), np.split(nrm, at), pieces):
            i = printed[k]
            plan.points[i], plan.normals[i] = p, q
            plan.pattern.curves[i].points = p
            warm_w[k] = piece[2]
        # the beads not laid again, away from those that were, face what they faced
        flat, _, facing = solve(np.concatenate(warm_w), 0.0, before=facing)
    return flat, facing


def _tip_floor(plan, printed, w):
    """The least width of each point: w over a zig-zag line's last TIP_FLOOR·w at either end
    (lo elsewhere). Squeezed by the perimeter they dip into, line ends came out 0.9-0.95 w wide,
    and a round end that much narrower leaves the notch beside it, between it, the next line's
    end and the perimeter, that much wider."""
    out = []
    for i in printed:
        c = plan.pattern.curves[i]
        if c.kind != "infill":
            out.append(np.zeros(len(plan.points[i])))
            continue
        arc = _cumulative(plan.points[i])
        out.append(np.where((arc < TIP_FLOOR * w) | (arc[-1] - arc < TIP_FLOOR * w), w, 0.0))
    return np.concatenate(out)


def _onto(surface, plan, points, normals):
    """Bead points after the shifts dropped onto the surface: (points, face, barycentric). Most
    did not move (only points near uneven spacing may) and still lie on the surface planned on:
    those are found on the faces round them (geodesic plans), the rest are cast down."""
    if not isinstance(plan, geodesic.SurfacePlan):
        return surface.drop_onto(points, normals, lift=0.2)
    face, bary, found = plan.region.locate(points)
    on = np.empty_like(points)
    on[found] = surface.points_at(face[found], bary[found])
    lost = np.flatnonzero(~found)
    if len(lost):
        on[lost], face[lost], bary[lost] = surface.drop_onto(points[lost], normals[lost], lift=0.2)
    return on, face, bary


def _cumulative(p: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


def _limit_jumps(paths, s: SliceSettings):
    """The width-jump limit made exact on the tool-path itself (the solve only aims at it)."""
    flat = widths.limit_jumps([p["points"] for p in paths], [p["normals"] for p in paths],
                              np.concatenate([p["widths"] for p in paths]), s.max_width_jump * s.width,
                              s.max_width_factor * s.width, rate=WIDTH_RATE)
    for p, wi in zip(paths, np.split(flat, np.cumsum([len(p["points"]) for p in paths])[:-1])):
        p["widths"] = wi


def _assemble(plan, widths_, s: SliceSettings) -> list[dict]:
    paths = []
    for kind, members in plan.pattern.paths:
        pts, nrm, wid, cid = [], [], [], []
        for m in members:
            i = m if m >= 0 else -m - 1
            sl = slice(None) if m >= 0 else slice(None, None, -1)
            p, n, wd = plan.points[i][sl], plan.normals[i][sl], widths_[i][sl]
            if pts and len(p) and np.allclose(pts[-1][-1], p[0], atol=1e-9):
                p, n, wd = p[1:], n[1:], wd[1:]  # a joint is one point, not two
            pts.append(p), nrm.append(n), wid.append(wd), cid.append(np.full(len(p), i))
        points = np.vstack(pts)
        if len(points) < 2:
            continue
        first = members[0] if members[0] >= 0 else -members[0] - 1
        closed = len(members) == 1 and plan.pattern.curves[first].closed
        paths.append({"kind": kind, "closed": closed, "points": points, "normals": np.vstack(nrm),
                      "widths": np.concatenate(wid), "heights": np.full(len(points), s.layer_height),
                      "speeds": np.full(len(points), s.speed), "curve": np.concatenate(cid)})
    return paths


def _report(surface, plan, bead_w, is_boundary, paths, s: SliceSettings, method: str) -> dict:
    w = s.width
    curves = plan.pattern.curves
    printed = [i for i in range(len(plan.points)) if not is_boundary[i]]
    gaps = []
    for i in printed:
        nb = [j for j in curves[i].neighbours if not is_boundary[j]]
        if nb and curves[i].kind != "connector":
            gaps.append(SegmentSet([plan.points[j] for j in nb]).nearest(plan.points[i])[0])
    spacing = np.concatenate(gaps) if gaps else np.zeros(0)
    beads = SegmentSet([p["points"] for p in paths], [p["widths"] for p in paths])
    band = s.max_width_factor * w
    if isinstance(plan, geodesic.SurfacePlan):
        inside, w_in, outside, w_out = quality.region_samples_3d(plan.region, s.coverage_samples, band)
        cov = quality.measure(inside, w_in, outside, w_out, beads, plan.region.area)
    else:
        inside, w_in, outside, w_out = quality.planar_samples(surface, plan.region2d, plan.plane_basis, plan.direction,
                                                              plan.plane_height, s.coverage_samples, band)
        cov = quality.measure(inside, w_in, outside, w_out, beads)
    all_w = np.concatenate([p["widths"] for p in paths]) if paths else np.zeros(0)
    lo, hi = s.min_width_factor * w, s.max_width_factor * w
    seg = [np.linalg.norm(np.diff(p["points"], axis=0), axis=1) for p in paths]
    return {
        "strategy": s.strategy,
        "strategy_reason": STRATEGY_REASONS[s.strategy] + (
            " (the default)" if s.strategy == SliceSettings.model_fields["strategy"].default else " (requested)"),
        "pattern": s.pattern,
        "settings": s.model_dump(),
        "compensation": method,
        "projection_direction": np.round(plan.direction, 6).tolist(),
        "paths": len(paths),
        "gapfill_paths": sum(1 for p in paths if p["kind"] == "gapfill"),
        "points": int(sum(len(p["points"]) for p in paths)),
        "extrusion_length_mm": float(sum(x.sum() for x in seg)),
        "max_segment_mm": float(max((x.max() for x in seg if len(x)), default=0.0)),
        "spacing_mm": quality.stats(spacing, w),
        **cov,
        "widths_mm": {**quality.stats(all_w, w),
                      "share_at_min": float(np.mean(all_w <= lo + 1e-9)) if len(all_w) else 0.0,
                      "share_at_max": float(np.mean(all_w >= hi - 1e-9)) if len(all_w) else 0.0},
    }
