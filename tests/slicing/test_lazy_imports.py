"""A slice imports only what it runs on; the libraries it defers still work when someone uses them.

Each check runs in a fresh interpreter, as `c5x slice` and the daemon's slicing worker do (an
import already made in the test process would hide what a run loads).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "buzzer"
DEFERRED = ("networkx", "scipy.optimize", "scipy.linalg", "scipy.special", "scipy.sparse.linalg",
            "scipy.spatial.distance", "scipy.spatial.transform", "scipy.ndimage", "numpy.f2py")


def run_python(code: str) -> dict:
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)},
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_a_slice_loads_none_of_the_deferred_libraries():
    out = run_python(f"""
import json, sys
from slicing import slice_files
tp = slice_files({str(EXAMPLE / 'buzzer.stl')!r}, {str(EXAMPLE / 'boundary.json')!r})
from slicing.lazy_modules import _Deferred
# registered, but its code never ran (a module that ran is a plain module again)
loaded = [n for n in {DEFERRED!r} if not isinstance(sys.modules.get(n), _Deferred)]
print(json.dumps({{"loaded": loaded, "coverage": tp.report["coverage"], "paths": tp.report["paths"]}}))
""")
    assert out["loaded"] == []
    assert out["coverage"] > 0.999 and out["paths"] == 1


def test_the_deferred_libraries_work_when_used_after_the_slicer_is_imported():
    out = run_python("""
import json
import slicing  # noqa: F401  (registers the deferred modules, imports trimesh and scipy)
import numpy as np
import networkx as nx
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import scipy.spatial
import trimesh
from scipy.spatial.distance import cdist
from scipy.spatial.transform import Rotation
from scipy.sparse.csgraph import laplacian
from scipy.optimize import minimize   # subclasses scipy.sparse.linalg's LinearOperator: the real one
box = trimesh.creation.box()
graph = box.vertex_adjacency_graph                     # trimesh's networkx
_, radius, _ = trimesh.nsphere.fit_nsphere(trimesh.creation.icosphere(radius=2.0).vertices)   # its leastsq
print(json.dumps({
    "graph": [graph.number_of_nodes(), graph.number_of_edges(), isinstance(graph, nx.Graph)],
    "radius": float(radius),
    "cdist": float(cdist(np.zeros((1, 3)), np.ones((1, 3)))[0, 0]),
    "rotation": Rotation.from_euler("z", 90, degrees=True).apply([1.0, 0.0, 0.0]).round(9).tolist(),
    "spsolve": spla.spsolve(sp.eye(3, format="csc") * 2.0, np.ones(3)).tolist(),
    "norm": float(scipy.linalg.norm([3.0, 4.0])),
    "slerp": scipy.spatial.geometric_slerp([1.0, 0.0], [0.0, 1.0], [0.5]).round(9).tolist(),
    "laplacian": type(laplacian(sp.eye(3, format="csr"), form="lo")).__name__,
    "oriented_box": float(box.bounding_box_oriented.volume),
    "minimum": float(minimize(lambda x: ((x - 3.0) ** 2).sum(), [1.0], method="L-BFGS-B").x[0]),
}))
""")
    assert out["graph"] == [8, 18, True]
    assert abs(out["radius"] - 2.0) < 1e-6
    assert abs(out["cdist"] - 3 ** 0.5) < 1e-12
    assert out["rotation"] == [0.0, 1.0, 0.0]
    assert out["spsolve"] == [0.5, 0.5, 0.5]
    assert out["norm"] == 5.0
    assert out["slerp"] == [[0.707106781, 0.707106781]]
    assert out["laplacian"].endswith("LinearOperator")
    assert abs(out["oriented_box"] - 1.0) < 1e-9
    assert abs(out["minimum"] - 3.0) < 1e-6
