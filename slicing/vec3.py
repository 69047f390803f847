"""Row-wise maths on (N, 3) arrays and per-face tests on corner marks, written a column at a time.

numpy's reductions and cross products over rows three wide are 3-9 times slower than the same
sums written out by column (`np.linalg.norm(v, axis=1)`, `mask[faces].any(axis=1)`), and the
mesh intake, the region's split and the surface queries run them over every face of the patch.
Each gives the same numbers as numpy's own, bit for bit (the same products, summed in order).
"""
from __future__ import annotations

import numpy as np


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross of two (..., 3) arrays."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def norm(v: np.ndarray) -> np.ndarray:
    """np.linalg.norm(v, axis=-1) of a (..., 3) array (or of any few columns: 2 in a plane)."""
    out = v[..., 0] * v[..., 0]
    for c in range(1, v.shape[-1]):
        out = out + v[..., c] * v[..., c]
    return np.sqrt(out)


def any_corner(mark: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """mark[faces].any(axis=1): faces with at least one corner marked."""
    return mark[faces[:, 0]] | mark[faces[:, 1]] | mark[faces[:, 2]]


def all_corners(mark: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """mark[faces].all(axis=1): faces with every corner marked."""
    return mark[faces[:, 0]] & mark[faces[:, 1]] & mark[faces[:, 2]]


def row_min(a: np.ndarray) -> np.ndarray:
    """a.min(axis=1) of an (N, k) array with few columns."""
    out = a[:, 0]
    for c in range(1, a.shape[1]):
        out = np.minimum(out, a[:, c])
    return out


def row_max(a: np.ndarray) -> np.ndarray:
    """a.max(axis=1) of an (N, k) array with few columns."""
    out = a[:, 0]
    for c in range(1, a.shape[1]):
        out = np.maximum(out, a[:, c])
    return out


def corner_mean(t: np.ndarray) -> np.ndarray:
    """t.mean(axis=1) of (F, 3, 3) triangles: their centroids (the same sum, in order, over 3)."""
    return (t[:, 0] + t[:, 1] + t[:, 2]) / 3.0
