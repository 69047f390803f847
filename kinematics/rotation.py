"""Rotations about a fixed axis, vectorised over angles (Rodrigues' formula, no matrices per
point). Products with the fixed axis are written out per component: ``np.cross`` on (N, 3)
arrays is slow, and BLAS on (N, 3) x (3, 3) stalls badly when other processes load the CPUs
(measured 0.3 ms vs 40 ms for the same product)."""
from __future__ import annotations

import numpy as np

Z = np.array([0.0, 0.0, 1.0])


def dot(v: np.ndarray, u) -> np.ndarray:
    """v · u for rows v (..., 3) and one vector u."""
    return v[..., 0] * u[0] + v[..., 1] * u[1] + v[..., 2] * u[2]


def rowdot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def cross(u, v: np.ndarray) -> np.ndarray:
    """u × v for one vector u and rows v (..., 3)."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([u[1] * z - u[2] * y, u[2] * x - u[0] * z, u[0] * y - u[1] * x], axis=-1)


def rotate(v: np.ndarray, u: np.ndarray, deg) -> np.ndarray:
    """R(u, deg) · v, right-hand rule; v (N,3) or (3,), deg scalar or (N,)."""
    t = np.radians(deg)
    return rotate_cs(v, u, np.cos(t), np.sin(t))


def rotate_cs(v: np.ndarray, u: np.ndarray, c, s) -> np.ndarray:
    """rotate() with the angle's cosine and sine already known."""
    v = np.asarray(v, dtype=float)
    k = np.flatnonzero(np.abs(u) == 1.0)
    if len(k) == 1 and v.ndim == 2:  # about a coordinate axis: a plane rotation
        k = int(k[0])
        i, j = (k + 1) % 3, (k + 2) % 3
        s = s * u[k]
        out = np.empty(np.broadcast_shapes(v.shape, np.shape(c) + (3,)))
        out[:, k] = v[:, k]
        out[:, i] = c * v[:, i] - s * v[:, j]
        out[:, j] = s * v[:, i] + c * v[:, j]
        return out
    c, s = np.asarray(c)[..., None], np.asarray(s)[..., None]
    uv = dot(v, u)[..., None]
    return v * c + cross(u, v) * s + u * (uv * (1.0 - c))


def signed_angle(a: np.ndarray, b: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Angle in degrees that rotates a onto b about u, after projecting both onto the plane
    normal to u; 0 where either projection vanishes."""
    return signed_angle_cs(a, b, u)[0]


def signed_angle_cs(a: np.ndarray, b: np.ndarray, u: np.ndarray):
    """signed_angle(), with the angle's cosine and sine as well."""
    a_p = a - dot(a, u)[..., None] * u
    b_p = b - dot(b, u)[..., None] * u
    # (a × b)·u = b · (u × a)
    y, x = rowdot(b_p, cross(u, a_p)), rowdot(a_p, b_p)
    r = np.hypot(x, y)
    safe = r > 0
    r = np.where(safe, r, 1.0)
    return np.degrees(np.arctan2(y, x)), np.where(safe, x / r, 1.0), np.where(safe, y / r, 0.0)


def wrap(deg, half: float = 180.0):
    """Wrap angles into [-half, half)."""
    return (np.asarray(deg) + half) % (2.0 * half) - half


def rotation_matrix(u: np.ndarray, deg: float) -> np.ndarray:
    return rotate(np.eye(3), np.asarray(u, float), deg).T


def apply(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R · v for one 3x3 matrix and rows v (N, 3), written out (see the module note on BLAS)."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([R[i, 0] * x + R[i, 1] * y + R[i, 2] * z for i in range(3)], axis=-1)
