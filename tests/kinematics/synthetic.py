"""Synthetic jobs with exact geometry: the thesis's "buzzer", a cylinder of radius 20 with a
half-spheroid top (semi-axes 20 across, 8 high), and tool-paths on it with analytic normals."""
from __future__ import annotations

import numpy as np

RADIUS, CAP, HEIGHT = 20.0, 8.0, 10.0  # cylinder radius, dome height, cylinder height


def dome_point(x, y):
    """Surface point and outward unit normal of the dome above (x, y)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    r2 = np.clip((x**2 + y**2) / RADIUS**2, 0.0, 1.0)
    z = HEIGHT + CAP * np.sqrt(1.0 - r2)
    n = np.column_stack([x / RADIUS**2, y / RADIUS**2, (z - HEIGHT) / CAP**2])
    return np.column_stack([x, y, z]), n / np.linalg.norm(n, axis=1)[:, None]


def _path(x, y, kind, width, height, speed):
    p, n = dome_point(x, y)
    m = len(p)
    return {"kind": kind, "points": p.tolist(), "normals": n.tolist(), "widths": [width] * m,
            "heights": [height] * m, "speeds": [speed] * m}


def rings(r_max=17.0, width=0.5, height=0.2, speed=20.0, spacing=0.5):
    """Concentric contour rings from r_max inwards, points about `spacing` apart."""
    paths = []
    for r in np.arange(r_max, width / 2, -width):
        k = max(8, int(np.ceil(2 * np.pi * r / spacing)))
        a = np.linspace(0, 2 * np.pi, k + 1)
        paths.append(_path(r * np.cos(a), r * np.sin(a), "perimeter", width, height, speed))
    return {"units": "mm", "frame": "part", "paths": paths, "report": {}}


def zigzag(r_max=17.0, width=0.5, height=0.2, speed=20.0, spacing=0.5, offset=0.0):
    """Parallel lines across the dome, one path each; the middle line passes `offset` from
    the pole (0: straight over it)."""
    paths = []
    for i, y in enumerate(np.arange(-r_max + width / 2, r_max, width) + offset):
        half = np.sqrt(max(r_max**2 - y**2, 0.0))
        if half < spacing:
            continue
        x = np.linspace(-half, half, int(np.ceil(2 * half / spacing)) + 1)
        x = x if i % 2 == 0 else x[::-1]
        paths.append(_path(x, np.full_like(x, y), "infill", width, height, speed))
    return {"units": "mm", "frame": "part", "paths": paths, "report": {}}


def pole_line(length=10.0, offset=0.0, spacing=0.25, angle_deg=30.0, **kw):
    """One straight line across the pole (passing `offset` beside it)."""
    t = np.arange(-length / 2, length / 2 + 1e-9, spacing)
    a = np.radians(angle_deg)
    x = t * np.cos(a) - offset * np.sin(a)
    y = t * np.sin(a) + offset * np.cos(a)
    path = _path(x, y, "infill", kw.get("width", 0.5), kw.get("height", 0.2), kw.get("speed", 20.0))
    return {"units": "mm", "frame": "part", "paths": [path], "report": {}}


def buzzer_mesh(sections=720, rings_=120):
    """The buzzer as a closed mesh, fine enough that its facets stay within a micron or so of
    the analytic dome."""
    import trimesh
    th = np.linspace(0.0, np.pi / 2, rings_)
    dome = np.column_stack([RADIUS * np.sin(th), HEIGHT + CAP * np.cos(th)])
    profile = np.vstack([[0.0, 0.0], [RADIUS, 0.0], [RADIUS, HEIGHT], dome[::-1]])
    return trimesh.creation.revolve(profile, sections=sections)
