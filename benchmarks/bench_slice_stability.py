"""How much the wedge's slice (tests/slicing/test_geodesic.py, the spindles test) moves when its
mesh does not: each vertex moved by 1e-12 mm of noise, or the faces listed in another order (each
face's corners turned too). A robust slicer gives the same gap fill every time; the table says how
far this one is from that, seed by seed, against the test's bars (coverage >= 99 %, spill <= 0.5 %,
double <= 5 %), and whether the tool-path is the one the mesh as listed gives.

Run: python benchmarks/bench_slice_stability.py [--seeds 4] [--modes noise,perm]
About 20 s a slice on one core.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from slicing import SliceSettings, shapes, slice_surface  # noqa: E402
from slicing.evaluate import evaluate  # noqa: E402
from slicing.surface import Surface  # noqa: E402

NOISE = 1e-12  # mm: far below any length the slicer means anything by


def wedge_loops() -> list[np.ndarray]:
    """The test's wedge: 30 mm long, 6 mm at its base, its tip at (15, 0) on the plane's grid."""
    corners = np.array([[-15.0, -3.0], [15.0, 0.0], [-15.0, 3.0]])
    xy = np.vstack([np.linspace(corners[i], corners[(i + 1) % 3], 60, endpoint=False) for i in range(3)])
    return [np.c_[xy, np.zeros(len(xy))]]


def plane(mode: str, seed: int) -> Surface:
    """The test's plane, as it is ('none'), with noise on its vertices, or its faces reordered."""
    mesh = shapes.plane(20, 200)
    v, f = mesh.vertices.copy(), mesh.faces.copy()
    rng = np.random.default_rng(seed)
    if mode == "noise":
        v += rng.normal(scale=NOISE, size=v.shape)
    elif mode == "perm":
        f = np.roll(f[rng.permutation(len(f))], int(rng.integers(3)), axis=1)
    return Surface(trimesh.Trimesh(v, f, process=False))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--modes", default="noise,perm")
    args = ap.parse_args()
    loops = wedge_loops()
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print("| mesh | seed | gap-fill beads | coverage | spill | double | bars | tool-path vs as listed |")
    print("|---|---|---|---|---|---|---|---|")
    runs = [("none", 0)] + [(m, k) for m in args.modes.split(",") for k in range(args.seeds)]
    listed = None
    for mode, seed in runs:
        surface = plane(mode, seed)
        tp = slice_surface(surface, loops, SliceSettings())
        m = evaluate(surface, loops, tp, 0.5)
        ok = m["coverage"] >= 0.99 and m["spill"] <= 0.005 and m["double_coverage"] <= 0.05
        listed = listed or tp
        print(f"| {mode} | {seed} | {tp.report['gapfill_paths']} | {100 * m['coverage']:.2f} % "
              f"| {100 * m['spill']:.3f} % | {100 * m['double_coverage']:.2f} % | {'met' if ok else 'MISSED'} "
              f"| {_apart(tp, listed)} |", flush=True)
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


def _apart(tp, listed) -> str:
    """'identical' when every path's points and widths are the same bit for bit, else how far
    apart the paths' points lie (each point to the nearest of the listed tool-path's)."""
    if len(tp.paths) == len(listed.paths) and all(
            a.kind == b.kind and np.array_equal(a.points, b.points) and np.array_equal(a.widths, b.widths)
            for a, b in zip(tp.paths, listed.paths)):
        return "identical"
    from scipy.spatial import cKDTree
    d, _ = cKDTree(np.vstack([p.points for p in listed.paths])).query(np.vstack([p.points for p in tp.paths]))
    return f"{len(tp.paths)} paths, points up to {d.max():.3f} mm off"


if __name__ == "__main__":
    main()
