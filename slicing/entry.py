"""The library's entry points: slice from files, or from a mesh and loops already read.

One layer goes through the pipeline (:mod:`slicing.pipeline`); a skin of several layers through
:mod:`slicing.layers`, which runs the pipeline once per layer. Choosing here keeps the imports
one way: this module imports both, neither imports it.
"""
from __future__ import annotations

import time

import numpy as np
import trimesh

from .boundary_check import check_point_count
from .io import UNITS, load_boundary, load_mesh
from .layers import slice_layers
from .pipeline import Progress, _span, slice_layer
from .settings import SliceSettings
from .surface import Surface
from .toolpath import Toolpath


def slice_files(mesh_path, boundary_path, settings: SliceSettings | dict | None = None,
                progress: Progress | None = None) -> Toolpath:
    """Slice from files. `progress(fraction, stage)` is called as the stages finish."""
    s = settings if isinstance(settings, SliceSettings) else SliceSettings.parse(settings or {})
    t0 = time.perf_counter()
    mesh = load_mesh(mesh_path, units=s.units, process=False)   # intake mends what it needs
    loops = [l * UNITS[s.units] for l in load_boundary(boundary_path)]
    t_load = time.perf_counter() - t0
    if progress:
        progress(0.05, "mesh loaded")
    tp = slice_surface(mesh, loops, s, progress=_span(progress, 0.05, 1.0))
    tp.report["timing_s"]["load"] = round(t_load, 4)
    return tp


def slice_surface(mesh: trimesh.Trimesh | Surface, loops: list[np.ndarray],
                  settings: SliceSettings | dict | None = None, progress: Progress | None = None) -> Toolpath:
    s = settings if isinstance(settings, SliceSettings) else SliceSettings.parse(settings or {})
    raw = mesh.mesh if isinstance(mesh, Surface) else mesh
    given = [np.asarray(l, dtype=np.float64) for l in loops]
    check_point_count(given)
    if s.layers > 1 or s.angles or s.patterns:
        return slice_layers(raw, given, s, progress)
    return slice_layer(raw, given, s, progress).toolpath
