"""Analytic test parts (watertight meshes, mm) and boundaries on them.

These are the project's reference cases: the thesis's "buzzer" (a cylinder with an elliptical
top), sphere caps of a chosen boundary slope, a plane, a saddle. Each is built from a polar or
rectangular grid so resolution is a parameter; benchmarks use them at 150k+ faces.
"""
from __future__ import annotations

import numpy as np
import trimesh


def _close_with_wall(vertices, faces, rim, z_bottom: float):
    """Drop a vertical wall from the rim loop to z_bottom and close it with a flat bottom."""
    rim_xyz = vertices[rim]
    n = len(vertices)
    bottom = rim_xyz.copy()
    bottom[:, 2] = z_bottom
    centre = np.array([[0.0, 0.0, z_bottom]])
    vertices = np.vstack([vertices, bottom, centre])
    top_i = rim
    bot_i = n + np.arange(len(rim))
    top_n, bot_n = np.roll(top_i, -1), np.roll(bot_i, -1)
    wall = np.concatenate([np.stack([top_i, bot_i, bot_n], 1), np.stack([top_i, bot_n, top_n], 1)])
    c = len(vertices) - 1
    floor = np.stack([np.full(len(rim), c), bot_n, bot_i], 1)
    return vertices, np.vstack([faces, wall, floor])



