"""Projection on steep regions: split into sub-regions, each projected along its own direction.

One projection direction serves a region only while its normals stay near it: beads laid w apart
in the plane land w / cos(θ) apart on the surface, more than compensation can widen past ~48°.
The thesis's cure is to split such a region into sub-regions with their own directions. Planned
one by one, their patterns would meet at the borders with ends that do not line up, so here the
pattern of every sub-region comes from one field over the whole region instead: the distance
measured, inside each sub-region, in that sub-region's projection plane (a piecewise-flat
metric), carried across the borders. Its iso-lines are, within a sub-region, exactly the flat
offsets of that plane cast onto the surface, and since the field is one continuous function on
one mesh, every ring and scan-line crosses a border as the same curve: no seam, no internal
perimeter. With a single sub-region it is the plain projection's pattern again.

Sub-regions are clusters of vertex normals (farthest-point seeds, then Lloyd iterations on the
sphere), taken as connected pieces, small pieces merged into their neighbours, until every normal
lies within the split angle of its own sub-region's direction, or within arccos(1 / max width)
when that is tighter.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from . import geodesic
from .errors import SliceInputError
from .patterns import Curve, Pattern
from .polyline import densify
from .projection import plane_basis
from .surface_region import SurfaceRegion, build as build_region

MAX_PARTS = 16         # sub-regions at the most
MIN_SHARE = 0.02       # of the region's area: smaller pieces join a neighbour
LLOYD_STEPS = 10
CHUNK = 2_000_000      # vertex-port pairs per block of the border propagation


def spread_deg(normals: list[np.ndarray], direction: np.ndarray) -> float:
    """Largest angle between a planned point's normal and the projection direction."""
    n = np.vstack(normals)
    return float(np.degrees(np.arccos(np.clip((n @ direction).min(), -1.0, 1.0))))


def plan(surface, loops, settings, flat_plan):
    """The projection plan `flat_plan`, or, when its normals spread past settings.split_angle,
    the region planned by sub-regions. Returns (plan, summary for the report)."""
    angle = settings.split_angle
    spread = spread_deg(flat_plan.normals, flat_plan.direction)
    summary = {"split": False, "split_angle_deg": angle, "spread_deg": round(spread, 2), "sub_regions": 1,
               "directions": [np.round(flat_plan.direction, 6).tolist()]}
    if not angle or spread <= angle:
        return flat_plan, summary
    # past arccos(1 / max width) the planar spacing stretches further than the widest bead
    # closes, so sub-regions are made that tight even when the split angle is looser
    target = min(angle, max(10.0, float(np.degrees(np.arccos(1.0 / settings.max_width_factor)))))
    try:
        region = build_region(surface, loops)
        weight = _vertex_areas(region)
        edges = _edges(region.triangles)
        label, dirs = partition(region.vertex_normals, weight, edges, target, MIN_SHARE * weight.sum())
        if len(dirs) == 1:
            return flat_plan, summary
        surface_plan = _plan_pieces(surface, FlatPieces(region, label, dirs, edges), settings, flat_plan.direction)
    except SliceInputError as exc:  # the one-direction plan stands; the report says why
        return flat_plan, {**summary, "not_split": str(exc)}
    worst = np.ones(len(dirs))
    np.minimum.at(worst, label, np.einsum("ij,ij->i", region.vertex_normals, dirs[label]))
    worst = np.degrees(np.arccos(np.clip(worst, -1.0, 1.0)))
    summary.update(split=True, sub_regions=len(dirs), target_deg=round(target, 2), directions=np.round(dirs, 6).tolist(),
                   max_angle_deg=np.round(worst, 2).tolist(),
                   area_mm2=np.round(np.bincount(label, weights=weight), 2).tolist())
    return surface_plan, summary


def _plan_pieces(surface, pieces: "FlatPieces", s, direction) -> geodesic.SurfacePlan:
    region, w = pieces.region, s.width
    pieces.distance = np.sign(region.distance) * pieces.flat_distance(np.vstack(region.samples))
    pattern = Pattern([Curve(np.vstack([b, b[:1]]), True, "boundary") for b in region.samples], [])
    if s.pattern == "contour":
        geodesic.lay_rings(pattern, pieces, w, None)
        nominal = geodesic.ring_spacing(pieces.distance.max(), w)
    else:
        geodesic.lay_zigzag(pattern, pieces, w, s.angle, s.perimeters, direction)
        nominal = w
    points = [densify(c.points, s.max_segment) for c in pattern.curves]
    for c, p in zip(pattern.curves, points):
        c.points = p
    # the points lie on the mesh; the smooth normal there, from the face under them
    allpts = np.vstack(points)
    _, near = pieces.vertex_tree.query(allpts)
    _, face, bary = surface.drop_onto(allpts, region.vertex_normals[near], lift=0.05)
    normals = np.split(surface.normals_at(face, bary), np.cumsum([len(p) for p in points])[:-1])
    return geodesic.SurfacePlan(pattern, points, normals, region, direction, nominal)


