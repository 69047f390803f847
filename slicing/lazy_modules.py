"""Modules the libraries the slicer imports load at their own import and a slice never calls,
loaded on first use instead.

trimesh imports scipy.ndimage (for its voxel tools), networkx (for its graph tools: its base
module takes ``Graph`` for one return annotation) and scipy.optimize (``leastsq`` for fitting
spheres, ``optimize.minimize`` for bounding boxes); scipy.spatial, for the KD-tree the slicer
uses, imports its distance metrics (and through them scipy.special), its rotations and, for
``procrustes``, scipy.linalg; scipy.sparse.csgraph imports scipy.sparse.linalg (for one
``LinearOperator`` its Laplacian may return), which imports scipy.linalg too; scipy's numpy
compatibility layer runs ``from numpy import *``, which imports numpy.f2py (the Fortran wrapper
generator, and through it charset_normalizer). Nothing a slice does calls any of them, and they
were a third of what `c5x slice` imports (about 0.3 s of CPU on this machine, busy).

Registered here before trimesh and scipy are imported, each is an empty module until an
attribute of it is read, which loads it as an import would have, into the same module object.
A name that one of the slicer's libraries imports from one by name (``from networkx import
Graph`` in trimesh.base) is a stand-in for that importer alone (`UNUSED` lists both), which loads
the module when it is called or read (`_Later`): the name the importer holds then forwards to
the real object. Any other importer, or any other name, loads the module, as an import would
(scipy.optimize subclasses scipy.sparse.linalg's LinearOperator: it gets the real class), so a
new scipy or trimesh that takes another name is slower, never wrong. Importing them again
elsewhere gives the same module, loaded then.
"""
from __future__ import annotations

import importlib
import importlib.machinery
import importlib.util
import sys
import threading
import types

# module -> {name: the modules that take it by name on the slicer's imports, which get a stand-in}
UNUSED = {"numpy.f2py": {}, "scipy.ndimage": {}, "scipy.special": {},
          "networkx": {"Graph": ("trimesh.base",)},                      # a return annotation
          "scipy.optimize": {"leastsq": ("trimesh.nsphere",)},
          "scipy.linalg": {"orthogonal_procrustes": ("scipy.spatial._procrustes",)},
          "scipy.spatial.distance": {"euclidean": ("scipy.spatial._geometric_slerp",)},
          "scipy.spatial.transform": {},
          "scipy.sparse.linalg": {"LinearOperator": ("scipy.sparse.csgraph._laplacian",),   # called, not subclassed
                                  "spsolve": ("trimesh.smoothing",)}}

_lock = threading.RLock()


class _Deferred(types.ModuleType):
    """A module whose code runs on the first read of an attribute it does not have yet."""

    def __getattr__(self, name):
        if name == "__path__":   # a plain module has none (a package's is set already): the
            raise AttributeError(name)   # import system asks at every `from module import name`
        with _lock:
            if type(self) is _Deferred:   # not loaded by another thread meanwhile
                if _importer() in self.__dict__.get("_later_names", {}).get(name, ()):
                    return _Later(self.__name__, name)
                _load(self)
        return getattr(self, name)


def _importer() -> str:
    """The module whose code is reading the attribute (past the import system's own frames)."""
    frame = sys._getframe(2)
    while frame is not None and frame.f_code.co_filename.startswith("<frozen importlib"):
        frame = frame.f_back
    return frame.f_globals.get("__name__", "") if frame is not None else ""


def _load(module: _Deferred) -> None:
    spec = module.__spec__
    names = module.__dict__.pop("_later_names", {})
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


def defer(names: dict[str, dict[str, tuple[str, ...]]] = UNUSED) -> None:
    """Register each module not imported yet as a deferred one (a name not installed is left be)."""
    for name, later_names in names.items():
        if name in sys.modules:
            continue
        try:
            spec = _find(name)
        except ImportError:
            continue
        if spec is None or spec.loader is None or name in sys.modules:
            continue
        module = importlib.util.module_from_spec(spec)
        module.__class__ = _Deferred
        module._later_names = later_names
        sys.modules[name] = module
        parent, _, child = name.rpartition(".")
        if parent in sys.modules:   # `from scipy import ndimage` reads the package's attribute
            setattr(sys.modules[parent], child, module)


def _find(name: str):
    """The module's spec. Its package is imported first when it is a top-level one (numpy,
    scipy: the attribute is then bound on it here), but not a subpackage not imported yet:
    scipy.spatial's own import loads scipy.spatial.distance, so that is registered before it,
    and the subpackage binds it itself (`from . import distance`) when it is imported."""
    parent = name.rpartition(".")[0]
    if "." not in parent or parent in sys.modules:
        return importlib.util.find_spec(name)
    outer = importlib.util.find_spec(parent)   # imports the packages above it, not it
    if outer is None or outer.submodule_search_locations is None:
        return None
    return importlib.machinery.PathFinder.find_spec(name, outer.submodule_search_locations)
