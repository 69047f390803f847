"""Skins of several layers: layer k laid on the surface offset by (k − 1)·h along its normals.

The first layer is sliced on the part's surface as a single layer is. The surface it was planned on
(the mended, refined patch) is then offset: every vertex moves (k − 1)·h along its smooth normal,
and the offset surface keeps the part's normals (an exact offset of a smooth surface has the same
normal at corresponding points), so a bead on it, tip h above it, lies k·h above the part along
the same normal line. The boundary is carried along the normals too, and inset by `layer_inset`
per layer when asked. Each layer is then planned, given widths and measured on its own surface,
with its own pattern and angle.

Where the part is concave with a radius under N·h, the offset surfaces fold over themselves (the
tips of the top layer would be nearer to other parts of the surface than N·h): such a job is
refused, naming the place, or with `folds: trim` each layer k's region is trimmed away from where
the radius is under k·h (holes round it, w out from it, carried up like the boundary), and the
layer's report says what was trimmed.
"""
from __future__ import annotations

import time

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from .errors import SliceInputError
from .pipeline import _span, slice_layer, snap_loops
from .surface import Surface
from .toolpath import Toolpath

# what a layer's report keeps of the single-layer report
LAYER_KEYS = ("pattern", "paths", "gapfill_paths", "points", "coverage", "double_coverage", "spill",
              "region_area_mm2", "coverage_samples", "spacing_mm", "widths_mm", "extrusion_length_mm",
              "contour_joins", "travels")


def offset_surface(surface: Surface, distance: float) -> Surface:
    """The surface moved `distance` along its smooth vertex normals, keeping its normals."""
    mesh = surface.mesh
    moved = trimesh.Trimesh(np.asarray(mesh.vertices) + distance * surface.vertex_normals,
                            np.asarray(mesh.faces), process=False)
    out = Surface(moved)
    out.corner_normals = surface.corner_normals  # cached_property: set once, as the part's
    out.vertex_normals = surface.vertex_normals
    return out


def carry_loops(surface: Surface, loops: list[np.ndarray], distance: float) -> list[np.ndarray]:
    """Boundary loops moved `distance` along the surface normal under each point."""
    out = []
    for loop in loops:
        on, _, face, bary = surface.snap(loop, 1.0)
        out.append(on + distance * surface.normals_at(face, bary))
    return out


def inset_loops(surface: Surface, loops: list[np.ndarray], inset: float) -> list[np.ndarray]:
    """Loops moved `inset` into the region along the surface, square to each loop: the outer
    loop inwards, holes outwards. The side is found in the plane square to the loop's mean
    normal (a loop that winds anticlockwise seen from above has the inside on its left)."""
    out = []
    for k, loop in enumerate(loops):
        on, _, face, bary = surface.snap(loop, 1.0)
        n = surface.normals_at(face, bary)
        tangent = np.roll(on, -1, axis=0) - np.roll(on, 1, axis=0)
        left = np.cross(n, tangent)
        left /= np.linalg.norm(left, axis=1, keepdims=True).clip(1e-300)
        d = n.mean(axis=0)
        area = np.cross(on - on.mean(axis=0), np.roll(on, -1, axis=0) - on.mean(axis=0)).sum(axis=0) @ d
        side = 1.0 if area > 0 else -1.0
        if k > 0:
            side = -side  # a hole's region lies outside it
        moved, _, _ = surface.drop_onto(on + side * inset * left, n, lift=max(0.1, inset))
        out.append(moved)
    return out


def concave_radius(surface: Surface) -> np.ndarray:
    """Each vertex's smallest concave radius (inf where it is convex or flat), mm.

    The normal curvature along each mesh edge is estimated from how the normals turn along it,
    κ = (n_i − n_j)·(p_i − p_j) / |p_i − p_j|² (1/r on a sphere seen from outside, −1/r from
    inside); a vertex's most concave edge gives its radius."""
    v = np.asarray(surface.mesh.vertices)
    edges = surface.mesh.edges_unique
    dp = v[edges[:, 0]] - v[edges[:, 1]]
    dn = surface.vertex_normals[edges[:, 0]] - surface.vertex_normals[edges[:, 1]]
    kappa = np.einsum("ij,ij->i", dn, dp) / np.einsum("ij,ij->i", dp, dp).clip(1e-300)
    most = np.zeros(len(v))
    np.minimum.at(most, edges[:, 0], kappa)
    np.minimum.at(most, edges[:, 1], kappa)
    return np.where(most < 0, -1.0 / np.minimum(most, -1e-300), np.inf)


def _near(surface: Surface, near: np.ndarray, reach: float) -> np.ndarray:
    dist, _ = cKDTree(near).query(np.asarray(surface.mesh.vertices), distance_upper_bound=reach)
    return np.isfinite(dist)


def _refusal(surface: Surface, i: int, radius: float, depth: float, what: str) -> SliceInputError:
    x, y, z = np.asarray(surface.mesh.vertices)[i]
    return SliceInputError(
        f"layers: the offset surfaces fold near ({x:.2f}, {y:.2f}, {z:.2f}) mm, where the part is "
        f"concave with a radius of {radius:.2f} mm, under {what} = {depth:g} mm; print fewer or "
        "thinner layers, or keep the boundary clear of that place")