class FlatPieces:
    """The region seen through its sub-regions' projection planes: stands in for the
    SurfaceRegion (same vertices, loops and iso-lines) with distances in the piecewise-flat
    metric, so the surface planner lays its rings and scan-lines by it."""

    def __init__(self, region: SurfaceRegion, label: np.ndarray, directions: np.ndarray, edges: np.ndarray):
        self.region, self.label = region, label
        self.bases = np.stack([plane_basis(d) for d in directions])
        self.vertex_tree = cKDTree(region.vertices)
        cross = edges[label[edges[:, 0]] != label[edges[:, 1]]]
        both = np.vstack([cross, cross[:, ::-1]])
        # ports of sub-region i: the vertices across its border, where distance flows in from
        self.ports = [np.unique(both[label[both[:, 0]] == i, 1]) for i in range(len(directions))]

    def __getattr__(self, name):
        return getattr(self.region, name)

    def distance_from(self, curves, near: float = 0.0, closed=None) -> np.ndarray:
        """Piecewise-flat distance from curves given as full-mesh (face, barycentric) samples."""
        return self.flat_distance(np.vstack([self.region.surface.points_at(f, b) for f, b in curves]))

    def flat_distance(self, sources: np.ndarray) -> np.ndarray:
        """Per vertex: the shortest way to the sources, each stretch measured in the plane of the
        sub-region it crosses. Inside a sub-region that is the flat distance to its own sources or
        to a border vertex plus the distance found there; relaxed until the borders agree."""
        X, label = self.region.vertices, self.label
        src_label = label[self.vertex_tree.query(sources)[1]]
        D = np.full(len(X), np.inf)
        members = [np.flatnonzero(label == i) for i in range(len(self.bases))]
        flat = [X[m] @ B.T for m, B in zip(members, self.bases)]
        for i, B in enumerate(self.bases):
            own = sources[src_label == i]
            if len(own):
                D[members[i]] = cKDTree(own @ B.T).query(flat[i])[0]
        fresh = np.isfinite(D)
        for _ in range(4 * len(self.bases) + 4):
            # only vertices whose distance fell since they were last read can lower another's
            fell = np.zeros(len(X), dtype=bool)
            for i, B in enumerate(self.bases):
                ports = self.ports[i][fresh[self.ports[i]]]
                if len(ports):
                    cand = _min_plus(flat[i], X[ports] @ B.T, D[ports])
                    lower = cand < D[members[i]] - 1e-9
                    D[members[i][lower]] = cand[lower]
                    fell[members[i][lower]] = True
            if not fell.any():
                break
            fresh = fell
        return D


def _min_plus(points: np.ndarray, ports: np.ndarray, value: np.ndarray) -> np.ndarray:
    """min over ports of (value + flat distance), in blocks to bound memory."""
    out = np.empty(len(points))
    pp, qq = np.einsum("ij,ij->i", points, points), np.einsum("ij,ij->i", ports, ports)
    step = max(1, CHUNK // len(ports))
    for s in range(0, len(points), step):
        d2 = pp[s:s + step, None] + qq[None] - 2.0 * points[s:s + step] @ ports.T
        out[s:s + step] = (np.sqrt(np.maximum(d2, 0.0)) + value[None]).min(axis=1)
    return out


def partition(normals, weight, edges, max_angle_deg: float, min_weight: float):
    """Contiguous vertex labels and their unit directions (area-weighted mean normals) such that
    every normal lies within max_angle of its own direction, or MAX_PARTS pieces at the most."""
    cos_max = np.cos(np.radians(max_angle_deg))
    centres = _means(normals, weight, np.zeros(len(normals), dtype=int), 1)
    while True:
        lab = None
        for _ in range(LLOYD_STEPS):
            previous, lab = lab, np.argmax(normals @ centres.T, axis=1)
            if previous is not None and np.array_equal(lab, previous):
                break
            fresh = _means(normals, weight, lab, len(centres))
            centres = np.where(np.isfinite(fresh), fresh, centres)  # an emptied seed keeps its place
        lab = _contiguous(lab, edges, weight, min_weight)
        dirs = _means(normals, weight, lab, lab.max() + 1)
        cos_own = np.einsum("ij,ij->i", normals, dirs[lab])
        if cos_own.min() >= cos_max or len(dirs) >= MAX_PARTS or len(centres) >= MAX_PARTS:
            return lab, dirs
        centres = np.vstack([dirs, normals[np.argmin(cos_own)]])


def _means(normals, weight, lab, k) -> np.ndarray:
    """Unit weighted mean normal per label (NaN rows for empty labels)."""
    s = np.stack([np.bincount(lab, weights=weight * normals[:, c], minlength=k) for c in range(3)], axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return s / np.linalg.norm(s, axis=1, keepdims=True)


def _contiguous(lab, edges, weight, min_weight) -> np.ndarray:
    """Connected pieces of each label; pieces lighter than min_weight join the neighbouring piece
    they share the longest border with, the lightest first."""
    n = len(lab)
    a, b = edges[:, 0], edges[:, 1]
    same = lab[a] == lab[b]
    graph = sp.coo_matrix((np.ones(same.sum()), (a[same], b[same])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    area = np.bincount(comp, weights=weight)
    alone = np.zeros(len(area), dtype=bool)  # pieces with no neighbour to join (a detached bit of mesh)
    while True:
        alive = np.flatnonzero(area > 0)
        light = alive[(area[alive] < min_weight) & ~alone[alive]]
        if not len(light) or len(alive) == 1:
            break
        c = light[np.argmin(area[light])]
        ca, cb = comp[a], comp[b]
        border = np.concatenate([cb[(ca == c) & (cb != c)], ca[(cb == c) & (ca != c)]])
        if not len(border):
            alone[c] = True
            continue
        other = np.bincount(border).argmax()
        comp[comp == c] = other
        area[other] += area[c]
        area[c] = 0.0
    return np.unique(comp, return_inverse=True)[1]


def _edges(triangles: np.ndarray) -> np.ndarray:
    e = np.sort(np.vstack([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    n = int(triangles.max()) + 1
    key = np.unique(e[:, 0].astype(np.int64) * n + e[:, 1])
    return np.stack([key // n, key % n], axis=1)


def _vertex_areas(region: SurfaceRegion) -> np.ndarray:
    p = region.vertices[region.triangles]
    area = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1) / 6.0
    return np.bincount(region.triangles.ravel(), weights=np.repeat(area, 3), minlength=len(region.vertices))
