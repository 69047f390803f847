"""Conformal slicing: a mesh surface and a boundary in, part-frame tool-paths out.

A pure library: it knows nothing of HTTP, serial ports or machines.

    from slicing import SliceSettings, slice_files
    tp = slice_files("part.stl", "boundary.json", SliceSettings(pattern="contour", width=0.5))
    tp.write("out.json"); tp.report["coverage"]
"""
from .errors import SliceInputError
from .io import load_boundary, load_mesh
from .entry import slice_files, slice_surface
from .settings import SliceSettings
from .surface import Surface
from .toolpath import Path, Toolpath

__all__ = ["SliceInputError", "SliceSettings", "Surface", "Path", "Toolpath",
           "load_boundary", "load_mesh", "slice_files", "slice_surface"]
