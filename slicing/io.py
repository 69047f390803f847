"""Reading the job's inputs: the part's mesh and the boundary file (formats in interfaces.md)."""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import trimesh

from .errors import SliceInputError

MESH_TYPES = ("stl", "obj", "ply", "3mf", "off", "glb", "gltf")
UNITS = {"mm": 1.0, "inch": 25.4, "m": 1000.0}   # millimetres per unit


def load_mesh(path: str | os.PathLike, file_type: str | None = None, units: str = "mm",
              process: bool = True) -> trimesh.Trimesh:
    """Load a triangle mesh (STL, OBJ, PLY, 3MF, ...), all scene geometry merged into one, each
    object placed by its transform (a 3MF build item's, a glTF node's), scaled to mm from `units`.
    process=False keeps the file's triangles as they are (a soup, for STL), for intake to mend."""
    path = Path(path)
    if not path.is_file():
        raise SliceInputError(f"mesh {path}: no such file")
    if path.stat().st_size == 0:
        raise SliceInputError(f"mesh {path}: the file is empty")
    file_type = (file_type or path.suffix.lstrip(".")).lower()
    if file_type not in MESH_TYPES:
        raise SliceInputError(f"mesh {path}: unknown mesh type '.{file_type}' (use one of {', '.join(MESH_TYPES)})")
    try:
        loaded = _geometry(trimesh.load(str(path), file_type=file_type, process=process), process)
    except Exception as exc:  # trimesh raises many kinds for malformed files
        raise SliceInputError(f"mesh {path}: not a readable {file_type.upper()} mesh ({_short(exc)})") from None
    if units not in UNITS:
        raise SliceInputError(f"setting 'units': must be one of {', '.join(UNITS)} (got {units!r})")
    if isinstance(loaded, trimesh.Trimesh) and UNITS[units] != 1.0:
        loaded.apply_scale(UNITS[units])
    if not process:
        if not isinstance(loaded, trimesh.Trimesh) or len(getattr(loaded, "faces", ())) == 0:
            raise SliceInputError(f"{path}: contains no triangles")
        return loaded
    return check_mesh(loaded, str(path))


def _geometry(loaded, process: bool):
    """A scene's meshes as one, each placed by its node's transform, triangles only: trimesh's own
    force="mesh" copies textures and materials too, and so does every later copy of a mesh that
    keeps them: both need Pillow, so a textured OBJ (a scan with UVs) failed on a host without it."""
    if isinstance(loaded, trimesh.Trimesh):
        return trimesh.Trimesh(loaded.vertices, loaded.faces, process=False)
    if not isinstance(loaded, trimesh.Scene):
        return loaded
    parts = []
    for node in loaded.graph.nodes_geometry:
        transform, name = loaded.graph[node]
        g = loaded.geometry[name]
        if isinstance(g, trimesh.Trimesh) and len(g.faces):
            m = trimesh.Trimesh(g.vertices, g.faces, process=process)
            m.apply_transform(transform)
            parts.append(m)
    if not parts:
        return trimesh.Trimesh()
    return parts[0] if len(parts) == 1 else trimesh.util.concatenate(parts)


def check_mesh(mesh, where: str = "mesh") -> trimesh.Trimesh:
    if not isinstance(mesh, trimesh.Trimesh) or len(getattr(mesh, "faces", ())) == 0:
        raise SliceInputError(f"{where}: contains no triangles")
    broken = ~np.isfinite(mesh.vertices).all(axis=1)
    if broken.any():  # a few broken vertices: their faces go, the rest of the part stays
        mesh.update_faces(~broken[mesh.faces].any(axis=1))
        if len(mesh.faces) == 0:
            raise SliceInputError(f"{where}: every vertex coordinate is NaN or infinite")
    mesh.remove_unreferenced_vertices()
    nondegenerate = mesh.nondegenerate_faces()
    if not nondegenerate.all():
        mesh.update_faces(nondegenerate)
    if len(mesh.faces) == 0:
        raise SliceInputError(f"{where}: all triangles are degenerate")
    return mesh


def load_boundary(path: str | os.PathLike) -> list[np.ndarray]:
    path = Path(path)
    if not path.is_file():
        raise SliceInputError(f"boundary {path}: no such file")
    try:
        data = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SliceInputError(f"boundary {path}: not valid JSON ({_short(exc)})") from None
    except RecursionError:
        raise SliceInputError(f"boundary {path}: nested too deep to be a boundary file") from None
    return parse_boundary(data, str(path))


def parse_boundary(data, where: str = "boundary") -> list[np.ndarray]:
    """Validate the boundary document's shape; returns the loops as (N, 3) float arrays."""
    if not isinstance(data, dict) or "boundaries" not in data:
        raise SliceInputError(f'{where}: expected an object {{"boundaries": [[[x, y, z], ...], ...]}}')
    loops = data["boundaries"]
    if not isinstance(loops, list) or not loops:
        raise SliceInputError(f"{where}: 'boundaries' must be a non-empty list of loops")
    out = []
    for i, loop in enumerate(loops):
        name = loop_name(i)
        if not isinstance(loop, list):
            raise SliceInputError(f"{where}: {name} must be a list of [x, y, z] points")
        for j, p in enumerate(loop):
            if (not isinstance(p, (list, tuple)) or len(p) != 3
                    or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in p)):
                raise SliceInputError(f"{where}: {name} point {j} must be [x, y, z] numbers (got {json.dumps(p)[:60]})")
            if not all(math.isfinite(c) for c in p):
                raise SliceInputError(f"{where}: {name} point {j} has a NaN or infinite coordinate")
        arr = np.asarray(loop, dtype=np.float64).reshape(-1, 3)
        if len(arr) > 1 and np.allclose(arr[0], arr[-1]):
            arr = arr[:-1]  # an explicitly repeated first point
        keep = np.ones(len(arr), dtype=bool)
        keep[1:] = np.linalg.norm(np.diff(arr, axis=0), axis=1) > 1e-9
        arr = arr[keep]
        if len(arr) < 3:
            raise SliceInputError(f"{where}: {name} has {len(arr)} distinct points; a loop needs at least 3")
        out.append(arr)
    return out


def loop_name(i: int) -> str:
    return "loop 0 (outer)" if i == 0 else f"loop {i} (hole {i})"


def _short(exc: BaseException) -> str:
    msg = " ".join(str(exc).split())
    return (msg[:120] + "...") if len(msg) > 120 else (msg or type(exc).__name__)
