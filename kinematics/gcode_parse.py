"""Reading G-code back: what the firmware would do with each move (verify's input).

Deliberately independent of the writer: it reads the text the way a firmware does (modal
G90/G91, M82/M83, G92, G93/G94, tool selection), knowing only the machine's axis letters; the
words are read by the one tokenizer (:mod:`kinematics.gcode_words`).
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass

import numpy as np

from kinematics import gcode_words
from kinematics.errors import KinematicsError

# the writer's marker before each layer of a skin (kinematics/gcode.py)
LAYER_MARK = re.compile(r"^\s*;\s*layer (\d+) of (\d+): surface offset ([-+0-9.eE]+) mm")


@dataclass
class Moves:
    start: np.ndarray  # (M, k) firmware axis values before each move (NaN where unknown)
    end: np.ndarray  # (M, k)
    e: np.ndarray  # (M,) relative extrusion
    feed: np.ndarray  # (M,) F in force
    inverse_time: np.ndarray  # (M,) bool: G93 in force
    tool: np.ndarray  # (M,) selected tool number (-1: none)
    line: np.ndarray  # (M,) 1-based line numbers
    header: dict
    base: np.ndarray | None = None  # (M,) surface offset of the skin's layer each move is in, mm


def read_header(lines) -> dict:
    """What a c5xd file says of itself in its first 200 lines: its placement and layer height."""
    out = {}
    for raw in lines[:200]:
        s = raw.strip().lstrip(";").strip()
        if s.startswith("placement:"):
            try:
                out["placement"] = np.array(json.loads(s.split(":", 1)[1]), float)
            except (ValueError, TypeError):
                raise KinematicsError(f"G-code header: unreadable placement line {raw.strip()!r}") from None
        elif s.startswith("layer_height ="):
            out["layer_height"] = float(s.split("=", 1)[1])
    return out


ARC_STEP_DEG = 10.0   # an arc's chords turn by at most this


MAX_CHORD_DEG = 120.0  # with a chord tolerance: a whole circle is still three chords


def _sweeps(a, b, ij, clockwise):
    """Each arc's centre (K, 2), start angle, and sweep (radians, a whole circle where the
    start is the end)."""
    c = a[:, :2] + np.asarray(ij, float).reshape(-1, 2)
    cw = np.asarray(clockwise, bool).reshape(-1)
    t0 = np.arctan2(a[:, 1] - c[:, 1], a[:, 0] - c[:, 0])
    t1 = np.arctan2(b[:, 1] - c[:, 1], b[:, 0] - c[:, 0])
    sweep = np.where(cw, t0 - t1, t1 - t0) % (2 * np.pi)
    sweep[sweep < 1e-9] = 2 * np.pi      # the same start and end: a whole circle
    return c, cw, t0, sweep


def arc_counts(a, b, ij, clockwise, chord_mm: float | None = None) -> np.ndarray:
    """How many points ``arc_chords`` gives each arc: every ARC_STEP_DEG, or with ``chord_mm``
    as many as keep each chord within chord_mm of its arc (a preview's coarser chords: never
    finer than ARC_STEP_DEG, never coarser than MAX_CHORD_DEG)."""
    a, b = np.asarray(a, float).reshape(-1, 3), np.asarray(b, float).reshape(-1, 3)
    c, _, _, sweep = _sweeps(a, b, ij, clockwise)
    if chord_mm is None:
        return np.maximum(2, (np.degrees(sweep) / ARC_STEP_DEG).astype(np.int64) + 1)
    r = np.hypot(a[:, 0] - c[:, 0], a[:, 1] - c[:, 1])
    # a chord turning by s strays r (1 - cos(s / 2)) from its arc
    step = 2 * np.arccos(np.clip(1 - chord_mm / np.maximum(r, 1e-9), -1.0, 1.0))
    step = np.clip(step, np.radians(ARC_STEP_DEG), np.radians(MAX_CHORD_DEG))
    return np.ceil(sweep / step - 1e-9).astype(np.int64) + 1


def arc_chords(a, b, ij, clockwise, chord_mm: float | None = None):
    """Points along G2/G3 arcs in the XY plane, all at once: arc k from a[k] to b[k] about
    a[k] + ij[k], every ARC_STEP_DEG at most (or as ``arc_counts`` says for ``chord_mm``), z
    interpolated linearly, a and b included.
    Returns (points (sum n, 3), n (K,)): arc k's points are the n[k] rows after those of the
    arcs before it. One numpy pass: a slicer's base has 10^5 arcs."""
    a, b = np.asarray(a, float).reshape(-1, 3), np.asarray(b, float).reshape(-1, 3)
    c, cw, t0, sweep = _sweeps(a, b, ij, clockwise)
    n = arc_counts(a, b, ij, clockwise, chord_mm)
    arc = np.repeat(np.arange(len(n)), n)
    first = np.cumsum(n) - n
    f = (np.arange(len(arc)) - first[arc]) / (n[arc] - 1)   # 0 .. 1 along each arc
    t = t0[arc] + np.where(cw[arc], -1.0, 1.0) * sweep[arc] * f
    r = np.hypot(a[:, 0] - c[:, 0], a[:, 1] - c[:, 1])[arc]
    z = a[arc, 2] + (b[arc, 2] - a[arc, 2]) * f
    return np.column_stack([c[arc, 0] + r * np.cos(t), c[arc, 1] + r * np.sin(t), z]), n


