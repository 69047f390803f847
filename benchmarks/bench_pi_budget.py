"""Benchmark: the Pi-class budget. The 150k-face buzzer sliced with the default strategy on one
core (`taskset -c 0`), each run a fresh process as `c5x slice` or a daemon's slicing worker is.

Issue 12's bar: slice (reading the mesh and boundary, then slicing) <= 4 s median, peak memory
(the process's maximum resident set, interpreter and imports included) <= 600 MB.

Run: python benchmarks/bench_pi_budget.py [--faces 150000] [--repeat 5]
Also reported: the CPU seconds of each run (on a busy machine the wall time includes waiting
for the core; the CPU time is what it costs), the imports, and the whole process's wall time.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

CHILD = r"""
import json, resource, sys, time
t0 = time.perf_counter()
from slicing import SliceSettings, Surface, load_boundary, load_mesh, slice_surface
t1 = time.perf_counter()
c0 = time.process_time()
mesh = load_mesh(sys.argv[1])
loops = load_boundary(sys.argv[2])
tp = slice_surface(Surface(mesh), loops, SliceSettings())
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "slice_s": t2 - t1, "slice_cpu_s": time.process_time() - c0,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "faces": len(mesh.faces), "strategy": tp.report["strategy"], "paths": len(tp.paths),
                  "points": tp.n_points, "coverage": tp.report["coverage"]}))
"""


def one_core(cmd: list[str]) -> list[str]:
    if shutil.which("taskset"):
        return ["taskset", "-c", "0", *cmd]
    raise SystemExit("bench_pi_budget: needs taskset (util-linux)")


def run(args) -> int:
    from slicing import shapes

    tmp = Path(tempfile.mkdtemp())
    mesh_path, boundary = tmp / "buzzer.stl", tmp / "boundary.json"
    shapes.buzzer(args.faces).export(str(mesh_path))
    boundary.write_text(json.dumps({"boundaries": [shapes.circle(19, shapes.buzzer_height(), 256).tolist()]}))
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    runs = []
    for _ in range(args.repeat):
        t = time.perf_counter()
        proc = subprocess.run(one_core([sys.executable, "-c", CHILD, str(mesh_path), str(boundary)]),
                              capture_output=True, text=True, env=env, timeout=600)
        if proc.returncode:
            raise SystemExit(f"bench_pi_budget: the slice failed: {proc.stderr[-2000:]}")
        runs.append({**json.loads(proc.stdout), "process_s": time.perf_counter() - t})
    med = {k: round(statistics.median(r[k] for r in runs), 3)
           for k in ("slice_s", "slice_cpu_s", "import_s", "process_s")}
    peak = round(max(r["peak_rss_mb"] for r in runs), 1)
    last = runs[-1]
    result = {
        "faces": last["faces"], "strategy": last["strategy"], "paths": last["paths"],
        "points": last["points"], "coverage": round(last["coverage"], 5), "core": "taskset -c 0",
        "load_average_1min": round(os.getloadavg()[0], 2),
        **{f"{k}_median": v for k, v in med.items()},
        "slice_all_s": [round(r["slice_s"], 3) for r in runs],
        "slice_cpu_all_s": [round(r["slice_cpu_s"], 3) for r in runs],
        "peak_rss_mb": peak,
        "bar": {"slice_median_s<=4.0": med["slice_s"] <= 4.0, "peak_rss_mb<=600": peak <= 600},
    }
    print(json.dumps(result, indent=2))
    return 0 if all(result["bar"].values()) else 1


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--faces", type=int, default=150_000)
    p.add_argument("--repeat", type=int, default=5)
    sys.exit(run(p.parse_args()))
