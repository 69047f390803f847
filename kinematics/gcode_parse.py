"""Reading G-code back: what the firmware would do with each move (verify's input).

Deliberately independent of the writer: it reads the text the way a firmware does (modal
G90/G91, M82/M83, G92, G93/G94, tool selection, comments), knowing only the machine's axis
letters.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass

import numpy as np

from kinematics.errors import KinematicsError

_WORD = re.compile(r"([A-Za-z])\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)")
_COMMENT = re.compile(r"\([^)]*\)")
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


def arc_points(a, b, i, j, clockwise):
    """Points along a G2/G3 arc in the XY plane from a to b about a + (i, j), every 10 degrees
    at most, z interpolated linearly; a and b included."""
    c = a[:2] + (i, j)
    t0 = np.arctan2(*(a[:2] - c)[::-1])
    t1 = np.arctan2(*(b[:2] - c)[::-1])
    sweep = (t0 - t1) % (2 * np.pi) if clockwise else (t1 - t0) % (2 * np.pi)
    if sweep < 1e-9:
        sweep = 2 * np.pi
    t = t0 + (-1 if clockwise else 1) * np.linspace(0, sweep, max(2, int(np.degrees(sweep) / 10) + 1))
    r = np.linalg.norm(a[:2] - c)
    z = np.linspace(a[2], b[2], len(t))
    return list(np.column_stack([c[0] + r * np.cos(t), c[1] + r * np.sin(t), z]))


def parse_gcode(text: str, letters: tuple[str, ...], planar: bool = False) -> Moves:
    """The moves of a G-code file. c5xd's own files are straight moves with relative E (the
    spec's); ``planar`` also reads what slicers write for a flat part (an uploaded job, a
    whole-part job's base): arcs become chords, absolute E (M82) becomes each move's share."""
    letters = tuple(L.upper() for L in letters)
    col = {L: j for j, L in enumerate(letters)}
    pos = np.full(len(letters), np.nan)
    absolute, e_relative, g93, feed, tool = True, False, False, np.nan, -1
    starts, ends, es, feeds, inv, tools, nums, bases = [], [], [], [], [], [], [], []
    base, e_last = 0.0, 0.0
    lines = text.splitlines()
    for num, raw in enumerate(lines, 1):
        s = _COMMENT.sub("", raw.split(";", 1)[0]).strip().upper()
        if not s:
            mark = LAYER_MARK.match(raw) if "layer" in raw else None
            if mark:
                base = float(mark.group(3))
            continue
        words = _WORD.findall(s)
        if not words:
            continue
        letter, code = words[0]
        if letter == "T":
            tool = int(float(code))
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
        args = words[1:]
        arc = g in (2.0, 3.0)
        if arc and not planar:
            raise KinematicsError(f"G-code line {num}: arcs (G2/G3) cannot be replayed; the "
                                  "spec's G-code is straight moves")
        if g in (0.0, 1.0) or arc:
            new = pos.copy()
            e = 0.0
            for L, v in args:
                v = float(v)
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
            ij = {L: float(v) for L, v in args if L in "IJ"}
            xyz = [col.get(L) for L in "XYZ"]
            if arc and ij and None not in xyz and not np.isnan(pos[xyz]).any():
                chord = np.array(arc_points(pos[xyz], new[xyz], ij.get("I", 0.0), ij.get("J", 0.0),
                                            g == 2.0))
                way = np.repeat(pos[None], len(chord), axis=0)
                way[:, xyz] = chord
                way[-1] = new
            else:   # a line, or an arc whose start is unknown (drawn as its chord)
                way = np.array([pos, new])
            for a, b in zip(way[:-1], way[1:]):
                starts.append(a)
                ends.append(b)
                es.append(e / (len(way) - 1))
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
            for L, v in args:
                if L == "E":
                    e_last = float(v)
                elif L in col:
                    pos = pos.copy()
                    pos[col[L]] = float(v)
        elif g == 93.0:
            g93 = True
        elif g == 94.0:
            g93 = False
        elif g == 28.0:
            pos = np.full(len(letters), np.nan)  # homed: where exactly is the firmware's business
    k = len(letters)
    return Moves(start=np.array(starts, float).reshape(-1, k), end=np.array(ends, float).reshape(-1, k),
                 e=np.array(es, float), feed=np.array(feeds, float), inverse_time=np.array(inv, bool),
                 tool=np.array(tools, int), line=np.array(nums, int), header=read_header(lines),
                 base=np.array(bases, float))
