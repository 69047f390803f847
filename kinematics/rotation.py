"""Rotations about a fixed axis, vectorised over angles (Rodrigues' formula, no matrices)."""
from __future__ import annotations

import numpy as np

Z = np.array([0.0, 0.0, 1.0])


def rotate(v: np.ndarray, u: np.ndarray, deg) -> np.ndarray:
    """R(u, deg) · v, right-hand rule; v (N,3) or (3,), deg scalar or (N,)."""
    t = np.radians(deg)
    c, s = np.cos(t)[..., None], np.sin(t)[..., None]
    v = np.asarray(v, dtype=float)
    uv = (v @ u)[..., None]
    return v * c + np.cross(u, v) * s + u * uv * (1.0 - c)


def signed_angle(a: np.ndarray, b: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Angle in degrees that rotates a onto b about u, after projecting both onto the plane
    normal to u; 0 where either projection vanishes."""
    a_p = a - (a @ u)[..., None] * u
    b_p = b - (b @ u)[..., None] * u
    return np.degrees(np.arctan2(np.cross(a_p, b_p) @ u, np.einsum("...i,...i->...", a_p, b_p)))


def wrap(deg, half: float = 180.0):
    """Wrap angles into [-half, half)."""
    return (np.asarray(deg) + half) % (2.0 * half) - half


def rotation_matrix(u: np.ndarray, deg: float) -> np.ndarray:
    return rotate(np.eye(3), np.asarray(u, float), deg).T
