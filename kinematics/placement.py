"""Where the part sits on the platter: a job's placement (part frame -> platter frame P).

Three ways to get one, besides an explicit 4x4 transform:

- ``resting_placement(mesh)``: the part stands on its lowest flat face (the flat face the part
  can rest on whose outward normal points most nearly down), that face's centre on the B axis.
- ``machine_placement(machine)``: the mesh is in the machine's own coordinates, as a 3-axis
  slicer placed it on its bed (a slicer's 3MF, or the STL it sliced where it printed it): the
  rigid map from the machine frame at rotary angles zero to P.
- ``placement_on_base(mesh, base)``: the mesh moved, without turning, onto what a base part's
  planar G-code printed (``base_extents``): its footprint centred on the printed footprint, its
  bottom on the platter. ``base_mismatch`` says how far any placement is from that print.

Plain functions over arrays; no HTTP, no files.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from kinematics import gcode_words
from kinematics.errors import KinematicsError
from kinematics.gcode_parse import arc_chords

FLAT_DEG = 1.0        # faces within this of one plane are one flat face
SUPPORT_MM = 1e-3     # a face the part can rest on lies on the part's supporting plane
DOWN_DEG = 45.0       # a resting face "points down" within this of -Z
MIN_AREA_FRACTION = 0.01  # of the part's surface, for a flat face to stand on
PLATTER_SLACK = 0.05  # mm an extrusion may lie below the platter top (rounding, a first
                      # layer squished into the sheet)
DEFAULT_LINE = 0.4    # mm: a 0.4 mm nozzle's line, when the base G-code does not say its width


def _rotation_onto(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector a onto unit vector b."""
    v, c = np.cross(a, b), float(np.dot(a, b))
    if c < -1.0 + 1e-12:  # opposite: half a turn about any axis perpendicular to a
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


def resting_faces(vertices: np.ndarray, faces: np.ndarray):
    """Flat faces the part can rest on: (normals (K, 3), areas (K,), centroids (K, 3)), biggest
    first. A flat face is the triangles within FLAT_DEG of one normal lying on the part's
    supporting plane along it (nothing of the part beyond it), of at least MIN_AREA_FRACTION
    of the part's surface (a sphere's facets are no footing)."""
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(cross, axis=1)
    min_area = MIN_AREA_FRACTION * area2.sum() / 2.0
    keep = area2 > 1e-12
    tri, area, n = tri[keep], area2[keep] / 2.0, cross[keep] / area2[keep, None]
    hull = _hull_vertices(vertices)
    # coarse direction cells (~2 degrees) find the few candidate directions fast; a flat face
    # split over a cell border still leaves a quarter of itself in one cell
    cell = np.unique(np.round(n / 0.03).astype(np.int64), axis=0, return_inverse=True)[1].ravel()
    cell_area = np.bincount(cell, area)
    normals, areas, centroids = [], [], []
    left = np.ones(len(n), bool)
    cos_flat = np.cos(np.radians(FLAT_DEG))
    for c in np.argsort(-cell_area)[: int((cell_area >= min_area / 4).sum())]:
        members = left & (cell == c)
        if not members.any():
            continue
        m = (n[members] * area[members, None]).sum(axis=0)
        m /= np.linalg.norm(m)
        along = left & (n @ m >= cos_flat)
        left &= ~along
        # of those, the triangles on the part's supporting plane along m: nothing beyond them
        support = float((hull @ m).max())
        on = along & ((tri @ m).min(axis=1) >= support - SUPPORT_MM)
        a = area[on]
        if a.sum() < min_area:
            continue
        normals.append((n[on] * a[:, None]).sum(axis=0))
        areas.append(a.sum())
        centroids.append((tri[on].mean(axis=1) * a[:, None]).sum(axis=0) / a.sum())
    if not areas:
        return np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3))
    normals = np.array(normals)
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    order = np.argsort(-np.array(areas), kind="stable")
    return normals[order], np.array(areas)[order], np.array(centroids)[order]


def _hull_vertices(vertices: np.ndarray) -> np.ndarray:
    try:
        from scipy.spatial import ConvexHull
        return vertices[ConvexHull(vertices).vertices]
    except Exception:  # flat or degenerate input: every vertex is as good
        return vertices


