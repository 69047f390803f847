"""Does the print head hit the part or the platter anywhere in the job?

The head is a few simple solids (``head.solids``: nozzle cone, heater block, carriage) in the
head frame: origin at the nozzle tip, axes parallel to the machine's. At each checked pose the
part (mesh vertices, refined to ``SAMPLE_MM``) and the platter (points on its top face and rim)
are carried into the head frame and tested against the solids; the head's own surface samples
are tested against the platter disc too, which catches a solid edge-on to the platter. A skin of
several layers is checked against the part plus the layers below: each layer's poses (and the
travel to it) against the tops of the beads printed before it.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from kinematics.rotation import apply
from kinematics.toolpath import placement_matrix

SAMPLE_MM = 1.0  # spacing of surface samples, part and platter, near small solids
COARSE_MM = 4.0  # ... and near large ones (ball radius above LARGE_MM): carriage, fan ducts
LARGE_MM = 10.0
POSE_STEP_MM = 1.0  # tip travel between checked poses along a bead
POSE_STEP_DEG = 5.0  # rotation between checked poses
TRAVEL_SAMPLES = 8  # poses checked along each travel move
BEAD_TOP_MARGIN = 0.02  # mm: the layers below are checked this much under their beads' tops


def _inside(solid, x: np.ndarray, clearance: float) -> np.ndarray:
    """Penetration depth (> 0 inside) of head-frame points x in one solid."""
    if solid.type == "box":
        lo, hi = np.array(solid.min) - clearance, np.array(solid.max) + clearance
        return np.minimum(x - lo, hi - x).min(axis=1)
    z = x[:, 2]
    rho = np.hypot(x[:, 0] - solid.centre[0], x[:, 1] - solid.centre[1])
    z0, z1 = solid.z0 - clearance, solid.z1 + clearance
    if solid.type == "cone":
        z0 = solid.z0  # the nozzle's tip face rides a layer above the surface by design
        f = np.clip((z - solid.z0) / (solid.z1 - solid.z0), 0.0, 1.0)
        r = solid.r0 + f * (solid.r1 - solid.r0) + clearance
    else:
        r = solid.r0 + clearance
    return np.minimum(np.minimum(z - z0, z1 - z), r - rho)


def _bounding_ball(solid, clearance: float):
    if solid.type == "box":
        lo, hi = np.array(solid.min), np.array(solid.max)
        return (lo + hi) / 2, np.linalg.norm(hi - lo) / 2 + clearance
    c = np.array([solid.centre[0], solid.centre[1], (solid.z0 + solid.z1) / 2])
    r = max(solid.r0, solid.r1 if solid.r1 is not None else 0.0)
    return c, np.hypot(r, (solid.z1 - solid.z0) / 2) + clearance


def _thin(points: np.ndarray, spacing: float) -> np.ndarray:
    """One point per cube of side ``spacing``."""
    k = np.floor(points / spacing).astype(np.int64)
    k -= k.min(axis=0)
    key = (k[:, 0] * (k[:, 1].max() + 1) + k[:, 1]) * (k[:, 2].max() + 1) + k[:, 2]
    _, first = np.unique(key, return_index=True)
    return points[np.sort(first)]


def _solid_samples(solid) -> np.ndarray:
    """Points on the solid's surface, about SAMPLE_MM apart."""
    if solid.type == "box":
        lo, hi = np.array(solid.min), np.array(solid.max)
        axes = [np.linspace(lo[i], hi[i], max(2, int(np.ceil((hi[i] - lo[i]) / SAMPLE_MM)) + 1))
                for i in range(3)]
        g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        on = np.isclose(g, lo).any(axis=1) | np.isclose(g, hi).any(axis=1)
        return g[on]
    r1 = solid.r1 if solid.type == "cone" else solid.r0
    zs = np.linspace(solid.z0, solid.z1, max(2, int(np.ceil((solid.z1 - solid.z0) / SAMPLE_MM)) + 1))
    pts = []
    for z in zs:
        r = solid.r0 + (z - solid.z0) / (solid.z1 - solid.z0) * (r1 - solid.r0)
        k = max(8, int(np.ceil(2 * np.pi * r / SAMPLE_MM)))
        a = np.linspace(0, 2 * np.pi, k, endpoint=False)
        pts.append(np.column_stack([solid.centre[0] + r * np.cos(a), solid.centre[1] + r * np.sin(a),
                                    np.full(k, z)]))
    return np.vstack(pts)