def fold_check(surface: Surface, near: np.ndarray, reach: float, depth: float, what: str,
               radius: np.ndarray | None = None) -> dict:
    """Refuse where the surface near the given points is concave with a radius under `depth`."""
    radius = concave_radius(surface) if radius is None else radius
    r = np.where(_near(surface, near, reach), radius, np.inf)
    i = int(np.argmin(r))
    if r[i] < depth:
        raise _refusal(surface, i, r[i], depth, what)
    return {"smallest_concave_radius_mm": float(r[i]) if np.isfinite(r[i]) else None, "limit_mm": depth}


def fold_holes(surface: Surface, radius: np.ndarray, inside: np.ndarray, depth: float,
               margin: float) -> tuple[list[np.ndarray], dict | None]:
    """Hole loops trimming a layer's region away from where the part is concave with a radius
    under `depth` (vertices `inside` the region only): the surface's iso-lines at `margin` of
    the straight-line distance from those vertices, and what was trimmed (None: nothing)."""
    from .marching import iso_lines
    fold = np.flatnonzero(inside & (radius < depth))
    if not len(fold):
        return [], None
    v = np.asarray(surface.mesh.vertices)
    dist, _ = cKDTree(v[fold]).query(v, distance_upper_bound=4 * margin + 1.0)
    dist = np.where(np.isfinite(dist), dist, 4 * margin + 1.0)
    holes = [pts[:-1] if closed else pts
             for pts, _, _, _, closed in iso_lines(v, np.asarray(surface.mesh.faces), dist, margin)]
    i = int(fold[np.argmin(radius[fold])])
    return holes, {"near_mm": [round(float(c), 3) for c in v[i]], "smallest_concave_radius_mm": float(radius[i]),
                   "limit_mm": depth, "holes": len(holes), "fold_vertices": int(len(fold))}


def slice_layers(raw, given: list[np.ndarray], s, progress=None) -> Toolpath:
    n, h = s.layers, s.layer_height
    t0 = time.perf_counter()
    first = slice_layer(raw, given, s.for_layer(1), _span(progress, 0.0, 1.0 / n))
    surface, part = first.surface, first.part
    beads = np.vstack([p.points for p in first.toolpath.paths])
    what = f"layers × layer_height ({n} × {h:g})"
    reach = s.max_width_factor * s.width
    radius = concave_radius(surface) if n > 1 else None
    trim = n > 1 and s.folds == "trim"
    # trimmed, layer 1 lies on the part itself: only a fold under its own bead refuses it
    fold = fold_check(surface, beads, reach, h if trim else n * h, "layer_height" if trim else what,
                      radius) if n > 1 else None
    inside = _near(surface, beads, reach) if trim else None
    loops = snap_loops(surface, given, s.snap_tolerance)
    layers, paths, trims = [first], [(1, 0.0, p) for p in first.toolpath.paths], [None]
    for k in range(2, n + 1):
        d = (k - 1) * h
        on = offset_surface(surface, d)
        holes, trimmed = fold_holes(surface, radius, inside, k * h, s.width) if trim else ([], None)
        trims.append(trimmed)
        carried = carry_loops(surface, loops + holes, d)
        if s.layer_inset:
            carried = inset_loops(on, carried, (k - 1) * s.layer_inset)
        here = layers[-1].toolpath.paths[-1].points[-1]
        try:
            layer = slice_layer(on.mesh, carried, s.for_layer(k), _span(progress, (k - 1) / n, k / n),
                                prepared=(on, part), start=here)
        except SliceInputError as exc:
            if trimmed:   # the trimmed place reaches the boundary, or leaves too little
                i = int(np.argmin(np.where(inside, radius, np.inf)))
                raise SliceInputError(f"layer {k} of {n}: trimming the fold failed ({exc}); "
                                      + str(_refusal(surface, i, radius[i], k * h, f"{k} × layer_height"))) from None
            raise SliceInputError(f"layer {k} of {n}: {exc}") from None
        layers.append(layer)
        paths += [(k, d, p) for p in layer.toolpath.paths]
    report = dict(first.toolpath.report)
    per_layer = []
    for k, layer in enumerate(layers, 1):
        r = layer.toolpath.report
        per_layer.append({"layer": k, "surface_offset_mm": round((k - 1) * h, 9), "angle": s.layer_angle(k),
                          "square_to_layer_below": s.for_layer(k).square_to is not None,
                          # crossing a neighbour's zig-zag at 90°: lines smoothed and held in place
                          "crossing": s.for_layer(k)._crossing,
                          "fold_trimmed": trims[k - 1],
                          **{key: r[key] for key in LAYER_KEYS if key in r}})
    report.update({
        "layers": per_layer,
        "settings": s.model_dump(),
        # the job's figures are its worst layer's
        "coverage": min(r["coverage"] for r in per_layer),
        "double_coverage": max(r["double_coverage"] for r in per_layer),
        "spill": max(r.get("spill", 0.0) for r in per_layer),
        "paths": len(paths), "points": int(sum(len(p.points) for _, _, p in paths)),
        "gapfill_paths": sum(r.get("gapfill_paths", 0) for r in per_layer),
        "extrusion_length_mm": float(sum(r["extrusion_length_mm"] for r in per_layer)),
        "fold": fold,
    })
    report["timing_s"] = {**first.toolpath.report["timing_s"],
                          "layers": round(time.perf_counter() - t0, 4)}
    for k, d, p in paths:
        p.layer, p.offset = k, d
    return Toolpath([p for _, _, p in paths], report)