def resting_placement(vertices, faces) -> tuple[np.ndarray, dict]:
    """The part on its lowest flat face, that face's centre on the B axis: (4x4, facts).

    Of the flat faces the part can rest on, the biggest of those pointing down (within
    DOWN_DEG of -Z as the mesh lies) wins: a part exported as it was printed stays upright;
    a part exported lying some other way stands on its biggest flat face.
    """
    vertices = np.asarray(vertices, float)
    faces = np.asarray(faces, int)
    normals, areas, centroids = resting_faces(vertices, faces)
    if not len(areas):
        raise KinematicsError(f"placement auto: the mesh has no flat face to stand on (none of "
                              f"{MIN_AREA_FRACTION:.0%} of its surface on its outside); give the "
                              "placement as a 4x4 transform")
    down = -normals[:, 2] >= np.cos(np.radians(DOWN_DEG))
    pick = int(np.flatnonzero(down)[0]) if down.any() else 0
    R = _rotation_onto(normals[pick], np.array([0.0, 0.0, -1.0]))
    turned = vertices @ R.T
    centre = R @ centroids[pick]
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [-centre[0], -centre[1], -turned[:, 2].min()]
    tilt = float(np.degrees(np.arccos(np.clip(-normals[pick, 2], -1.0, 1.0))))
    return T, {"face_area_mm2": float(areas[pick]), "turned_deg": tilt,
               "face_normal": normals[pick].tolist()}


def machine_placement(machine) -> np.ndarray:
    """Machine coordinates at rotary angles zero -> P, as a 4x4 (a 3-axis slicer's bed)."""
    kin = machine.kinematics
    zero = np.zeros((4, len(kin.axes)))
    basis = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    zero[:, :3] = basis
    p = kin.unplace(basis, zero)
    T = np.eye(4)
    T[:3, :3] = (p[1:] - p[0]).T
    T[:3, 3] = p[0]
    return T


# -- a base part's planar G-code --------------------------------------------------------------
@dataclass
class BaseExtents:
    """What a planar G-code extruded, in P: the box of its extrusion centrelines."""
    low: np.ndarray    # (3,)
    high: np.ndarray   # (3,)
    first_layer: float  # Z of the lowest extrusion (above the platter)
    moves: int          # extruding moves seen
    width: float = DEFAULT_LINE  # the part's line width (PrusaSlicer's ;WIDTH: comments)
    last_line: int = 0  # 1-based line of the last extrusion of the part (its end script follows)

    @property
    def footprint_centre(self) -> np.ndarray:
        return (self.low[:2] + self.high[:2]) / 2.0


_TYPE = re.compile(r"^\s*;\s*TYPE:(.*)$", re.I)
_WIDTH = re.compile(r"^\s*;\s*WIDTH:\s*([0-9.]+)", re.I)
# what slicers extrude that is not the part (PrusaSlicer, Cura, Orca names of start/end scripts,
# skirts, brims, supports, wipe and prime towers)
NOT_PART = ("custom", "skirt", "brim", "support", "wipe", "prime", "purge")
_MOTION = frozenset({"G0", "G1", "G2", "G3", "G90", "G91", "G92", "G28", "M82", "M83"})


class NotPlanar(KinematicsError):
    """A G-code that extrudes with a rotary axis away from zero: not a plain planar file."""


