"""A tool-path turned into machine moves: inverse kinematics, subdivision, feed, extrusion and
travel. Pure arrays; the G-code writer (``kinematics.gcode``) only formats what is planned here.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from kinematics.errors import KinematicsError
from kinematics.extrusion import filament_length
from kinematics.feed import feed_words, move_times
from kinematics.rotation import apply
from kinematics.rotation_only import mergeable, rotation_only_mask, rotation_only_report
from kinematics.toolpath import Points, read_toolpath

MAX_PASSES = 8
SAFETY = 0.7  # aim subdivision below this share of the tolerance: deviation is not exactly ∝ L²


@dataclass
class Move:
    """One travel or retract move; ``pose`` None for a pure E move, ``z_only`` when the rest
    of the position may be unknown (the first move of a job)."""
    pose: np.ndarray | None
    e: float
    feed: float
    seconds: float
    z_only: bool = False


@dataclass
class PathPlan:
    index: int
    kind: str
    travel: list[Move]
    poses: np.ndarray  # (m, k): the bead's start pose, then the end of every move
    feed: np.ndarray  # (m - 1,)
    e: np.ndarray
    seconds: np.ndarray
    local: np.ndarray  # (m,) the tool-path file's point index of each pose, -1 for inserted

    def name(self, i: int) -> str:
        """Pose i in the tool-path file's terms."""
        if self.local[i] >= 0:
            return f"path {self.index} point {int(self.local[i])}"
        before = self.local[:i][self.local[:i] >= 0]
        return f"path {self.index} after point {int(before[-1]) if len(before) else 0}"


@dataclass
class Plan:
    paths: list[PathPlan]
    end: list[Move]
    points: Points  # subdivided, platter frame
    poses: np.ndarray
    report: dict = field(default_factory=dict)

    @property
    def seconds(self) -> float:
        return self.report["time_s"]


def subdivide(pts: Points, kin, tolerance: float, step: float):
    """Insert points until the machine's linear axis interpolation keeps the tip within
    ``tolerance`` of each straight segment and no rotary axis moves more than ``step``.

    The whole job is solved once; inserted points are solved next to their neighbours
    (``inverse_near``) and only the segments they make are measured again."""
    rotary = kin.rotary
    q = pts.tips
    poses = kin.inverse(q, pts.n, pts.starts, where=pts.where)
    seg = np.flatnonzero(pts.path[:-1] == pts.path[1:])  # segments to measure
    for _ in range(MAX_PASSES):
        if not len(seg):
            break
        P0, P1, q0, q1 = _take(poses, seg), _take(poses, seg + 1), _take(q, seg), _take(q, seg + 1)
        dev = kin.mid_deviation(P0, P1, q0, q1, SAFETY * tolerance)
        k = np.ceil(np.sqrt(dev / (SAFETY * tolerance)))
        if rotary.any():
            turn = np.abs(P1 - P0)[:, rotary].max(axis=1)
            k = np.maximum(k, np.ceil(turn / step - 1e-9))
        split = k > 1
        if not split.any():
            break
        counts = np.ones(len(pts.path), np.int64)
        counts[seg[split]] = k[split]
        pts, idx, t, new = _insert(pts, counts)
        i0 = idx[new]
        ref = poses[i0] + t[new][:, None] * (poses[i0 + 1] - poses[i0])
        q_new = pts.s[new] + pts.h[new][:, None] * pts.n[new]
        solved, bad = kin.inverse_near(q_new, pts.n[new], ref)
        poses, q = _take(poses, idx), _take(q, idx)
        poses[new], q[new] = solved, q_new
        # the segments the new points made: from each, and from the point before each
        seg = np.unique(np.r_[new, new - 1])
        if bad.any():  # an inserted point left the limits next to its neighbours: afresh
            poses = kin.inverse(q, pts.n, pts.starts, where=pts.where)
            seg = np.arange(len(q) - 1)
        elif rotary.any():
            poses, seg = _resolve_flips(poses, pts, kin, seg)
        seg = seg[pts.path[seg] == pts.path[seg + 1]]
    return pts, poses, np.flatnonzero(pts.path[:-1] == pts.path[1:])


