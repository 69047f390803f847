"""G-code back into part-frame paths, for a preview: forward kinematics over the extruding moves.

    part_paths(machine, gcode_text) -> {"units": "mm", "frame": "part", "paths": [...], ...}

The same replay as ``verify`` (``kinematics.gcode_parse``, the machine's ``from_firmware`` and
``forward``, the G-code header's part placement), without a mesh to measure against: each run of
consecutive extruding moves is one path, its points the tool tip in the part frame (the shape of
a tool-path file, so a viewer draws it as one), each point's ``line`` the G-code line it ends,
so a viewer can draw what is printed so far. Vectorised over the moves.
"""
from __future__ import annotations

import numpy as np

from kinematics.errors import KinematicsError
from kinematics.gcode_parse import parse_gcode
from kinematics.machine import Machine, load_machine
from kinematics.rotation import apply
from kinematics.toolpath import placement_matrix


def model_moves(machine: Machine, mv, unset_at_home: bool = False):
    """The parsed moves as model poses: (start, end, indices of the extruding moves).

    Firmware values become model poses (tool offsets applied where the G-code selects tools);
    with ``unset_at_home`` an axis the G-code never sets (a three-axis file's A and B) is taken
    at 0, where homing leaves it, and so is a rotary axis until the G-code first sets it: a
    whole-part job's base is printed with A and B at home, before the conformal layers turn
    them (without this its base was left out of the preview)."""
    kin = machine.kinematics
    seq = np.vstack([mv.start[:1], mv.end]) if len(mv.end) else np.zeros((0, len(kin.axes)))
    if unset_at_home:
        rot = seq[:, kin.rotary]
        rot[np.isnan(rot)] = 0.0
        seq[:, kin.rotary] = rot
        seq[:, np.isnan(seq).all(axis=0)] = 0.0
    known = ~np.isnan(seq).any(axis=1)
    model = np.full_like(seq, np.nan)
    model[known] = kin.from_firmware(seq[known])
    if machine.config.tool_offsets_by == "gcode":
        offsets = {t.number: np.array(t.offset) for t in machine.config.tools}
        tools = np.r_[mv.tool[:1], mv.tool]
        tools[tools < 0] = machine.tool.number  # no T word: the machine's conformal tool
        for number, off in offsets.items():
            model[tools == number, :3] += off
    start, end = model[:-1], model[1:]
    moving = np.abs(end - start).max(axis=1) > 1e-9 if len(end) else np.zeros(0, bool)
    extruding = (mv.e > 1e-9) & moving & ~np.isnan(start).any(axis=1) & ~np.isnan(end).any(axis=1)
    return start, end, np.flatnonzero(extruding)


# mm a preview's chord may stray from its arc, finest first (None: every 10 degrees, as verify
# replays them): the finest that keeps the preview within its budget
PREVIEW_CHORD_MM = (None, 0.05, 0.1, 0.2, 0.5, 1.0, 1.5, 2.0)


def part_paths(machine, gcode_text: str, max_points: int = 400_000) -> dict:
    machine = machine if isinstance(machine, Machine) else load_machine(machine)
    kin = machine.kinematics
    # arcs as coarse chords as the move budget needs (verify's replay keeps every 10 degrees):
    # a base of 10^5 arcs is 1.85M chords at 10 degrees, past what a preview shows
    mv = parse_gcode(gcode_text, kin.letters, planar=True, chord_mm=PREVIEW_CHORD_MM,
                     max_moves=max_points)
    start, end, ix = model_moves(machine, mv, unset_at_home=True)
    if not len(ix):
        raise KinematicsError("G-code: no extruding moves to show")
    if len(ix) > max_points:
        raise KinematicsError(f"G-code: {len(ix)} extruding moves, more than a preview shows "
                              f"({max_points})")
    T = placement_matrix(mv.header.get("placement"))
    R, t = T[:3, :3], T[:3, 3]
    q0, _ = kin.forward(start[ix])
    q1, a1 = kin.forward(end[ix])
    p0, p1 = apply(R.T, q0 - t), apply(R.T, q1 - t)
    axis = apply(R.T, a1)
    # a path breaks where a move is not extruding (travel) or does not start where one ended
    gap = np.ones(len(ix), bool)
    gap[1:] = (np.diff(ix) != 1) | (np.linalg.norm(p0[1:] - p1[:-1], axis=1) > 1e-6)
    starts = np.flatnonzero(gap)
    # each path is its first move's start, then every move's end: all paths' points in one
    # array (path k's head at starts[k] + k), rounded and made lists once, then cut per path
    # (a base's 10^5 paths took 2 s of Python per path before)
    head = starts + np.arange(len(starts))
    at = np.arange(len(ix)) + np.cumsum(gap)      # where each move's end goes
    pts, nrm = np.empty((len(ix) + len(starts), 3)), np.empty((len(ix) + len(starts), 3))
    lines = np.empty(len(ix) + len(starts), np.int64)
    pts[head], pts[at] = p0[starts], p1
    nrm[head], nrm[at] = axis[starts], axis
    lines[head], lines[at] = mv.line[ix][starts] - 1, mv.line[ix]
    pts, nrm = np.round(pts, 4).tolist(), np.round(nrm, 4).tolist()
    lines = lines.tolist()
    cut = np.r_[head, len(lines)].tolist()
    paths = [{"kind": "gcode", "points": pts[a:b], "normals": nrm[a:b], "widths": [0.0] * (b - a),
              "lines": lines[a:b]} for a, b in zip(cut[:-1], cut[1:])]
    return {"units": "mm", "frame": "part", "paths": paths, "moves": int(len(ix)),
            "placement": None if mv.header.get("placement") is None else T.tolist(),
            "chord_mm": mv.header.get("chord_mm")}