def _extrusion(lines, machine, part: bool, part_only: bool = True):
    """The extruding moves of a planar G-code (G0-G3, G90/G91, G92, M82/M83, G28), read once:
    (points (N, 3) in machine coordinates, arcs sampled with their bulge; the 1-based line of
    each point; ;WIDTH: values; the line of the last extrusion; the number of moves).
    ``part_only``: only what ``;TYPE:`` says is the part counts (``part``: whether the file starts
    in the part, i.e. names no types). ``lines`` is any iterable of text lines (a file object
    too: an upload of hundreds of MB is never held as one list of lines)."""
    kin = machine.kinematics
    letters = kin.letters
    lin = letters[:3]
    rotary = [L for L, r in zip(letters, kin.rotary) if r]
    pos = dict.fromkeys(letters, 0.0)
    absolute, e_absolute, e_last = True, True, 0.0
    # flat lists of floats (references to the same float objects): millions of moves fit
    pts, nums, widths, last, moves = [], [], [], 0, 0
    arcs: list[tuple] = []   # (start, end, (I, J), clockwise, line): their bulge at the end
    for num, raw in enumerate(lines, 1):
        code, words = gcode_words.read(raw)
        if code not in _MOTION:
            if code or not part_only:
                continue
            t = _TYPE.match(raw)
            if t:
                kind = t.group(1).strip().lower()
                part = not any(word in kind for word in NOT_PART)
            elif part and raw.lstrip()[:7].upper() == ";WIDTH:":
                w = _WIDTH.match(raw)
                if w:
                    widths.append(float(w.group(1)))
            continue
        if code == "M82":
            e_absolute = True
        elif code == "M83":
            e_absolute = False
        elif code == "G90":
            absolute = True
        elif code == "G91":
            absolute = False
        elif code == "G92":
            e_last = words.get("E", e_last)
            for L in letters:
                if L in words:
                    pos[L] = words[L]
        elif code == "G28":
            for L in letters:
                pos[L] = 0.0
        else:
            start = dict(pos)
            for L in letters:
                if L in words:
                    pos[L] = words[L] if absolute else pos[L] + words[L]
            e = words.get("E")
            extruded = 0.0
            if e is not None:
                extruded = e - e_last if e_absolute else e
                if e_absolute:
                    e_last = e
            if extruded <= 0 or code == "G0" or not part:
                continue
            for L in rotary:
                if abs(pos[L]) > 1e-6 or abs(start[L]) > 1e-6:
                    raise NotPlanar(f"base G-code line {num}: extrudes with {L} at "
                                    f"{pos[L]:g}; a base part is printed with the rotary "
                                    "axes at zero")
            a = [start[L] for L in lin]
            b = [pos[L] for L in lin]
            if a == b:  # an unretract, a prime in place: nothing laid anywhere new
                continue
            last, moves = num, moves + 1
            if code in ("G2", "G3") and ("I" in words or "J" in words):
                arcs.append((a, b, (words.get("I", 0.0), words.get("J", 0.0)), code == "G2", num))
            pts += a
            pts += b
            nums += (num, num)
    P = np.array(pts, float).reshape(-1, 3)
    at = np.array(nums, np.int64)
    if arcs:
        a, b, ij, cw, num = zip(*arcs)
        chords, n = arc_chords(np.array(a), np.array(b), ij, cw)
        P = np.vstack([P, chords])
        at = np.concatenate([at, np.repeat(np.array(num, np.int64), n)])
    return P, at, widths, last, moves


def _in_p(P: np.ndarray, kin) -> np.ndarray:
    """Machine coordinates at rotary angles zero -> P."""
    zero = np.zeros((len(P), len(kin.letters)))
    zero[:, :3] = P
    return kin.unplace(P, zero)


def _platter_top(kin) -> float:
    """The machine Z of the platter top (rotary axes at zero)."""
    return float(kin.place(np.zeros((1, 3)), np.zeros((1, len(kin.letters))))[0, 2])


def base_extents(text: str, machine) -> BaseExtents:
    """The extents of a slicer's planar G-code (G0-G3, G90/G91, G92, M82/M83, G28), in P.

    Rotary axes must stay at zero while it extrudes: a base part is printed flat. Arcs count
    with their bulge (sampled every 10 degrees). In a slicer's file that names what it extrudes
    (``;TYPE:``), only the part counts: not the start script's purge line, skirt, brim,
    supports or towers."""
    kin = machine.kinematics
    P, at, widths, last, moves = _extrusion(text.splitlines(), machine, ";TYPE:" not in text.upper())
    if not len(P):
        raise KinematicsError("base G-code: it extrudes nothing (no G1 with a positive E)")
    P = _in_p(P, kin)
    if P[:, 2].min() < -PLATTER_SLACK:
        z_top = _platter_top(kin)
        low = int(np.argmin(P[:, 2]))
        raise KinematicsError(
            f"base G-code line {at[low]}: its first layer is {-P[low, 2]:.2f} mm below the "
            f"platter (the platter top is at machine Z {z_top:g}): slice it with a Z offset of "
            f"{z_top:g} mm (PrusaSlicer: Printer Settings > General > Z offset), or give the "
            "firmware its Z zero at the platter top")
    width = float(np.median(widths)) if widths else DEFAULT_LINE
    return BaseExtents(P.min(axis=0), P.max(axis=0), float(P[:, 2].min()), moves, width, last)