def _platter_samples(diameter: float) -> np.ndarray:
    R = diameter / 2
    g = np.arange(-R, R + 1e-9, SAMPLE_MM)
    xx, yy = np.meshgrid(g, g)
    top = np.column_stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)])
    top = top[np.hypot(top[:, 0], top[:, 1]) <= R]
    k = int(np.ceil(2 * np.pi * R / SAMPLE_MM))
    a = np.linspace(0, 2 * np.pi, k, endpoint=False)
    rim = np.column_stack([R * np.cos(a), R * np.sin(a), np.zeros(k)])
    return np.vstack([top, rim])


def _part_samples(mesh, placement) -> np.ndarray:
    import trimesh
    T = placement_matrix(placement)
    v, f = np.asarray(mesh.vertices, float), np.asarray(mesh.faces)
    tri = v[f]
    long = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1) > SAMPLE_MM
    if long.any():  # only the big facets need refining: flat sides, bottoms
        extra, _ = trimesh.remesh.subdivide_to_size(v, f[long], max_edge=SAMPLE_MM, max_iter=10)
        v = np.vstack([v, extra])
    return apply(T[:3, :3], v) + T[:3, 3]


def _checked_poses(plan, kin):
    """Poses to check, in job order, with (path plan, pose index) for each, or (None, path
    index) for travel, named only when reported."""
    poses, names = [], []
    prev = None  # where the machine is; unknown before the first move
    for pp in plan.paths:
        for m in pp.travel:
            if m.pose is None:
                continue
            if prev is not None:
                t = np.linspace(0, 1, TRAVEL_SAMPLES)[:, None]
                poses.append(prev + t * (m.pose - prev))
                names += [(None, pp.index)] * TRAVEL_SAMPLES
            prev = m.pose
        P = pp.poses
        tips, _ = kin.forward(P)
        step = np.linalg.norm(np.diff(tips, axis=0), axis=1) / POSE_STEP_MM
        if kin.rotary.any():
            step = np.maximum(step, np.abs(np.diff(P, axis=0))[:, kin.rotary].max(axis=1) / POSE_STEP_DEG)
        keep = np.r_[True, np.diff(np.floor(np.cumsum(np.r_[0.0, step]))) > 0]
        keep[-1] = True
        idx = np.flatnonzero(keep)
        poses.append(P[idx])
        names += [(pp, int(i)) for i in idx]
        prev = P[-1]
    return np.vstack(poses), names


def _reach_up(kin, poses, tip_M, what, pts, platter):
    """Per pose, the highest head-frame z the target can reach: a cheap bound that rules out
    the solids sitting higher (carriage, heater block) for most poses."""
    if what == "part":
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        centre, r = (lo + hi) / 2, np.linalg.norm(hi - lo) / 2
        return (kin.place(np.broadcast_to(centre, (len(poses), 3)), poses) - tip_M)[:, 2] + r
    R, th = platter
    o = kin.place(np.zeros((len(poses), 3)), poses)
    nu = kin.place(np.broadcast_to([0.0, 0.0, 1.0], (len(poses), 3)), poses) - o
    spread = R * np.sqrt(np.clip(1.0 - nu[:, 2] ** 2, 0.0, None))
    return np.maximum(o[:, 2], o[:, 2] - th * nu[:, 2]) - tip_M[:, 2] + spread


def _solid_bottom(solid, clearance: float) -> float:
    return (solid.min[2] if solid.type == "box" else solid.z0) - clearance


def _layers_below(plan, names) -> list:
    """For a skin of several layers: the beads already printed below each layer (their tops, the
    tips' path), checked against the poses of that layer and the travel to it."""
    pts = plan.points
    if not pts.layers:
        return []
    of_path = {p: v[0] for p, v in pts.layers.items()}
    pose_layer = np.array([of_path.get(pp.index if pp is not None else k, 1) for pp, k in names])
    point_layer = pts.layer
    # a bead's top is where the nozzle's face rode: leaving its last bead, the nozzle touches it
    tips = pts.s + (pts.h - BEAD_TOP_MARGIN)[:, None] * pts.n
    return [(f"layers below layer {L}", tips[point_layer < L], pose_layer == L)
            for L in sorted(set(of_path.values())) if L > 1 and (point_layer < L).any()]


