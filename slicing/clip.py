"""Thin, array-in/array-out wrappers over pyclipper (integer coordinates, SCALE units per mm)."""
from __future__ import annotations

import numpy as np
import pyclipper

SCALE = 100_000.0          # 10 nm resolution
ARC_TOLERANCE_MM = 0.002   # round joins approximate arcs to within 2 µm


def to_int(path: np.ndarray):
    return np.round(np.asarray(path) * SCALE).astype(np.int64).tolist()


def to_mm(path) -> np.ndarray:
    return np.asarray(path, dtype=np.float64).reshape(-1, 2) / SCALE


def area(path: np.ndarray) -> float:
    """Signed area (positive for counter-clockwise)."""
    x, y = path[:, 0], path[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def oriented(path: np.ndarray, ccw: bool) -> np.ndarray:
    return path if (area(path) > 0) == ccw else path[::-1]


def offset_tree(loops: list[np.ndarray], delta_mm: float):
    """Offset a region (outer CCW, holes CW) by delta (negative inwards); returns the PolyTree."""
    pco = pyclipper.PyclipperOffset(2.0, ARC_TOLERANCE_MM * SCALE)
    pco.AddPaths([to_int(p) for p in loops], pyclipper.JT_ROUND, pyclipper.ET_CLOSEDPOLYGON)
    return pco.Execute2(delta_mm * SCALE)


def offset(loops: list[np.ndarray], delta_mm: float) -> list[np.ndarray]:
    pco = pyclipper.PyclipperOffset(2.0, ARC_TOLERANCE_MM * SCALE)
    pco.AddPaths([to_int(p) for p in loops], pyclipper.JT_ROUND, pyclipper.ET_CLOSEDPOLYGON)
    return [to_mm(p) for p in pco.Execute(delta_mm * SCALE)]


def islands(tree) -> list[list[np.ndarray]]:
    """Flatten a PolyTree into islands: [outer, hole, hole, ...] per outer contour."""
    out = []
    stack = list(tree.Childs)
    while stack:
        node = stack.pop()
        if node.IsHole:  # pragma: no cover - holes are visited through their outer
            continue
        loops = [to_mm(node.Contour)]
        for hole in node.Childs:
            loops.append(to_mm(hole.Contour))
            stack.extend(hole.Childs)
        out.append(loops)
    return out


def boolean(subject: list[np.ndarray], clip: list[np.ndarray], op) -> list[np.ndarray]:
    pc = pyclipper.Pyclipper()
    pc.AddPaths([to_int(p) for p in subject], pyclipper.PT_SUBJECT, True)
    pc.AddPaths([to_int(p) for p in clip], pyclipper.PT_CLIP, True)
    return [to_mm(p) for p in pc.Execute(op, pyclipper.PFT_NONZERO, pyclipper.PFT_NONZERO)]


def total_area(paths: list[np.ndarray]) -> float:
    return sum(area(p) for p in paths)


def clip_lines(lines: list[np.ndarray], region: list[np.ndarray]) -> list[np.ndarray]:
    """Intersect open polylines with a region; returns the pieces inside it."""
    if not lines or not region:
        return []
    pc = pyclipper.Pyclipper()
    for line in lines:
        pc.AddPath(to_int(line), pyclipper.PT_SUBJECT, False)
    pc.AddPaths([to_int(p) for p in region], pyclipper.PT_CLIP, True)
    tree = pc.Execute2(pyclipper.CT_INTERSECTION, pyclipper.PFT_NONZERO, pyclipper.PFT_NONZERO)
    return [to_mm(p) for p in pyclipper.OpenPathsFromPolyTree(tree)]


def simplified(path: np.ndarray) -> list[np.ndarray]:
    """Clipper's split of a polygon into simple ones: more than one part means it crosses itself."""
    return [to_mm(p) for p in pyclipper.SimplifyPolygon(to_int(path), pyclipper.PFT_NONZERO)]