def planar_range_error(path: str, machine) -> str | None:
    """For a plain planar G-code file (the rotary axes at zero whenever it extrudes), the first
    line whose extrusion lies below the platter top or outside the machine's travel, as one
    line of text naming the value found and the range allowed; None when all is in range, or
    when the file extrudes with a rotary axis turned (a 5-axis file: not a planar one).
    All extrusion counts here, purge lines and skirts too: a nozzle driven into the platter
    is one wherever it extrudes."""
    kin = machine.kinematics
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            M, at, *_ = _extrusion(fh, machine, True, part_only=False)
    except NotPlanar:
        return None
    if not len(M):
        return None
    found = []   # (line, why)
    Z = _in_p(M, kin)[:, 2]
    low = Z < -PLATTER_SLACK
    if low.any():
        i = int(np.argmin(np.where(low, at, at.max() + 1)))   # the first such line
        z_top = _platter_top(kin)
        found.append((int(at[i]), f"extrudes at Z {M[i, 2]:g}, {-Z[i]:.2f} mm below the platter "
                                  f"top (allowed: Z {z_top:g} to {kin.lin_max[2]:g}: the platter "
                                  f"top is at machine Z {z_top:g}); slice it with a Z offset of "
                                  f"{z_top:g} mm (PrusaSlicer: Printer Settings > General > Z "
                                  "offset)"))
    out = (M < kin.lin_min - 1e-9) | (M > kin.lin_max + 1e-9)
    if out.any():
        rows = out.any(axis=1)
        i = int(np.argmin(np.where(rows, at, at.max() + 1)))
        j = int(np.flatnonzero(out[i])[0])
        found.append((int(at[i]), f"extrudes at {kin.letters[j]} {M[i, j]:g}, outside the "
                                  f"machine's travel [{kin.lin_min[j]:g}, {kin.lin_max[j]:g}]"))
    if not found:
        return None
    line, why = min(found)
    return f"line {line}: {why}"


def _placed(vertices, placement) -> np.ndarray:
    T = np.asarray(placement, float)
    return np.asarray(vertices, float) @ T[:3, :3].T + T[:3, 3]


def placement_on_base(vertices, base: BaseExtents) -> np.ndarray:
    """The mesh, as it lies, moved so its footprint is centred on what the base G-code printed
    and its bottom is on the platter."""
    v = np.asarray(vertices, float)
    low, high = v.min(axis=0), v.max(axis=0)
    T = np.eye(4)
    T[:2, 3] = base.footprint_centre - (low[:2] + high[:2]) / 2.0
    T[2, 3] = -low[2]
    return T


def base_mismatch(vertices, placement, base: BaseExtents, width: float | None = None) -> dict:
    """How far the placed mesh's box is from the printed one, side by side, in mm.

    Extrusion centrelines lie half a line inside the outer walls (``width``, by default the
    base G-code's own); the top layer's moves are at the part's top. The bottom is the platter
    (P's z = 0), where the part's first layer was laid."""
    v = _placed(vertices, placement)
    low, high = v.min(axis=0), v.max(axis=0)
    half = (base.width if width is None else width) / 2.0
    printed_low = np.array([base.low[0] - half, base.low[1] - half, 0.0])
    printed_high = np.array([base.high[0] + half, base.high[1] + half, base.high[2]])
    sides = {"x min": low[0] - printed_low[0], "x max": high[0] - printed_high[0],
             "y min": low[1] - printed_low[1], "y max": high[1] - printed_high[1],
             "z min": low[2] - printed_low[2], "z max": high[2] - printed_high[2]}
    worst = max(sides, key=lambda k: abs(sides[k]))
    return {"sides_mm": {k: round(float(d), 4) for k, d in sides.items()},
            "worst": worst, "worst_mm": float(abs(sides[worst]))}


