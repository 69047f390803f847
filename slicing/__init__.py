"""Conformal slicing: a mesh surface and a boundary in, part-frame tool-paths out.

A pure library: it knows nothing of HTTP, serial ports or machines.

    from slicing import SliceSettings, slice_files
    tp = slice_files("part.stl", "boundary.json", SliceSettings(pattern="contour", width=0.5))
    tp.write("out.json"); tp.report["coverage"]
"""
from .lazy_modules import defer

defer()   # before trimesh and scipy are imported: modules they load that no slice uses

from .errors import SliceInputError  # noqa: E402
from .io import load_boundary, load_mesh  # noqa: E402
from .entry import slice_files, slice_surface  # noqa: E402
from .settings import SliceSettings  # noqa: E402
from .surface import Surface  # noqa: E402
from .toolpath import Path, Toolpath  # noqa: E402

__all__ = ["SliceInputError", "SliceSettings", "Surface", "Path", "Toolpath",
           "load_boundary", "load_mesh", "slice_files", "slice_surface"]
