"""Benchmark: slice the thesis's buzzer on a 150k-face mesh.

Issue 2's bar: the `projection` pipeline <= 1.0 s median, peak memory < 500 MB, and its ratio
against the same pipeline on trimesh's own (non-embree) triangle ray caster.
Issue 7's bar: the default strategy (`geodesic`) <= 2.0 s median; issue 26's: <= 1.0 s.
`c5x slice` end to end, imports included: benchmarks/bench_cli_slice.py.

Run: python benchmarks/bench_slice.py [--faces 150000] [--repeat 7]
Mesh loading (reading the STL) is timed and reported apart; everything after it is "slice":
building the surface (normals, Embree's scene on every cast), snapping, projection, pattern, compensation,
ordering and the quality report.
"""
from __future__ import annotations

import argparse
import json
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from slicing import SliceSettings, Surface, load_boundary, load_mesh, shapes, slice_surface  # noqa: E402


class NoEmbreeSurface(Surface):
    """The same surface casting with trimesh's own triangle caster instead of Embree."""

    def _first_hits(self, origins, dirs, edges=False):
        import trimesh
        face, bary = np.full(len(origins), -1, dtype=np.int64), np.zeros((len(origins), 3))
        caster = trimesh.ray.ray_triangle.RayMeshIntersector(self.mesh)
        loc, ray, tri = caster.intersects_location(origins, dirs, multiple_hits=False)
        face[ray] = tri
        bary[ray] = trimesh.triangles.points_to_barycentric(self.triangles[tri], loc)
        return face, bary


def run(args):
    tmp = Path(tempfile.mkdtemp())
    mesh_path = tmp / "buzzer.stl"
    shapes.buzzer(args.faces).export(str(mesh_path))
    (tmp / "b.json").write_text(json.dumps({"boundaries": [shapes.circle(19, shapes.buzzer_height(), 256).tolist()]}))
    loads, times, slow = [], [], []
    settings = SliceSettings(pattern=args.pattern, strategy="projection")
    for _ in range(args.repeat):
        t = time.perf_counter()
        mesh = load_mesh(mesh_path)
        loops = load_boundary(tmp / "b.json")
        loads.append(time.perf_counter() - t)
        t = time.perf_counter()
        tp = slice_surface(Surface(mesh), loops, settings)
        times.append(time.perf_counter() - t)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # before the slow caster
    for _ in range(max(1, args.repeat // 3)):
        mesh = load_mesh(mesh_path)
        t = time.perf_counter()
        slice_surface(NoEmbreeSurface(mesh), loops, settings)
        slow.append(time.perf_counter() - t)
    med, med_slow = statistics.median(times), statistics.median(slow)
    geo = []
    for _ in range(args.repeat):
        mesh = load_mesh(mesh_path)
        t = time.perf_counter()
        gtp = slice_surface(Surface(mesh), loops, SliceSettings(pattern=args.pattern))
        geo.append(time.perf_counter() - t)
    med_geo = statistics.median(geo)
    result = {
        "faces": len(mesh.faces), "pattern": args.pattern, "points": tp.n_points,
        "coverage": round(tp.report["coverage"], 4),
        "load_median_s": round(statistics.median(loads), 3),
        "projection_median_s": round(med, 3), "slice_all_s": [round(x, 3) for x in times],
        "stages_last_run_s": tp.report["timing_s"],
        "slice_trimesh_raycaster_median_s": round(med_slow, 3),
        "embree_speedup": round(med_slow / med, 2),
        "peak_rss_mb": round(peak_mb, 1),
        "default_strategy": gtp.report["strategy"],
        "default_median_s": round(med_geo, 3), "default_all_s": [round(x, 3) for x in geo],
        "default_stages_last_run_s": gtp.report["timing_s"],
        "default_coverage": round(gtp.report["coverage"], 4),
        "bar": {"projection_median_s<=1.0": med <= 1.0, "peak_rss_mb<500": peak_mb < 500,
                "default_median_s<=2.0": med_geo <= 2.0, "default_median_s<=1.0 (issue 26)": med_geo <= 1.0},
    }
    print(json.dumps(result, indent=2))
    return 0 if all(result["bar"].values()) else 1


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--faces", type=int, default=150_000)
    p.add_argument("--repeat", type=int, default=7)
    p.add_argument("--pattern", default="contour")
    sys.exit(run(p.parse_args()))
