"""Replaying G-code through forward kinematics and measuring it against the surface.

    verify_gcode(mesh, machine, gcode_text, layer_height=0.2, toolpath=None) -> dict

Independent of the writer: the G-code text is parsed here (``kinematics.gcode_parse``) and
every extruding move is put back into the part frame by the machine's forward kinematics.
Figures, each with its worst value, its limit and where:

- ``offset_error_mm``: |tip height above the surface along the tool axis − layer height| (for
  a skin's layer k, − the layers below too: the tool-path file's path ``offset``, or the G-code's
  ``; layer k of N: surface offset X mm`` comments)
- ``axis_angle_deg``: tool axis against the surface normal (interpolated vertex normals of the
  mesh; against the tool-path file's normals when it is given)
- ``mid_segment_deviation_mm``: the tip's path between two poses (axes interpolated linearly)
  against the straight segment
- ``width_error``, ``speed_error`` (relative, only with the tool-path file): the bead width each
  move's E implies, and the tip speed its F implies, against the file's widths and speeds
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from kinematics.errors import KinematicsError
from kinematics.extrusion import implied_width
from kinematics.feed import move_seconds
from kinematics.gcode_parse import parse_gcode
from kinematics.machine import Machine, load_machine
from kinematics.replay import model_moves
from kinematics.rotation import apply
from kinematics.toolpath import placement_matrix, read_toolpath
from slicing.rays import first_hits

NEAREST = 12  # tool-path points looked at per tip
ALONG_COS = np.cos(np.radians(20.0))  # a move runs its own segment's way within 20 degrees
CROSSING_MM = 0.002  # segments this close to the nearest are all "here" (the G-code rounds to 0.001)

LIMITS = {"offset_error_mm": 0.01, "axis_angle_deg": 0.1, "mid_segment_deviation_mm": 0.01,
          "width_error": 0.005, "speed_error": 0.01}


def _surface_along(mesh, tips, axes):
    """Distance from each tip down its tool axis to the surface, and the interpolated surface
    normal there; a tip whose ray misses falls back to the nearest surface point."""
    import trimesh
    n = len(tips)
    dist = np.full(n, np.nan)
    normal = np.full((n, 3), np.nan)
    tri, bary = first_hits(mesh.vertices, mesh.faces, tips, -axes)
    ray = np.flatnonzero(tri >= 0)
    if len(ray):
        loc = np.einsum("ij,ijk->ik", bary[ray], mesh.triangles[tri[ray]])
        dist[ray] = np.linalg.norm(loc - tips[ray], axis=1)
        normal[ray] = _interpolated_normal(mesh, loc, tri[ray])
    miss = np.flatnonzero(np.isnan(dist))
    if len(miss):
        closest, d, tri = trimesh.proximity.closest_point(mesh, tips[miss])
        dist[miss] = d
        normal[miss] = _interpolated_normal(mesh, closest, tri)
    return dist, normal


def _interpolated_normal(mesh, points, tri):
    import trimesh
    bary = trimesh.triangles.points_to_barycentric(mesh.triangles[tri], points)
    nv = mesh.vertex_normals[mesh.faces[tri]]
    n = np.einsum("ij,ijk->ik", bary, nv)
    return n / np.linalg.norm(n, axis=1)[:, None]


def _angle(a, b):
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b)))


class _ToolpathIndex:
    """The tool-path file's tips as segments, to look up the width, height, speed and normal
    it asks for at any tip position."""

    def __init__(self, toolpath):
        pts = read_toolpath(toolpath)  # part frame
        self.q, self.p = pts.tips, pts
        self.tree = cKDTree(self.q)
        self.same_next = np.r_[pts.path[1:] == pts.path[:-1], False]

    def at(self, x, along=None):
        """What the file asks for at each point ``x``; ``along`` (the moves' directions), where
        given, tells a move's own segment from one its path crosses there."""
        _, near = self.tree.query(x, k=min(NEAREST, len(self.q)))
        near = near.reshape(len(x), -1)
        best_d = np.full(len(x), np.inf)
        seg, t = np.zeros(len(x), int), np.zeros(len(x))
        dists, widths, aligned = [], [], []
        # the segments either side of each of the nearest points: a closed loop's last point
        # sits on its first, and the nearest of the two need not be the right one
        for a in [near[:, c] + o for c in range(near.shape[1]) for o in (-1, 0)]:
            a = np.clip(a, 0, len(self.q) - 2)
            ok = self.same_next[a]
            d = self.q[a + 1] - self.q[a]
            u = np.clip(np.einsum("ij,ij->i", x - self.q[a], d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0, 1)
            dist = np.where(ok, np.linalg.norm(x - self.q[a] - u[:, None] * d, axis=1), np.inf)
            better = dist < best_d
            best_d, seg, t = np.where(better, dist, best_d), np.where(better, a, seg), np.where(better, u, t)
            dists.append(dist)
            if along is not None:
                aligned.append(np.einsum("ij,ij->i", d, along)
                               >= ALONG_COS * np.linalg.norm(d, axis=1) * np.linalg.norm(along, axis=1))
            widths.append(self.p.w[a] + u * (self.p.w[a + 1] - self.p.w[a]))
        p = self.p
        # where the file's path crosses itself (a zig-zag line's tail looping by a few
        # hundredths of a millimetre) a point lies on two segments within the G-code's
        # rounding, and geometry alone cannot tell which one a move runs along: every width
        # asked for there is one the move may rightly have -- unless the direction tells: a
        # move runs its own segment's way, and a tail folding back over it runs the other way
        dists, widths = np.array(dists), np.array(widths)
        here = dists <= best_d + CROSSING_MM
        if along is not None:
            own = here & np.array(aligned)
            here = np.where(own.any(axis=0), own, here)
        either = np.where(here, widths, np.nan)

        def lerp(v):
            tt = t.reshape((-1,) + (1,) * (v.ndim - 1))
            return v[seg] + tt * (v[seg + 1] - v[seg])

        n = lerp(p.n)
        return {"dist": best_d, "w": lerp(p.w), "w_either": either.T, "h": lerp(p.h), "v": lerp(p.v), "base": lerp(p.base),
                "n": n / np.linalg.norm(n, axis=1)[:, None]}


def _figure(values, limit, lines):
    if not len(values):
        return {"worst": 0.0, "mean": 0.0, "limit": limit, "ok": True, "moves": 0}
    i = int(np.nanargmax(values))
    worst = float(values[i])
    return {"worst": worst, "mean": float(np.nanmean(values)), "limit": limit,
            "ok": bool(worst <= limit) if limit is not None else True,
            "at_line": int(lines[i]), "moves": int(len(values))}


def verify_gcode(mesh, machine, gcode_text: str, layer_height: float | None = 0.2,
                 toolpath: dict | None = None, limits: dict | None = None) -> dict:
    machine = machine if isinstance(machine, Machine) else load_machine(machine)
    lim = {**LIMITS, **(limits or {})}
    kin = machine.kinematics
    mv = parse_gcode(gcode_text, kin.letters)
    header = mv.header
    if layer_height is None:
        layer_height = header.get("layer_height", 0.2)
    T = placement_matrix(header.get("placement"))

    # firmware values -> model poses (the sequence unwrapped as the firmware moves it)
    start, end, ix = model_moves(machine, mv)
    if not len(ix):
        raise KinematicsError("G-code: no extruding moves to verify")
    P0, P1 = start[ix], end[ix]
    lines = mv.line[ix]
    q0, _ = kin.forward(P0)
    q1, a1 = kin.forward(P1)
    dev = kin.deviation(P0, P1, q0, q1)
    length = np.linalg.norm(q1 - q0, axis=1)

    # into the part frame, where the mesh and the tool-path file live
    R, t = T[:3, :3], T[:3, 3]
    tip_part = apply(R.T, q1 - t)
    axis_part = apply(R.T, a1)
    mid_part = apply(R.T, 0.5 * (q0 + q1) - t)

    ref = _ToolpathIndex(toolpath) if toolpath is not None else None
    want_end = ref.at(tip_part) if ref else None
    want_mid = ref.at(mid_part, along=apply(R.T, q1 - q0)) if ref else None
    h_end = want_end["h"] if ref else np.full(len(ix), layer_height)
    h_mid = want_mid["h"] if ref else np.full(len(ix), layer_height)
    # a skin's layer k rides on the layers below: its surface lies their height above the part's
    base = want_end["base"] if ref else mv.base[ix]

    dist, surf_n = _surface_along(mesh, tip_part, axis_part)
    offset_err = np.abs(dist - (base + h_end))
    angle_mesh = _angle(axis_part, surf_n)
    angle = _angle(axis_part, want_end["n"]) if ref else angle_mesh

    mat = machine.material
    width = implied_width(mv.e[ix], length, h_mid, mat.filament_diameter, mat.flow)
    g94_model = "all" if machine.feed_model == "all" else "xyz"
    secs = np.where(mv.inverse_time[ix],
                    move_seconds(P1 - P0, mv.feed[ix], "inverse_time", kin.rotary),
                    move_seconds(P1 - P0, mv.feed[ix], g94_model, kin.rotary, mv.e[ix],
                                 machine.flavour.motion.length_without_xyz))
    speed = length / secs

    checks = {
        "offset_error_mm": _figure(offset_err, lim["offset_error_mm"], lines),
        "axis_angle_deg": _figure(angle, lim["axis_angle_deg"], lines),
        "mid_segment_deviation_mm": _figure(dev, lim["mid_segment_deviation_mm"], lines),
    }
    figures = {
        "axis_to_mesh_normal_deg": _figure(angle_mesh, None, lines),
        "implied_width_mm": {"min": float(width.min()), "max": float(width.max()),
                             "mean": float(width.mean())},
        "implied_speed_mm_s": {"min": float(speed.min()), "max": float(speed.max()),
                               "mean": float(speed.mean())},
    }
    if ref:
        checks["width_error"] = _figure(np.nanmin(np.abs(width[:, None] / want_mid["w_either"] - 1), axis=1),
                                        lim["width_error"], lines)
        # A move slower than asked because an axis runs at its configured top speed is the
        # machine's limit (the job report counts those), not a wrong F.
        at_limit = (np.abs(P1 - P0) / secs[:, None] / kin.max_speeds).max(axis=1) > 0.99
        slow = speed / want_mid["v"] - 1
        err = np.where(at_limit & (slow < 0), 0.0, np.abs(slow))
        checks["speed_error"] = _figure(err, lim["speed_error"], lines)
        figures["speed_limited_moves"] = {"moves": int(at_limit.sum()),
                                          "worst_slowdown": float((want_mid["v"] / speed).max())}
        figures["tip_to_toolpath_mm"] = _figure(want_end["dist"], None, lines)
    return {"ok": all(c["ok"] for c in checks.values()), "machine": machine.name,
            "extruding_moves": int(len(ix)), "layer_height": layer_height,
            "checks": checks, "figures": figures}


def require_verified(mesh, machine, gcode_text: str, layer_height: float | None = 0.2,
                     toolpath=None) -> dict:
    """The last step of slicing: the G-code replayed as ``c5x verify`` would; a KinematicsError
    naming every broken check (worst value, limit, G-code line) when it would not pass, so no
    G-code that verify rejects is ever written. The verify result otherwise."""
    result = verify_gcode(mesh, machine, gcode_text, layer_height=layer_height, toolpath=toolpath)
    if not result["ok"]:
        broken = [f"{name} worst {c['worst']:.4g} (limit {c['limit']:g}) at G-code line "
                  f"{c.get('at_line')}" for name, c in result["checks"].items() if not c["ok"]]
        raise KinematicsError("the G-code does not pass its own check (c5x verify): "
                              + "; ".join(broken))
    return result