def check_collisions(plan, machine, mesh=None, placement=None) -> dict:
    head = machine.config.head
    kin = machine.kinematics
    if not head.solids:
        return {"checked_poses": 0, "first": None, "skipped": "no head solids in the machine config"}
    poses, names = _checked_poses(plan, kin)
    R, th = machine.config.platter.diameter / 2, machine.config.platter.thickness
    targets = [("platter", _platter_samples(machine.config.platter.diameter), None)]
    if mesh is not None:
        targets.insert(0, ("part", _part_samples(mesh, placement), None))
    targets += _layers_below(plan, names)
    tip_M = poses[:, :3]
    reach = [_reach_up(kin, poses, tip_M, "platter" if what == "platter" else "part", pts, (R, th))
             for what, pts, _ in targets]
    c = head.clearance
    hits = []  # (pose index, solid, with, depth)
    thinned = {}
    for solid in head.solids:
        centre, radius = _bounding_ball(solid, c)
        spacing = COARSE_MM if radius > LARGE_MM else SAMPLE_MM
        bottom = _solid_bottom(solid, c)
        for j, (what, pts, rows) in enumerate(targets):
            up = reach[j] > bottom
            if rows is not None:
                up &= rows
            rows_in = np.flatnonzero(up)
            if not len(rows_in):
                continue
            if (j, spacing) not in thinned:
                thinned[j, spacing] = _thin(pts, spacing / 2)
            pts = thinned[j, spacing]
            centres_P = kin.unplace(tip_M[rows_in] + centre, poses[rows_in])
            lists = cKDTree(pts).query_ball_point(centres_P, radius)
            counts = np.fromiter((len(x) for x in lists), np.int64, len(lists))
            if not counts.any():
                continue
            cand = np.concatenate([np.asarray(x, np.int64) for x in lists if len(x)])
            row = np.repeat(rows_in, counts)
            depth = _inside(solid, kin.place(pts[cand], poses[row]) - tip_M[row], c)
            if (depth > 0).any():
                i = int(np.argmax(depth > 0))
                hits.append((int(row[i]), solid.name, what, float(depth[row == row[i]].max())))
        # the head's own surface against the platter disc (edge-on contacts), for the poses
        # where the platter reaches up to the solid at all
        near = np.flatnonzero(reach[[t[0] for t in targets].index("platter")] > bottom)
        samples = _thin(_solid_samples(solid), spacing)
        for start in range(0, len(near), 1024):
            rows = np.repeat(near[start:start + 1024], len(samples))
            x = tip_M[rows] + np.tile(samples, (len(near[start:start + 1024]), 1))
            x_P = kin.unplace(x, poses[rows])
            depth = np.minimum(np.minimum(-x_P[:, 2], x_P[:, 2] + th), R - np.hypot(x_P[:, 0], x_P[:, 1])) + c
            if (depth > 1e-6).any():
                k = int(np.argmax(depth > 1e-6))
                hits.append((int(rows[k]), solid.name, "platter", float(depth[rows == rows[k]].max())))
                break
    first = None
    if hits:
        i, solid, what, depth = min(hits)
        pp, k = names[i]
        where = f"travel to path {k}" if pp is None else pp.name(k)
        first = {"where": where, "solid": solid, "with": what, "depth_mm": depth,
                 "pose": np.round(kin.to_firmware(poses[i:i + 1])[0], 4).tolist()}
    return {"checked_poses": int(len(poses)), "first": first,
            "solids": [s.name for s in head.solids], "part_checked": mesh is not None}


def check_poses(machine, poses: np.ndarray, mesh=None, placement=None) -> np.ndarray:
    """Rows of ``poses`` (model poses, each on its own: a probe's, not a path's) at which a head
    solid reaches into the part (``mesh`` placed by ``placement``) or the platter; the nozzle
    tip's own face may rest on a surface, as a probe's tip does at its touch."""
    head = machine.config.head
    kin = machine.kinematics
    poses = np.atleast_2d(np.asarray(poses, float))
    if not head.solids or not len(poses):
        return np.zeros(0, np.int64)
    targets = [_platter_samples(machine.config.platter.diameter)]
    if mesh is not None:
        targets.append(_part_samples(mesh, placement))
    tip_M = poses[:, :3]
    bad = np.zeros(len(poses), bool)
    for solid in head.solids:
        centre, radius = _bounding_ball(solid, head.clearance)
        spacing = COARSE_MM if radius > LARGE_MM else SAMPLE_MM
        centres_P = kin.unplace(tip_M + centre, poses)
        for pts in targets:
            pts = _thin(pts, spacing / 2)
            lists = cKDTree(pts).query_ball_point(centres_P, radius)
            counts = np.fromiter((len(x) for x in lists), np.int64, len(lists))
            if not counts.any():
                continue
            cand = np.concatenate([np.asarray(x, np.int64) for x in lists if len(x)])
            row = np.repeat(np.arange(len(poses)), counts)
            depth = _inside(solid, kin.place(pts[cand], poses[row]) - tip_M[row], head.clearance)
            bad[row[depth > 1e-6]] = True
    return np.flatnonzero(bad)