def arc_points(a, b, i, j, clockwise):
    """One arc's points (``arc_chords`` of one arc), as a list of rows."""
    return list(arc_chords(a, b, [(i, j)], [clockwise])[0])


def parse_gcode(text: str, letters: tuple[str, ...], planar: bool = False,
                chord_mm: tuple[float, ...] = (), max_moves: int | None = None) -> Moves:
    """The moves of a G-code file. c5xd's own files are straight moves with relative E (the
    spec's); ``planar`` also reads what slicers write for a flat part (an uploaded job, a
    whole-part job's base): arcs become chords, absolute E (M82) becomes each move's share.
    ``chord_mm`` (a preview's, finest first): the arcs' chords within the first of these
    tolerances that keeps the moves within ``max_moves`` (the last if none does); without,
    every ARC_STEP_DEG. The tolerance taken is ``header["chord_mm"]``."""
    letters = tuple(L.upper() for L in letters)
    col = {L: j for j, L in enumerate(letters)}
    pos = np.full(len(letters), np.nan)
    absolute, e_relative, g93, feed, tool = True, False, False, np.nan, -1
    starts, ends, es, feeds, inv, tools, nums, bases = [], [], [], [], [], [], [], []
    arc_of, arc_ij, arc_cw = [], [], []   # per move: its arc's index (-1: a line); the arcs
    xyz = [col.get(L) for L in "XYZ"]
    base, e_last = 0.0, 0.0
    lines = text.splitlines()
    for num, raw in enumerate(lines, 1):
        head, args = gcode_words.read(raw)
        if not head:
            mark = LAYER_MARK.match(raw) if "layer" in raw else None
            if mark:
                base = float(mark.group(3))
            continue
        letter, code = head[0], head[1:]
        if code[:1] not in "-0123456789":   # an extended (Klipper) command: no motion
            continue
        if letter == "T":
            tool = int(code)
            continue
        if letter == "M":
            code = int(float(code))
            if code == 82:
                e_relative = False
            elif code == 83:
                e_relative = True
            continue
        if letter != "G":
            continue
        g = float(code)
        arc = g in (2.0, 3.0)
        if arc and not planar:
            raise KinematicsError(f"G-code line {num}: arcs (G2/G3) cannot be replayed; the "
                                  "spec's G-code is straight moves")
        if g in (0.0, 1.0) or arc:
            new = pos.copy()
            e = 0.0
            for L, v in args.items():
                if L in col:
                    new[col[L]] = v if absolute else new[col[L]] + v
                elif L == "E":
                    if not e_relative:
                        if not planar:
                            raise KinematicsError(f"G-code line {num}: extrusion with M82 (absolute "
                                                  "E) in force; the spec's G-code is relative (M83)")
                        v, e_last = v - e_last, v
                    e = v
                elif L == "F":
                    feed = v
            ij = {L: args[L] for L in "IJ" if L in args}
            if arc and ij and None not in xyz and not np.isnan(pos[xyz]).any():
                # chords made after the loop, all arcs in one pass
                arc_of.append(len(arc_ij))
                arc_ij.append((ij.get("I", 0.0), ij.get("J", 0.0)))
                arc_cw.append(g == 2.0)
            else:   # a line, or an arc whose start is unknown (drawn as its chord)
                arc_of.append(-1)
            starts.append(pos)
            ends.append(new)
            es.append(e)
            feeds.append(feed)
            inv.append(g93)
            tools.append(tool)
            nums.append(num)
            bases.append(base)
            pos = new
        elif g == 90.0:
            absolute = True
        elif g == 91.0:
            absolute = False
        elif g == 92.0:
            for L, v in args.items():
                if L == "E":
                    e_last = v
                elif L in col:
                    pos = pos.copy()
                    pos[col[L]] = v
        elif g == 93.0:
            g93 = True
        elif g == 94.0:
            g93 = False
        elif g == 28.0:
            pos = np.full(len(letters), np.nan)  # homed: where exactly is the firmware's business
    k = len(letters)
    moves = Moves(start=np.array(starts, float).reshape(-1, k), end=np.array(ends, float).reshape(-1, k),
                  e=np.array(es, float), feed=np.array(feeds, float), inverse_time=np.array(inv, bool),
                  tool=np.array(tools, int), line=np.array(nums, int), header=read_header(lines),
                  base=np.array(bases, float))
    if not arc_ij:
        return moves
    arc_of = np.array(arc_of, np.int64)
    tol = None
    if chord_mm:
        arcs = np.flatnonzero(arc_of >= 0)
        laying = moves.e > 1e-9   # what a preview draws: the extruding moves
        lines = int(laying[arc_of < 0].sum())
        for tol in chord_mm:
            n = arc_counts(moves.start[arcs][:, xyz], moves.end[arcs][:, xyz], arc_ij, arc_cw, tol)
            if max_moves is None or lines + int((n - 1)[laying[arcs]].sum()) <= max_moves:
                break
        moves.header["chord_mm"] = tol
    return _arcs_as_chords(moves, arc_of, arc_ij, arc_cw, xyz, tol)


