"""The slicing pipeline: mesh + boundary + settings -> tool-path with its quality report."""
from __future__ import annotations

import time
from functools import partial

import numpy as np
import trimesh

from . import compensation, patterns, projection, quality
from .errors import SliceInputError
from .io import check_mesh, load_boundary, load_mesh, loop_name
from .ordering import order_paths
from .polyline import SegmentSet
from .settings import SliceSettings
from .surface import Surface
from .toolpath import Path, Toolpath


def snap_loops(surface: Surface, loops: list[np.ndarray], tolerance: float) -> list[np.ndarray]:
    """Move every boundary point to its nearest surface point; too far is an error naming it."""
    sizes = [len(l) for l in loops]
    closest, dist, _, _ = surface.closest(np.vstack(loops))
    for k, (c, dd) in enumerate(zip(np.split(closest, np.cumsum(sizes)[:-1]), np.split(dist, np.cumsum(sizes)[:-1]))):
        far = np.flatnonzero(dd > tolerance)
        if len(far):
            j = int(far[0])
            raise SliceInputError(
                f"boundary: {loop_name(k)} point {j} is {dd[j]:.3f} mm from the surface "
                f"(tolerance {tolerance} mm){f'; {len(far) - 1} more points too' if len(far) > 1 else ''}")
    return np.split(closest, np.cumsum(sizes)[:-1])


def slice_files(mesh_path, boundary_path, settings: SliceSettings | dict | None = None) -> Toolpath:
    t0 = time.perf_counter()
    mesh = load_mesh(mesh_path)
    loops = load_boundary(boundary_path)
    t_load = time.perf_counter() - t0
    tp = slice_surface(mesh, loops, settings)
    tp.report["timing_s"]["load"] = round(t_load, 4)
    return tp


def slice_surface(mesh: trimesh.Trimesh | Surface, loops: list[np.ndarray],
                  settings: SliceSettings | dict | None = None) -> Toolpath:
    s = settings if isinstance(settings, SliceSettings) else SliceSettings.parse(settings or {})
    timing = {}
    t = time.perf_counter()
    surface = mesh if isinstance(mesh, Surface) else Surface(check_mesh(mesh))
    loops = snap_loops(surface, [np.asarray(l, dtype=np.float64) for l in loops], s.snap_tolerance)
    w = s.width
    if s.pattern == "contour":
        fill = partial(patterns.contour, width=w)
    else:
        fill = partial(patterns.zigzag, width=w, angle_deg=s.angle, perimeters=s.perimeters)
    curves = projection.plan(surface, loops, fill, s.max_segment)
    timing["plan"] = time.perf_counter() - t

    t = time.perf_counter()
    pat = curves.pattern
    neighbours = [c.neighbours for c in pat.curves]
    is_boundary = np.array([c.kind == "boundary" for c in pat.curves])
    widths = [np.full(len(p), 0.0 if b else w) for p, b in zip(curves.points, is_boundary)]
    lo, hi = s.min_width_factor * w, s.max_width_factor * w
    if s.compensation:
        widths = compensation.greedy(curves.points, neighbours, widths, lo, hi)
    timing["compensation"] = time.perf_counter() - t

    t = time.perf_counter()
    paths = _assemble(curves, widths, s)
    paths = order_paths(paths)
    timing["assemble"] = time.perf_counter() - t

    t = time.perf_counter()
    report = _report(surface, curves, widths, is_boundary, paths, s)
    timing["report"] = time.perf_counter() - t
    report["timing_s"] = {k: round(v, 4) for k, v in timing.items()}
    out = [Path(p["kind"], p["points"], p["normals"], p["widths"], p["heights"], p["speeds"]) for p in paths]
    return Toolpath(out, report)


def _assemble(curves, widths, s: SliceSettings) -> list[dict]:
    paths = []
    for kind, members in curves.pattern.paths:
        pts, nrm, wid, cid = [], [], [], []
        for m in members:
            i = m if m >= 0 else -m - 1
            sl = slice(None) if m >= 0 else slice(None, None, -1)
            p, n, wd = curves.points[i][sl], curves.normals[i][sl], widths[i][sl]
            if pts and len(p) and np.allclose(pts[-1][-1], p[0], atol=1e-9):
                p, n, wd = p[1:], n[1:], wd[1:]  # a joint is one point, not two
            pts.append(p), nrm.append(n), wid.append(wd), cid.append(np.full(len(p), i))
        points = np.vstack(pts)
        if len(points) < 2:
            continue
        closed = len(members) == 1 and curves.pattern.curves[members[0] if members[0] >= 0 else -members[0] - 1].closed
        paths.append({"kind": kind, "closed": closed, "points": points, "normals": np.vstack(nrm),
                      "widths": np.concatenate(wid), "heights": np.full(len(points), s.layer_height),
                      "speeds": np.full(len(points), s.speed), "curve": np.concatenate(cid)})
    return paths


def _report(surface, curves, widths, is_boundary, paths, s: SliceSettings) -> dict:
    w = s.width
    printed = [i for i in range(len(curves.points)) if not is_boundary[i]]
    # spacing: centreline to centreline between printed beads that are pattern neighbours
    gaps = []
    for i in printed:
        nb = [j for j in curves.pattern.curves[i].neighbours if not is_boundary[j]]
        if nb and curves.pattern.curves[i].kind != "connector":
            segs = SegmentSet([curves.points[j] for j in nb])
            gaps.append(segs.nearest(curves.points[i])[0])
    spacing = np.concatenate(gaps) if gaps else np.zeros(0)
    beads = SegmentSet([curves.points[i] for i in printed], [widths[i] for i in printed], labels=printed)
    cov = quality.coverage(surface, curves.region2d, curves.plane_basis, curves.direction,
                           curves.plane_height, beads, s.coverage_samples)
    all_w = np.concatenate([p["widths"] for p in paths]) if paths else np.zeros(0)
    lo, hi = s.min_width_factor * w, s.max_width_factor * w
    seg = [np.linalg.norm(np.diff(p["points"], axis=0), axis=1) for p in paths]
    return {
        "strategy": s.strategy,
        "strategy_reason": "requested" if s.strategy else "default",
        "pattern": s.pattern,
        "settings": s.model_dump(),
        "projection_direction": curves.direction.round(6).tolist(),
        "paths": len(paths),
        "points": int(sum(len(p["points"]) for p in paths)),
        "extrusion_length_mm": float(sum(x.sum() for x in seg)),
        "max_segment_mm": float(max((x.max() for x in seg if len(x)), default=0.0)),
        "spacing_mm": quality.stats(spacing, w),
        "coverage": cov["coverage"],
        "double_coverage": cov["double_coverage"],
        "coverage_samples": cov["samples"],
        "region_area_mm2": cov["surface_area_mm2"],
        "widths_mm": {**quality.stats(all_w, w),
                      "share_at_min": float(np.mean(all_w <= lo + 1e-9)) if len(all_w) else 0.0,
                      "share_at_max": float(np.mean(all_w >= hi - 1e-9)) if len(all_w) else 0.0},
        "compensation": "greedy" if s.compensation else "off",
    }
