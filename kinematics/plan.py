"""A tool-path turned into machine moves: inverse kinematics, subdivision, feed, extrusion and
travel. Pure arrays; the G-code writer (``kinematics.gcode``) only formats what is planned here.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kinematics.errors import KinematicsError
from kinematics.extrusion import filament_length
from kinematics.feed import feed_words, move_times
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
    ``tolerance`` of each straight segment and no rotary axis moves more than ``step``."""
    rotary = kin.rotary
    for _ in range(MAX_PASSES):
        q = pts.tips
        poses = kin.inverse(q, pts.n, pts.starts, where=pts.where)
        seg = np.flatnonzero(pts.path[:-1] == pts.path[1:])
        dev = kin.deviation(poses[seg], poses[seg + 1], q[seg], q[seg + 1], ts=(0.5,))
        k = np.ceil(np.sqrt(dev / (SAFETY * tolerance)))
        if rotary.any():
            turn = np.abs(poses[seg + 1] - poses[seg])[:, rotary].max(axis=1)
            k = np.maximum(k, np.ceil(turn / step - 1e-9))
        k = np.maximum(k, 1).astype(np.int64)
        if k.max() == 1:
            return pts, poses, seg
        pts = _insert(pts, seg, k)
    q = pts.tips
    poses = kin.inverse(q, pts.n, pts.starts, where=pts.where)
    return pts, poses, np.flatnonzero(pts.path[:-1] == pts.path[1:])


def _insert(pts: Points, seg: np.ndarray, k: np.ndarray) -> Points:
    N = len(pts.path)
    counts = np.ones(N, np.int64)
    counts[seg] = k
    idx = np.repeat(np.arange(N), counts)
    first = np.repeat(np.cumsum(counts) - counts, counts)
    t = (np.arange(len(idx)) - first) / np.repeat(counts, counts)
    j = np.minimum(idx + 1, N - 1)

    def lerp(a):
        tt = t.reshape((-1,) + (1,) * (a.ndim - 1))
        return a[idx] + tt * (a[j] - a[idx])

    n = lerp(pts.n)
    n /= np.linalg.norm(n, axis=1)[:, None]
    return Points(s=lerp(pts.s), n=n, w=lerp(pts.w), h=lerp(pts.h), v=lerp(pts.v),
                  path=pts.path[idx], local=np.where(t == 0, pts.local[idx], -1), kinds=pts.kinds)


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
    q, _ = kin.forward(poses)
    dev = kin.deviation(poses[seg], poses[seg + 1], q[seg], q[seg + 1])

    # per extrusion move (segment seg[i] -> seg[i] + 1)
    length = np.linalg.norm(q[seg + 1] - q[seg], axis=1)
    speed = 0.5 * (pts.v[seg] + pts.v[seg + 1])
    delta = poses[seg + 1] - poses[seg]
    seconds, clamped = move_times(delta, length / speed, kin.max_speeds)
    feed = feed_words(delta, seconds, machine.feed_model, kin.rotary)
    e = filament_length(length, 0.5 * (pts.w[seg] + pts.w[seg + 1]), 0.5 * (pts.h[seg] + pts.h[seg + 1]),
                        machine.material.filament_diameter, machine.material.flow)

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

    paths, prev = [], None
    move_of = np.full(len(pts.path), -1)
    move_of[seg] = np.arange(len(seg))
    for s, e_ in zip(pts.starts, np.r_[pts.starts[1:], len(pts.path)]):
        p = int(pts.path[s])
        travel = traveller.between(prev, poses[s], f"travel to path {p}")
        mv = move_of[s:e_ - 1]
        paths.append(PathPlan(index=p, kind=pts.kinds[p], travel=travel, poses=poses[s:e_],
                              feed=feed[mv], e=e[mv], seconds=seconds[mv]))
        prev = poses[e_ - 1]
    end = traveller.finish(prev)

    travel_s = sum(m.seconds for pp in paths for m in pp.travel) + sum(m.seconds for m in end)
    rot = np.abs(delta[:, kin.rotary]).max(axis=0) if kin.rotary.any() else np.zeros(0)
    ratio = seconds / np.maximum(length / speed, 1e-300)
    report = {
        "machine": machine.name, "flavour": machine.flavour.name, "feed_model": machine.feed_model,
        "points_in": int(len(pts_in.path)), "points_out": int(len(pts.path)),
        "paths": len(paths), "extrusion_moves": int(len(seg)),
        "subdivision": {"tolerance_mm": motion.tolerance, "max_rotary_step_deg": motion.max_rotary_step,
                        "worst_deviation_mm": float(dev.max()) if len(dev) else 0.0,
                        "inserted_points": int(len(pts.path) - len(pts_in.path))},
        "largest_step_deg": {kin.letters[j]: float(r) for j, r in zip(np.flatnonzero(kin.rotary), rot)},
        "feed": {"clamped_moves": int(clamped.sum()),
                 "worst_slowdown": float(ratio.max()) if len(ratio) else 1.0},
        "time_s": float(seconds.sum() + travel_s), "print_time_s": float(seconds.sum()),
        "filament_mm": float(e.sum()), "safe_z": z_safe, "warnings": warnings,
    }
    if report["subdivision"]["worst_deviation_mm"] > motion.tolerance:
        warnings.append(f"worst mid-segment deviation {dev.max():.4f} mm is above the tolerance "
                        f"{motion.tolerance:g} mm after {MAX_PASSES} subdivision passes")
    if clamped.any():
        i = int(np.argmax(clamped))
        warnings.append(f"{int(clamped.sum())} moves slowed to the axis speed limits (first at "
                        f"{pts.where(int(seg[i]))}, up to {ratio.max():.2f}x slower)")
    return Plan(paths=paths, end=end, points=pts, poses=poses, report=report)


