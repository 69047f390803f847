"""Modules the libraries the slicer imports load at their own import and a slice never calls,
loaded on first use instead.

trimesh imports scipy.ndimage (for its voxel tools), networkx (for its graph tools: its base
module takes ``Graph`` for one return annotation) and scipy.optimize (``leastsq`` for fitting
spheres, ``optimize.minimize`` for bounding boxes); scipy's numpy compatibility layer runs
``from numpy import *``, which imports numpy.f2py (the Fortran wrapper generator, and through it
charset_normalizer). Nothing the slicer does calls any of them, and together they are a third of
trimesh's import (networkx and scipy.optimize a quarter of everything `c5x slice` imports: about
0.2 s on this machine, quiet). Registered here before trimesh is imported, each is an empty
module until an attribute of it is read, which loads it as an import would have, into the same
module object. A name imported from one by name (``from networkx import Graph``) is a stand-in
that loads the module when it is called or read (`_Later`): the name the importer holds then
forwards to the real object. Importing them again elsewhere gives the same module, loaded then.
"""
from __future__ import annotations

import importlib
import importlib.util
import sys
import threading
import types

# module -> the names importers take from it by name while it is not loaded
UNUSED = {"numpy.f2py": (), "scipy.ndimage": (), "networkx": ("Graph",), "scipy.optimize": ("leastsq",)}

_lock = threading.RLock()


class _Deferred(types.ModuleType):
    """A module whose code runs on the first read of an attribute it does not have yet."""

    def __getattr__(self, name):
        with _lock:
            if type(self) is _Deferred:   # not loaded by another thread meanwhile
                if name in self.__dict__.get("_later_names", ()):
                    return _Later(self.__name__, name)
                _load(self)
        return getattr(self, name)


def _load(module: _Deferred) -> None:
    spec = module.__spec__
    names = module.__dict__.pop("_later_names", ())
    module.__class__ = types.ModuleType
    try:
        spec.loader.exec_module(module)
    except BaseException:
        module.__class__, module._later_names = _Deferred, names   # as before: the next read tries again
        raise


class _Later:
    """A name imported from a deferred module: its module loaded, and the real object used, on
    first use (a call, or reading an attribute of it)."""

    def __init__(self, module: str, name: str):
        self._where = (module, name)

    def _real(self):
        module, name = self._where
        real = importlib.import_module(module)
        with _lock:
            if type(real) is _Deferred:
                _load(real)
        return getattr(real, name)

    def __call__(self, *args, **kwargs):
        return self._real()(*args, **kwargs)

    def __getattr__(self, attr):
        return getattr(self._real(), attr)

    def __repr__(self) -> str:
        return f"<{'.'.join(self._where)}, loaded on first use>"


def defer(names: dict[str, tuple[str, ...]] = UNUSED) -> None:
    """Register each module not imported yet as a deferred one (a name not installed is left be)."""
    for name, later_names in names.items():
        if name in sys.modules:
            continue
        try:
            spec = importlib.util.find_spec(name)
        except ImportError:
            continue
        if spec is None or spec.loader is None:
            continue
        module = importlib.util.module_from_spec(spec)
        module.__class__ = _Deferred
        module._later_names = later_names
        sys.modules[name] = module
        parent, _, child = name.rpartition(".")
        if parent:   # `from scipy import ndimage` reads the package's attribute
            setattr(sys.modules[parent], child, module)
