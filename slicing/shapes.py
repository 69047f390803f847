"""Analytic test parts (watertight meshes, mm) and boundaries on them.

These are the project's reference cases: the thesis's "buzzer" (a cylinder with an elliptical
top), sphere caps of a chosen boundary slope, a plane, a saddle. Each is built from a polar or
rectangular grid so resolution is a parameter; benchmarks use them at 150k+ faces.
"""
from __future__ import annotations

import numpy as np
import trimesh


def _polar_cap(radius_fn, height_fn, n_rings: int, n_sectors: int, t_max: float):
    """Vertices/faces of a surface of revolution sampled at parameter t in (0, t_max] plus a pole."""
    t = np.linspace(0.0, t_max, n_rings + 1)[1:]
    phi = np.linspace(0.0, 2 * np.pi, n_sectors, endpoint=False)
    r = radius_fn(t)[:, None]
    z = height_fn(t)[:, None]
    ring = np.stack([r * np.cos(phi), r * np.sin(phi), np.broadcast_to(z, (n_rings, n_sectors))], axis=-1)
    pole = np.array([[0.0, 0.0, float(height_fn(np.array([0.0]))[0])]])
    vertices = np.vstack([pole, ring.reshape(-1, 3)])
    idx = 1 + np.arange(n_rings * n_sectors).reshape(n_rings, n_sectors)
    nxt = np.roll(idx, -1, axis=1)
    fan = np.stack([np.zeros(n_sectors, dtype=int), idx[0], nxt[0]], axis=1)
    a, b, c, d = idx[:-1], nxt[:-1], idx[1:], nxt[1:]
    quads = np.concatenate([np.stack([a, c, d], -1).reshape(-1, 3), np.stack([a, d, b], -1).reshape(-1, 3)])
    return vertices, np.vstack([fan, quads]), idx[-1]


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


def buzzer(n_faces: int = 60_000, radius: float = 20.0, dome: float = 8.0, wall: float = 10.0) -> trimesh.Trimesh:
    """Cylinder (radius, wall height) topped by a half-spheroid of semi-axes radius, radius, dome."""
    n_sectors = max(16, int(np.sqrt(n_faces / 2 * 4)))
    n_rings = max(4, int(n_faces / 2 / n_sectors))
    verts, faces, rim = _polar_cap(lambda t: radius * np.sin(t), lambda t: wall + dome * np.cos(t),
                                   n_rings, n_sectors, np.pi / 2)
    verts, faces = _close_with_wall(verts, faces, rim, 0.0)
    return _mesh(verts, faces)


def sphere_cap(radius: float = 20.0, polar_deg: float = 90.0, n_faces: int = 60_000) -> trimesh.Trimesh:
    """A sphere's cap from the pole down to polar angle `polar_deg` (+ 10° margin), closed below."""
    t_max = np.radians(min(polar_deg + 10.0, 170.0))
    n_sectors = max(16, int(np.sqrt(n_faces / 2 * 4)))
    n_rings = max(4, int(n_faces / 2 / n_sectors))
    verts, faces, rim = _polar_cap(lambda t: radius * np.sin(t), lambda t: radius * np.cos(t),
                                   n_rings, n_sectors, t_max)
    verts, faces = _close_with_wall(verts, faces, rim, radius * np.cos(t_max) - 2.0)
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