def _arcs_as_chords(mv: Moves, arc_of: np.ndarray, ij: list, cw: list, xyz: list,
                    chord_mm: float | None = None) -> Moves:
    """Each arc move as its chords (``arc_chords``), in place, the rest of the moves as they
    are: a chord keeps its arc's other axes (those of its start), line, feed and tool, and a
    share of its E; the last chord ends where the arc does."""
    arcs = np.flatnonzero(arc_of >= 0)     # the arc moves, in the order of their arc indices
    pts, n = arc_chords(mv.start[arcs][:, xyz], mv.end[arcs][:, xyz], ij, cw, chord_mm)
    count = np.ones(len(arc_of), np.int64)
    count[arcs] = n - 1
    move = np.repeat(np.arange(len(arc_of)), count)     # each chord's (or line's) move
    q = np.arange(len(move)) - np.repeat(np.cumsum(count) - count, count)   # chord in its move
    start, end = mv.start[move], mv.end[move]
    rows = np.flatnonzero(arc_of[move] >= 0)
    k = arc_of[move[rows]]
    p = (np.cumsum(n) - n)[k] + q[rows]    # the chord's first point in pts
    start[np.ix_(rows, xyz)] = pts[p]
    inner = rows[q[rows] < n[k] - 2]       # chords before the arc's last
    end[inner] = mv.start[move[inner]]
    end[np.ix_(inner, xyz)] = pts[p[q[rows] < n[k] - 2] + 1]
    return Moves(start=start, end=end, e=mv.e[move] / count[move], feed=mv.feed[move],
                 inverse_time=mv.inverse_time[move], tool=mv.tool[move], line=mv.line[move],
                 header=mv.header, base=mv.base[move])