def _mesh_in_platter(mesh, placement) -> np.ndarray:
    from kinematics.toolpath import placement_matrix
    T = placement_matrix(placement)
    return np.asarray(mesh.vertices, float) @ T[:3, :3].T + T[:3, 3]


class _Traveller:
    """Travel between beads: retract, lift along the tool axis (machine +Z), move, lower,
    unretract. Turning more than ``motion.small_rotation`` happens at the safe swing height."""

    def __init__(self, machine, z_safe: float):
        self.kin, self.m = machine.kinematics, machine.config.motion
        self.model = "all" if machine.feed_model == "all" else "xyz"  # travel runs in G94
        self.z_safe = z_safe
        self.z_max = float(self.kin.lin_max[2])

    def _move(self, a, b, z_only=False) -> Move:
        delta = (b - a)[None, :]
        req = np.linalg.norm(delta[:, :3], axis=1) / self.m.travel_speed
        t, _ = move_times(delta, req, self.kin.max_speeds)
        f = feed_words(delta, t, self.model, self.kin.rotary)
        return Move(pose=b.copy(), e=0.0, feed=float(f[0]), seconds=float(t[0]), z_only=z_only)

    def _filament(self, sign: float) -> list[Move]:
        r = self.m.retract_length
        return [Move(None, sign * r, self.m.retract_speed * 60.0, r / self.m.retract_speed)] if r > 0 else []

    def _check(self, poses, name):
        i, why = self.kin.check_limits(np.array(poses))
        if i is not None:
            raise KinematicsError(f"{name}: move outside the limits ({why})")

    def between(self, prev, nxt, name) -> list[Move]:
        lift = self.m.travel_lift
        if prev is None:
            z = min(max(self.z_safe, nxt[2] + lift), self.z_max)
            up, over = nxt.copy(), nxt.copy()
            up[2] = over[2] = z
            self._check([over, nxt], name)
            first = self._move(up, up, z_only=True)
            return [first, self._move(up, over), self._move(over, nxt)]
        turn = np.abs(nxt - prev)[self.kin.rotary].max() if self.kin.rotary.any() else 0.0
        z = max(prev[2], nxt[2]) + lift
        if turn > self.m.small_rotation:
            z = max(z, self.z_safe)
        z = min(z, self.z_max)
        up, over = prev.copy(), nxt.copy()
        up[2] = over[2] = z
        self._check([up, over, nxt], name)
        return (self._filament(-1) + [self._move(prev, up, z_only=True), self._move(up, over),
                                      self._move(over, nxt)] + self._filament(+1))

    def finish(self, prev) -> list[Move]:
        up = prev.copy()
        up[2] = min(max(prev[2] + self.m.travel_lift, self.z_safe), self.z_max)
        return self._filament(-1) + [self._move(prev, up, z_only=True)]