def _take(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """a[idx] along the first axis; np.take is several times faster than fancy indexing."""
    return np.take(a, idx, axis=0)


def _resolve_flips(poses, pts: Points, kin, seg):
    """Solve again, whole, each path where a B step over 90° appeared among the new segments:
    there an inserted point's normal turned the other way round than its neighbours' B did
    (near the pole). Returns the poses and the segments to measure."""
    rotary = kin.rotary
    step = np.abs(poses[seg + 1] - poses[seg])[:, rotary].max(axis=1)
    flips = seg[(step > 90.0) & (pts.path[seg] == pts.path[seg + 1])]
    if not len(flips):
        return poses, seg
    starts = pts.starts
    ends = np.r_[starts[1:], len(pts.path)]
    redo = [seg]
    for k in np.unique(np.searchsorted(starts, flips, side="right") - 1):
        s, e = starts[k], ends[k]
        prev = poses[s - 1] if s > 0 else None
        poses[s:e] = kin.inverse(pts.tips[s:e], pts.n[s:e], [0], prev=prev,
                                 where=lambda i, s=s: pts.where(s + i))
        redo.append(np.arange(s, e - 1))
    return poses, np.unique(np.concatenate(redo))


def _insert(pts: Points, counts: np.ndarray):
    """Points with counts[i] - 1 new ones evenly after point i; (points, source index, t,
    indices of the new points)."""
    N = len(pts.path)
    idx = np.repeat(np.arange(N), counts)
    first = np.repeat(np.cumsum(counts) - counts, counts)
    t = (np.arange(len(idx)) - first) / np.repeat(counts, counts)
    j = np.minimum(idx + 1, N - 1)

    new = np.flatnonzero(t > 0)
    i0, i1, tn = idx[new], j[new], t[new]

    def lerp(a):
        out = _take(a, idx)
        tt = tn.reshape((-1,) + (1,) * (a.ndim - 1))
        out[new] = a[i0] + tt * (a[i1] - a[i0])
        return out

    n = lerp(pts.n)
    n[new] /= np.linalg.norm(n[new], axis=1)[:, None]
    local = _take(pts.local, idx)
    local[new] = -1
    out = Points(s=lerp(pts.s), n=n, w=lerp(pts.w), h=lerp(pts.h), v=lerp(pts.v),
                 path=_take(pts.path, idx), local=local, kinds=pts.kinds, layers=pts.layers)
    return out, idx, t, new


def plan_job(toolpath: dict, machine, placement=None, mesh=None) -> Plan:
    kin, cfg = machine.kinematics, machine.config
    motion = cfg.motion
    pts_in = read_toolpath(toolpath, placement)
    pts, poses, seg = subdivide(pts_in, kin, motion.tolerance, motion.max_rotary_step)
    # Quantise to what the G-code will say, and measure lengths, E and F from the tip path the
    # firmware will really follow: short rotation-heavy moves would otherwise carry the
    # rounding of their few microns into the bead width and speed.
    shift = np.zeros(poses.shape[1])
    if cfg.tool_offsets_by == "gcode":
        shift[:3] = machine.tool.offset
    poses = np.round(poses - shift, cfg.gcode.decimals) + shift
    q = kin.tips(poses)
    rot_before = int(rotation_only_mask(np.diff(poses, axis=0)[pts.path[1:] == pts.path[:-1]],
                                        kin.rotary).sum())
    n_subdivided = len(pts.path)
    if machine.flavour.rotation_only_stops:     # each such move is a stop there: as few as can be
        pts, poses, q = _merge_rotation_only(pts, poses, q, kin, motion)
        seg = np.flatnonzero(pts.path[:-1] == pts.path[1:])
    P0, P1, q0, q1 = _take(poses, seg), _take(poses, seg + 1), _take(q, seg), _take(q, seg + 1)
    dev = kin.mid_deviation(P0, P1, q0, q1, SAFETY * motion.tolerance, exact_worst=True)

    # per extrusion move (segment seg[i] -> seg[i] + 1)
    length = np.linalg.norm(q1 - q0, axis=1)
    speed = 0.5 * (pts.v[seg] + pts.v[seg + 1])
    delta = P1 - P0
    seconds, clamped = move_times(delta, length / speed, kin.max_speeds)
    e = filament_length(length, 0.5 * (pts.w[seg] + pts.w[seg + 1]), 0.5 * (pts.h[seg] + pts.h[seg + 1]),
                        machine.material.filament_diameter, machine.material.flow)
    feed = feed_words(delta, seconds, machine.feed_model, kin.rotary, e,
                      machine.flavour.motion.length_without_xyz)

    radius = max(float(np.linalg.norm(q, axis=1).max()), cfg.platter.diameter / 2.0)
    if mesh is not None:
        radius = max(radius, float(np.linalg.norm(_mesh_in_platter(mesh, placement), axis=1).max()))
    z_safe = kin.swing_height(radius) + motion.rotate_clearance
    warnings = []
    if z_safe > kin.lin_max[2]:
        warnings.append(f"safe swing height Z{z_safe:.1f} is above the Z limit {kin.lin_max[2]:g}; "
                        "large rotations happen at the Z limit")
        z_safe = float(kin.lin_max[2])
    traveller = _Traveller(machine, z_safe)

    ranges = list(zip(pts.starts, np.r_[pts.starts[1:], len(pts.path)]))
    move_of = np.full(len(pts.path), -1)
    move_of[seg] = np.arange(len(seg))
    firsts = np.array([s for s, _ in ranges])
    lasts = np.array([e - 1 for _, e in ranges])
    travels = traveller.between(poses[lasts[:-1]], poses[firsts], pts.path[firsts])
    paths = []
    for (s, e_), travel in zip(ranges, travels):
        p = int(pts.path[s])
        mv = move_of[s:e_ - 1]
        paths.append(PathPlan(index=p, kind=pts.kinds[p], travel=travel, poses=poses[s:e_],
                              feed=feed[mv], e=e[mv], seconds=seconds[mv], local=pts.local[s:e_]))
    end = traveller.finish(poses[lasts[-1]])

    travel_s = sum(m.seconds for pp in paths for m in pp.travel) + sum(m.seconds for m in end)
    rot = np.abs(delta[:, kin.rotary]).max(axis=0) if kin.rotary.any() else np.zeros(0)
    ratio = seconds / np.maximum(length / speed, 1e-300)
    report = {
        "machine": machine.name, "flavour": machine.flavour.name, "feed_model": machine.feed_model,
        "points_in": int(len(pts_in.path)), "points_out": int(len(pts.path)),
        "paths": len(paths), "extrusion_moves": int(len(seg)),
        "subdivision": {"tolerance_mm": motion.tolerance, "max_rotary_step_deg": motion.max_rotary_step,
                        "worst_deviation_mm": float(dev.max()) if len(dev) else 0.0,
                        "inserted_points": int(n_subdivided - len(pts_in.path))},
        "largest_step_deg": {kin.letters[j]: float(r) for j, r in zip(np.flatnonzero(kin.rotary), rot)},
        "feed": {"clamped_moves": int(clamped.sum()),
                 "worst_slowdown": float(ratio.max()) if len(ratio) else 1.0},
        "time_s": float(seconds.sum() + travel_s), "print_time_s": float(seconds.sum()),
        "filament_mm": float(e.sum()), "safe_z": z_safe, "warnings": warnings,
        "rotation_only": {"moves_before_merging": rot_before,
                          "merged_points": int(n_subdivided - len(pts.path)),
                          **rotation_only_report(delta, e, feed, seconds, machine)},
    }
    rot = report["rotation_only"]
    if rot["dwell_s"] > 0:
        warnings.append(f"{rot['moves']} extrusion moves rotate with no X/Y/Z motion: "
                        f"{machine.flavour.title} starts and stops each at zero speed, so the "
                        f"nozzle dwells {rot['dwell_s']:.1f} s longer there than planned")
    if report["subdivision"]["worst_deviation_mm"] > motion.tolerance:
        warnings.append(f"worst mid-segment deviation {dev.max():.4f} mm is above the tolerance "
                        f"{motion.tolerance:g} mm after {MAX_PASSES} subdivision passes")
    if clamped.any():
        i = int(np.argmax(clamped))
        warnings.append(f"{int(clamped.sum())} moves slowed to the axis speed limits (first at "
                        f"{pts.where(int(seg[i]))}, up to {ratio.max():.2f}x slower)")
    return Plan(paths=paths, end=end, points=pts, poses=poses, report=report)


def _merge_rotation_only(pts: Points, poses, q, kin, motion):
    """Rotation-only moves joined to a neighbour, pass by pass, where the tip path allows."""
    for _ in range(MAX_PASSES):
        drop = mergeable(poses, q, pts, kin, SAFETY * motion.tolerance, motion.max_rotary_step)
        if not drop.any():
            break
        keep = np.flatnonzero(~drop)
        pts = replace(pts, s=pts.s[keep], n=pts.n[keep], w=pts.w[keep], h=pts.h[keep],
                      v=pts.v[keep], path=pts.path[keep], local=pts.local[keep])
        poses, q = poses[keep], q[keep]
    return pts, poses, q


def _mesh_in_platter(mesh, placement) -> np.ndarray:
    from kinematics.toolpath import placement_matrix
    T = placement_matrix(placement)
    return apply(T[:3, :3], np.asarray(mesh.vertices, float)) + T[:3, 3]


class _Traveller:
    """Travel between beads: retract, lift along the tool axis (machine +Z), move, lower,
    unretract. Turning more than ``motion.small_rotation`` happens at the safe swing height."""

    def __init__(self, machine, z_safe: float):
        self.kin, self.m = machine.kinematics, machine.config.motion
        self.model = "all" if machine.feed_model == "all" else "xyz"  # travel runs in G94
        self.without_xyz = machine.flavour.motion.length_without_xyz
        self.z_safe = z_safe
        self.z_max = float(self.kin.lin_max[2])

    def _moves(self, a, b):
        """(seconds, F) of travel moves a -> b, rows."""
        delta = b - a
        req = np.linalg.norm(delta[:, :3], axis=1) / self.m.travel_speed
        t, _ = move_times(delta, req, self.kin.max_speeds)
        return t, feed_words(delta, t, self.model, self.kin.rotary, without_xyz=self.without_xyz)

    def _filament(self, sign: float) -> list[Move]:
        r = self.m.retract_length
        return [Move(None, sign * r, self.m.retract_speed * 60.0, r / self.m.retract_speed)] if r > 0 else []

    def _check(self, poses, names):
        i, why = self.kin.check_limits(poses)
        if i is not None:
            raise KinematicsError(f"{names[i]}: move outside the limits ({why})")

    def between(self, ends, starts, path_ids) -> list[list[Move]]:
        """The travel before each path: from the previous path's end (none before the first)."""
        lift, rot = self.m.travel_lift, self.kin.rotary
        names = [f"travel to path {p}" for p in path_ids]
        first = starts[0]
        z0 = min(max(self.z_safe, first[2] + lift), self.z_max)
        up0, over0 = first.copy(), first.copy()
        up0[2] = over0[2] = z0
        self._check(np.array([over0, first]), names)
        t0, f0 = self._moves(over0[None], first[None])
        # where the machine is before the first move is unknown: say the speeds outright
        z_feed = min(self.m.travel_speed, float(self.kin.max_speeds[2])) * 60.0
        out = [[Move(up0, 0.0, z_feed, 0.0, z_only=True), Move(over0, 0.0, self.m.travel_speed * 60.0, 0.0),
                Move(first.copy(), 0.0, float(f0[0]), float(t0[0]))]]
        if len(starts) == 1:
            return out
        nxt = starts[1:]
        turn = np.abs(nxt - ends)[:, rot].max(axis=1) if rot.any() else np.zeros(len(nxt))
        z = np.maximum(ends[:, 2], nxt[:, 2]) + lift
        z = np.where(turn > self.m.small_rotation, np.maximum(z, self.z_safe), z)
        z = np.minimum(z, self.z_max)
        up, over = ends.copy(), nxt.copy()
        up[:, 2] = over[:, 2] = z
        k = len(nxt)
        order = np.stack([up, over, nxt], axis=1).reshape(-1, ends.shape[1])
        self._check(order, [n for n in names[1:] for _ in range(3)])
        t, f = self._moves(np.stack([ends, up, over], 1).reshape(-1, ends.shape[1]), order)
        t, f = t.reshape(k, 3), f.reshape(k, 3)
        retract, unretract = self._filament(-1), self._filament(+1)
        for i in range(k):
            out.append(retract + [Move(up[i], 0.0, float(f[i, 0]), float(t[i, 0]), z_only=True),
                                  Move(over[i], 0.0, float(f[i, 1]), float(t[i, 1])),
                                  Move(nxt[i].copy(), 0.0, float(f[i, 2]), float(t[i, 2]))] + unretract)
        return out

    def finish(self, prev) -> list[Move]:
        up = prev.copy()
        up[2] = min(max(prev[2] + self.m.travel_lift, self.z_safe), self.z_max)
        t, f = self._moves(prev[None], up[None])
        return self._filament(-1) + [Move(up, 0.0, float(f[0]), float(t[0]), z_only=True)]
