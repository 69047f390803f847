"""Reading a tool-path file (see interfaces.md) and a job's placement, with messages that name
the path and field."""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from kinematics.errors import KinematicsError
from kinematics.rotation import apply

FIELDS = ("points", "normals", "widths", "heights", "speeds")
MIN_STEP = 0.002  # mm: closer points merge (far below the 0.01 mm tolerance, above rounding)


@dataclass
class Points:
    """All extrusion paths' points, concatenated, in the platter frame P."""
    s: np.ndarray  # (N, 3) bead centreline on the surface
    n: np.ndarray  # (N, 3) unit outward normals
    w: np.ndarray
    h: np.ndarray
    v: np.ndarray  # mm/s
    path: np.ndarray  # (N,) index into the tool-path file's paths
    local: np.ndarray  # (N,) index of the point within its path (original points; -1 inserted)
    kinds: dict  # path index -> kind
    layers: dict = field(default_factory=dict)  # path index -> (layer, surface offset mm) of a skin

    @property
    def base(self) -> np.ndarray:
        """(N,) how far each point's surface lies above the part's (layers above the first)."""
        return self._per_path(1, 0.0)

    @property
    def layer(self) -> np.ndarray:
        return self._per_path(0, 1).astype(np.int64)

    def _per_path(self, j: int, default) -> np.ndarray:
        if not self.layers:
            return np.full(len(self.path), float(default))
        table = np.full(int(max(self.path.max(initial=0), max(self.layers)) + 1), float(default))
        for p, v in self.layers.items():
            table[p] = v[j]
        return table[self.path]

    @property
    def starts(self) -> np.ndarray:
        return np.flatnonzero(np.r_[True, self.path[1:] != self.path[:-1]])

    @property
    def tips(self) -> np.ndarray:
        return self.s + self.h[:, None] * self.n

    def where(self, i: int) -> str:
        p, j = int(self.path[i]), int(self.local[i])
        return f"path {p} point {j}" if j >= 0 else f"path {p} (between points)"


def placement_matrix(placement) -> np.ndarray:
    if placement is None:
        return np.eye(4)
    T = np.asarray(placement, float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise KinematicsError("placement: must be a 4x4 matrix of numbers (part -> platter)")
    R = T[:3, :3]
    if not (np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0
            and np.allclose(T[3], [0, 0, 0, 1])):
        raise KinematicsError("placement: must be a rigid transform (rotation and translation only)")
    return T


def _check_path(k: int, p) -> int:
    if not isinstance(p, dict):
        raise KinematicsError(f"tool-path: paths[{k}]: must be an object")
    for f in FIELDS:
        if f not in p:
            raise KinematicsError(f"tool-path: paths[{k}]: missing {f!r}")
    m = len(p["points"])
    for f in FIELDS[1:]:
        if len(p[f]) != m:
            raise KinematicsError(f"tool-path: paths[{k}].{f}: {len(p[f])} values for {m} points")
    return m


def _flat(paths, field: str, dim: int, counts) -> np.ndarray:
    chain = itertools.chain.from_iterable
    total = int(sum(counts)) * dim
    try:
        src = chain(chain(p[field] for p in paths)) if dim > 1 else chain(p[field] for p in paths)
        a = np.fromiter(src, float, count=total)
    except (TypeError, ValueError):
        a = None
    if a is None or not np.isfinite(a).all():
        for k, p in enumerate(paths):  # the slow way, only to name the culprit
            try:
                v = np.asarray(p[field], float)
            except (TypeError, ValueError):
                raise KinematicsError(f"tool-path: paths[{k}].{field}: values must be numbers") from None
            if v.shape != ((len(v), dim) if dim > 1 else (len(v),)) or not np.isfinite(v).all():
                raise KinematicsError(f"tool-path: paths[{k}].{field}: expected finite "
                                      f"{'[x, y, z] triples' if dim > 1 else 'numbers'}")
    return a.reshape(-1, dim) if dim > 1 else a


def _layer_of(k: int, p: dict) -> tuple[int, float]:
    """(layer, surface offset) of a path of a skin, checked."""
    layer, offset = p.get("layer", 1), p.get("offset", 0.0)
    if isinstance(layer, bool) or not isinstance(layer, int) or layer < 1:
        raise KinematicsError(f"tool-path: paths[{k}].layer: must be a whole number from 1, got {layer!r}")
    if isinstance(offset, bool) or not isinstance(offset, (int, float)) or not np.isfinite(offset) or offset < 0:
        raise KinematicsError(f"tool-path: paths[{k}].offset: must be a number of mm, 0 or more, got {offset!r}")
    return layer, float(offset)


def read_toolpath(toolpath: dict, placement=None) -> Points:
    if not isinstance(toolpath, dict) or not isinstance(toolpath.get("paths"), list):
        raise KinematicsError("tool-path: needs a 'paths' list")
    if toolpath.get("units", "mm") != "mm":
        raise KinematicsError(f"tool-path: units must be 'mm', got {toolpath.get('units')!r}")
    T = placement_matrix(placement)
    paths = toolpath["paths"]
    counts = np.array([_check_path(k, p) for k, p in enumerate(paths)], np.int64)
    s, n = _flat(paths, "points", 3, counts), _flat(paths, "normals", 3, counts)
    w, h, v = (_flat(paths, f, 1, counts) for f in ("widths", "heights", "speeds"))
    path = np.repeat(np.arange(len(paths)), counts)
    first = np.cumsum(counts) - counts
    local = np.arange(len(path)) - np.repeat(first, counts)

    def name(i):
        return f"paths[{path[i]}]", int(local[i])
    for f, a in (("widths", w), ("heights", h), ("speeds", v)):
        if len(a) and a.min() <= 0:
            i = int(np.argmin(a))
            where, j = name(i)
            raise KinematicsError(f"tool-path: {where}.{f}[{j}]: must be positive, got {a[i]:g}")
    norm = np.linalg.norm(n, axis=1)
    if len(norm) and norm.min() < 1e-9:
        where, j = name(int(np.argmin(norm)))
        raise KinematicsError(f"tool-path: {where}.normals[{j}]: zero normal")
    n = n / norm[:, None]
    # Points (nearly) on top of the previous one carry no extrusion and no direction: keep
    # the first of each run, and only paths that still have two points.
    keep = np.ones(len(path), bool)
    if len(path) > 1:
        step = np.linalg.norm(np.diff(s, axis=0), axis=1)
        keep[1:] = (step > MIN_STEP) | (path[1:] != path[:-1])
    kept = np.bincount(path[keep], minlength=len(paths))
    keep &= kept[path] >= 2
    if not keep.any():
        raise KinematicsError("tool-path: no path with two or more distinct points")
    kinds = {int(k): paths[k].get("kind", "perimeter") for k in np.flatnonzero(kept >= 2)}
    layers = {k: _layer_of(k, paths[k]) for k in kinds if "layer" in paths[k] or "offset" in paths[k]}
    R, t = T[:3, :3], T[:3, 3]
    k = np.flatnonzero(keep)
    s, n, w, h, v, path, local = (np.take(a, k, axis=0) for a in (s, n, w, h, v, path, local))
    return Points(s=apply(R, s) + t, n=apply(R, n), w=w, h=h, v=v, path=path, local=local, kinds=kinds, layers=layers)