def _resample_profile(pieces: list[np.ndarray], step: float) -> np.ndarray:
    """Points along a profile (r, z) every ~step of arc length, keeping each piece's corners."""
    out = []
    for piece in pieces:
        seg = np.linalg.norm(np.diff(piece, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        n = max(1, int(np.ceil(s[-1] / step)))
        t = np.linspace(0.0, s[-1], n + 1)
        pts = np.stack([np.interp(t, s, piece[:, 0]), np.interp(t, s, piece[:, 1])], 1)
        out.append(pts if not out else pts[1:])
    return np.vstack(out)


def revolve(profile: np.ndarray, edge: float) -> trimesh.Trimesh:
    """A closed surface of revolution about Z with near-equilateral triangles of side ~edge.

    `profile` runs from the top pole (r = 0) to the bottom centre (r = 0). Each profile point is a
    ring of round(2πr/edge) vertices, alternately offset by half a step; neighbouring rings are
    zipped together in angle order, so triangle quality does not degrade towards the poles."""
    r, z = profile[:, 0], profile[:, 1]
    counts = np.where(r < 1e-9, 1, np.maximum(6, np.rint(2 * np.pi * r / edge))).astype(int)
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    angles = [np.zeros(1) if c == 1 else (np.arange(c) + 0.5 * (k % 2)) * 2 * np.pi / c for k, c in enumerate(counts)]
    vertices = np.vstack([np.stack([ri * np.cos(a), ri * np.sin(a), np.full(len(a), zi)], 1)
                          for ri, zi, a in zip(r, z, angles)])
    faces = [_zip(offsets[k], angles[k], offsets[k + 1], angles[k + 1]) for k in range(len(counts) - 1)]
    mesh = trimesh.Trimesh(vertices, np.vstack(faces), process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _zip(oa: int, a: np.ndarray, ob: int, b: np.ndarray) -> np.ndarray:
    """Triangles joining ring A (vertex offset oa, angles a) to ring B, walking both in angle."""
    na, nb = len(a), len(b)
    if na == 1:  # a pole above ring B: the fan winds as the B steps of the zipper below
        i = np.arange(nb)
        return np.stack([np.full(nb, oa), ob + (i + 1) % nb, ob + i], 1)
    if nb == 1:
        i = np.arange(na)
        return np.stack([oa + i, oa + (i + 1) % na, np.full(na, ob)], 1)
    # events: each step advances along A or along B, whichever comes next in angle
    ev_a = np.concatenate([a[1:], [a[0] + 2 * np.pi]])
    ev_b = np.concatenate([b[1:], [b[0] + 2 * np.pi]])
    key = np.concatenate([ev_a, ev_b])
    is_a = np.concatenate([np.ones(na, bool), np.zeros(nb, bool)])
    order = np.argsort(key, kind="stable")
    is_a = is_a[order]
    i = np.concatenate([[0], np.cumsum(is_a)[:-1]])      # A index before the event
    j = np.concatenate([[0], np.cumsum(~is_a)[:-1]])     # B index before the event
    a_i, a_n = oa + i % na, oa + (i + 1) % na
    b_j, b_n = ob + j % nb, ob + (j + 1) % nb
    return np.where(is_a[:, None], np.stack([a_i, a_n, b_j], 1), np.stack([a_i, b_n, b_j], 1))


def _edge_for(area: float, n_faces: int) -> float:
    return float(np.sqrt(4.0 * area / (np.sqrt(3.0) * n_faces)))


def buzzer(n_faces: int = 60_000, radius: float = 20.0, dome: float = 8.0, wall: float = 10.0) -> trimesh.Trimesh:
    """Cylinder (radius, wall height) topped by a half-spheroid of semi-axes radius, radius, dome."""
    t = np.linspace(0.0, np.pi / 2, 2000)
    top = np.stack([radius * np.sin(t), wall + dome * np.cos(t)], 1)
    side = np.array([[radius, wall], [radius, 0.0]])
    floor = np.array([[radius, 0.0], [0.0, 0.0]])
    edge = _edge_for(_profile_area([top, side, floor]), n_faces)
    return revolve(_resample_profile([top, side, floor], edge * np.sqrt(3) / 2), edge)


def sphere_cap(radius: float = 20.0, polar_deg: float = 90.0, n_faces: int = 60_000) -> trimesh.Trimesh:
    """A sphere's cap from the pole down to polar angle `polar_deg` (+ 10° margin), closed below."""
    t_max = np.radians(min(polar_deg + 10.0, 170.0))
    t = np.linspace(0.0, t_max, 2000)
    cap = np.stack([radius * np.sin(t), radius * np.cos(t)], 1)
    z0 = radius * np.cos(t_max) - 2.0
    side = np.array([[radius * np.sin(t_max), radius * np.cos(t_max)], [radius * np.sin(t_max), z0]])
    floor = np.array([[radius * np.sin(t_max), z0], [0.0, z0]])
    edge = _edge_for(_profile_area([cap, side, floor]), n_faces)
    return revolve(_resample_profile([cap, side, floor], edge * np.sqrt(3) / 2), edge)


def _profile_area(pieces) -> float:
    """Area of the surface of revolution of a profile (Pappus)."""
    total = 0.0
    for p in pieces:
        seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
        total += float(np.sum(2 * np.pi * 0.5 * (p[1:, 0] + p[:-1, 0]) * seg))
    return total


def polar_buzzer(n_faces: int = 60_000, radius: float = 20.0, dome: float = 8.0, wall: float = 10.0) -> trimesh.Trimesh:
    """The buzzer as a plain polar grid: skinny triangles crowding the pole, as CAD exports often
    are. A test of robustness to poor triangles."""
    n_sectors = max(16, int(np.sqrt(n_faces / 2 * 4)))
    n_rings = max(4, int(n_faces / 2 / n_sectors))
    t = np.linspace(0.0, np.pi / 2, n_rings + 1)[1:]
    phi = np.linspace(0.0, 2 * np.pi, n_sectors, endpoint=False)
    r = (radius * np.sin(t))[:, None]
    z = np.broadcast_to((wall + dome * np.cos(t))[:, None], (n_rings, n_sectors))
    ring = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)
    vertices = np.vstack([[[0.0, 0.0, wall + dome]], ring.reshape(-1, 3)])
    idx = 1 + np.arange(n_rings * n_sectors).reshape(n_rings, n_sectors)
    nxt = np.roll(idx, -1, axis=1)
    fan = np.stack([np.zeros(n_sectors, dtype=int), idx[0], nxt[0]], axis=1)
    a, b, c, d = idx[:-1], nxt[:-1], idx[1:], nxt[1:]
    quads = np.concatenate([np.stack([a, c, d], -1).reshape(-1, 3), np.stack([a, d, b], -1).reshape(-1, 3)])
    verts, faces = _close_with_wall(vertices, np.vstack([fan, quads]), idx[-1], 0.0)
    return _mesh(verts, faces)


def height_field(fn, half_size: float = 20.0, n: int = 200, base: float = -30.0) -> trimesh.Trimesh:
    """A closed block whose top is z = fn(x, y) over a square of side 2·half_size."""
    xs = np.linspace(-half_size, half_size, n + 1)
    x, y = np.meshgrid(xs, xs, indexing="ij")
    top = np.stack([x, y, fn(x, y)], -1).reshape(-1, 3)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[:-1, 1:], idx[1:, 1:]
    faces = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    # closing the block: extrude the rim downwards
    rim = np.concatenate([idx[:, 0], idx[-1, 1:], idx[-2::-1, -1], idx[0, -2:0:-1]])
    verts, faces = _close_with_wall(top, faces, rim, base)
    return _mesh(verts, faces)


def plane(half_size: float = 20.0, n: int = 100) -> trimesh.Trimesh:
    return height_field(lambda x, y: np.zeros_like(x), half_size, n)


def saddle(curvature_radius: float = 40.0, half_size: float = 20.0, n: int = 200) -> trimesh.Trimesh:
    return height_field(lambda x, y: (x ** 2 - y ** 2) / (2 * curvature_radius), half_size, n)


def _mesh(vertices, faces) -> trimesh.Trimesh:
    mesh = trimesh.Trimesh(vertices, faces, process=True)
    if mesh.is_volume is False and mesh.volume < 0:
        mesh.invert()
    mesh.fix_normals()
    return mesh


def circle(radius: float, z_of_r, n: int = 256, centre=(0.0, 0.0)) -> np.ndarray:
    """A circle of `radius` about `centre` lifted onto a surface of revolution z = z_of_r(r)."""
    phi = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    x = centre[0] + radius * np.cos(phi)
    y = centre[1] + radius * np.sin(phi)
    return np.stack([x, y, z_of_r(np.hypot(x, y))], 1)


def buzzer_height(radius: float = 20.0, dome: float = 8.0, wall: float = 10.0):
    return lambda r: wall + dome * np.sqrt(np.clip(1.0 - (r / radius) ** 2, 0.0, None))


def sphere_height(radius: float = 20.0):
    return lambda r: np.sqrt(np.clip(radius ** 2 - r ** 2, 0.0, None))
