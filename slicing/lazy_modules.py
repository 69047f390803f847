"""Modules the libraries the slicer imports load at their own import and a slice never calls,
loaded on first use instead.

trimesh imports scipy.ndimage (for its voxel tools), and scipy's numpy compatibility layer runs
``from numpy import *``, which imports numpy.f2py (the Fortran wrapper generator, and through it
charset_normalizer). Registered here as lazy modules (importlib's LazyLoader), each is an empty
module until an attribute of it is first read, which loads it as an import would have: nothing
the slicer does reads one, so a `c5x slice` or a slicing worker does not pay for them (on this
machine about a sixth of trimesh's import, 0.1-0.2 s). Importing them again elsewhere gives the
same module, loaded then.
"""
from __future__ import annotations

import importlib.util
import sys

UNUSED = ("numpy.f2py", "scipy.ndimage")


def defer(names=UNUSED) -> None:
    """Register each module not imported yet as a lazy one (a name not installed is left be)."""
    for name in names:
        if name in sys.modules:
            continue
        try:
            spec = importlib.util.find_spec(name)
        except ImportError:
            continue
        if spec is None or spec.loader is None:
            continue
        spec.loader = importlib.util.LazyLoader(spec.loader)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        parent, _, child = name.rpartition(".")
        if parent:   # `from scipy import ndimage` reads the package's attribute
            setattr(sys.modules[parent], child, module)