def check_on_base(vertices, placement, base: BaseExtents, width: float | None = None,
                  tolerance: float = 1.0) -> dict:
    """base_mismatch, or a KinematicsError naming the side when it is over ``tolerance``."""
    m = base_mismatch(vertices, placement, base, width)
    if m["worst_mm"] > tolerance:
        d = m["sides_mm"][m["worst"]]
        raise KinematicsError(
            f"placement: the mesh's {m['worst']} side is {abs(d):.2f} mm "
            f"{'beyond' if (d > 0) == m['worst'].endswith('max') else 'inside'} what the base "
            f"G-code printed (allowed {tolerance:g} mm): is it the part that was printed, placed "
            "where it was printed?")
    return m


# -- a job's placement setting ----------------------------------------------------------------
def resolve_placement(how, vertices, faces, machine, base: BaseExtents | None = None,
                      tolerance: float = 1.0) -> tuple[np.ndarray, dict]:
    """A job's ``placement`` setting -> (4x4, facts for the report).

    ``how``: None or "identity" (the mesh is drawn in P), "auto" (``resting_placement``),
    "machine" (``machine_placement``), "base" (``placement_on_base``; needs ``base``, what
    ``base_extents`` read of the base G-code) or a 4x4 list. With a base, whatever the placement, it is checked against what the base
    printed (``check_on_base``)."""
    from kinematics.toolpath import placement_matrix

    facts: dict = {"how": how if isinstance(how, str) or how is None else "matrix"}
    vertices = np.asarray(vertices, float)
    if how in (None, "identity"):
        T = np.eye(4)
        facts["how"] = "identity"
    elif how == "auto":
        T, more = resting_placement(vertices, faces)
        facts.update(more)
    elif how == "machine":
        T = machine_placement(machine)
    elif how == "base":
        if base is None:
            raise KinematicsError("placement base: needs the base part's G-code")
        T = placement_on_base(vertices, base)
    elif isinstance(how, str):
        raise KinematicsError(f"placement: {how!r} is not one of identity, auto, machine, base "
                              "or a 4x4 matrix")
    else:
        T = placement_matrix(how)
    if base is not None:
        facts["base"] = {"low_mm": np.round(base.low, 4).tolist(),
                         "high_mm": np.round(base.high, 4).tolist(), "moves": base.moves,
                         "line_width_mm": base.width,
                         **check_on_base(vertices, T, base, tolerance=tolerance)}
    facts["matrix"] = np.round(T, 12).tolist()
    return T, facts


# -- the whole part in one job: the base print, then the conformal layers ----------------------
def join_base(base_gcode: str, base: BaseExtents, conformal_gcode: str,
              lift: float = 5.0) -> tuple[str, dict]:
    """One G-code: the base part up to its last extrusion, a lift, then the conformal layers
    without homing.

    The base's own end script goes: slicers' end scripts turn the steppers off (the position
    is lost) and present the part; and the conformal start script's homing goes, because
    homing Z over a printed part can drive the probe or nozzle into it, and the position is
    known after the base. The conformal start script's heating and tool selection stay."""
    lines = base_gcode.splitlines()
    kept, dropped = lines[:base.last_line], lines[base.last_line:]
    out, homes = [], 0
    for line in conformal_gcode.splitlines():
        if gcode_words.command(gcode_words.clean(line)) == "G28":
            homes += 1
            out.append(f"; c5xd: '{line.strip()}' left out after the base part: the position "
                       "is known, and homing could hit the part")
        else:
            out.append(line)
    # readers take a c5xd file's placement and layer height from its first lines (the preview's
    # replay among them); here those lines sit after the whole base, so they are said up front too
    said = [ln for ln in conformal_gcode.splitlines()[:200]
            if ln.lstrip("; ").startswith(("placement:", "layer_height ="))]
    lead = ([f"; c5xd: a base part ({len(kept)} line(s)), then conformal layers; theirs:"] + said
            if said else [])
    text = "\n".join(lead + kept + [
        f"; c5xd: the base part ends here ({len(dropped)} line(s) of its end script left out); "
        "the conformal layers follow",
        "G91", f"G1 Z{lift:g} F600", "G90"] + out) + "\n"
    return text, {"base_lines": len(kept), "end_script_lines_left_out": len(dropped),
                  "homing_left_out": homes, "lift_mm": lift}
