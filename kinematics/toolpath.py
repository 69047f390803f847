"""Reading a tool-path file (see interfaces.md) and a job's placement, with messages that name
the path and field."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinematics.errors import KinematicsError

FIELDS = ("points", "normals", "widths", "heights", "speeds")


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


def read_toolpath(toolpath: dict, placement=None) -> Points:
    if not isinstance(toolpath, dict) or not isinstance(toolpath.get("paths"), list):
        raise KinematicsError("tool-path: needs a 'paths' list")
    if toolpath.get("units", "mm") != "mm":
        raise KinematicsError(f"tool-path: units must be 'mm', got {toolpath.get('units')!r}")
    T = placement_matrix(placement)
    cols = {f: [] for f in FIELDS}
    path_ids, local, kinds = [], [], {}
    for k, p in enumerate(toolpath["paths"]):
        try:
            arrs = {f: np.asarray(p[f], float) for f in FIELDS}
        except KeyError as exc:
            raise KinematicsError(f"tool-path: paths[{k}]: missing {exc.args[0]!r}") from None
        except (TypeError, ValueError):
            raise KinematicsError(f"tool-path: paths[{k}]: values must be numbers") from None
        m = len(arrs["points"])
        for f in FIELDS:
            a = arrs[f]
            shape = (m, 3) if f in ("points", "normals") else (m,)
            if a.shape != shape or not np.all(np.isfinite(a)):
                raise KinematicsError(f"tool-path: paths[{k}].{f}: expected {m} finite "
                                      f"{'[x, y, z]' if len(shape) == 2 else 'numbers'}, got shape {a.shape}")
        for f, lo in (("widths", 0.0), ("heights", 0.0), ("speeds", 0.0)):
            if m and arrs[f].min() <= lo:
                j = int(np.argmin(arrs[f]))
                raise KinematicsError(f"tool-path: paths[{k}].{f}[{j}]: must be positive, got {arrs[f][j]:g}")
        norm = np.linalg.norm(arrs["normals"], axis=1)
        if m and norm.min() < 1e-9:
            raise KinematicsError(f"tool-path: paths[{k}].normals[{int(np.argmin(norm))}]: zero normal")
        arrs["normals"] = arrs["normals"] / norm[:, None]
        # Repeated points carry no extrusion and no direction; keep the first of each run.
        keep = np.r_[True, np.linalg.norm(np.diff(arrs["points"], axis=0), axis=1) > 1e-9] if m else []
        if m and np.count_nonzero(keep) < 2:
            continue
        for f in FIELDS:
            cols[f].append(arrs[f][keep])
        path_ids.append(np.full(np.count_nonzero(keep), k))
        local.append(np.flatnonzero(keep))
        kinds[k] = p.get("kind", "perimeter")
    if not path_ids:
        raise KinematicsError("tool-path: no path with two or more distinct points")
    s = np.concatenate(cols["points"]) @ T[:3, :3].T + T[:3, 3]
    n = np.concatenate(cols["normals"]) @ T[:3, :3].T
    return Points(s=s, n=n, w=np.concatenate(cols["widths"]), h=np.concatenate(cols["heights"]),
                  v=np.concatenate(cols["speeds"]), path=np.concatenate(path_ids),
                  local=np.concatenate(local), kinds=kinds)
